"""The closed loop itself: ``rollout(env, agent)`` drives one episode and returns its :class:`EpisodeLog`.

    [agent.attach(env.unwrapped)]  ->  obs, info = env.reset(seed)  ->  agent.reset(seed, info)
    repeat:  action = agent.act(obs, info);  observers(...);  obs, info = env.step(action);  log.observe
    until terminated, truncated or max_steps

Any agent with ``reset`` / ``act`` (:mod:`benchmarks.engine.agents`) runs through it; the metrics
(:mod:`benchmarks.metrics.episode`) are functions of the log it returns. An *observer* is a callable
``observer(step, obs, info, action, agent)`` called after every ``act`` (the GIF recorder
of :mod:`benchmarks.demo_cli` is one); the loop knows nothing of what observers do.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable

import numpy as np

from benchmarks.engine import adapters

MET_RADIUS = 30.0  # m: a vehicle closer than this at some step counts as "met"

Observer = Callable[[int, dict, dict, np.ndarray, object], None]


class EpisodeLog:
    """What one episode leaves behind: per-step measurements, the last info, the agent's own stats."""

    def __init__(self, first_info: dict) -> None:
        self.speeds: list[float] = []
        self.ttc: list[float] = []
        self.dist: list[float] = []
        self.exposure: dict[int, int] = {}  # vehicle id -> steps within MET_RADIUS
        self.styles: dict[int, float] = {}
        self.labels: dict[int, str] = {}
        self.last: dict = dict(first_info)  # info of the last step (of the reset before any step)
        self.steps = 0
        self.terminated = False
        self.agent_stats: dict = {}
        self.unconfirmed_reports = 0  # steps the simulator reported a collision that no box overlap confirms
        self.sim_s = 0.0  # wall time in env.reset / env.step (the simulator and the observation)
        self.agent_s = 0.0  # wall time in agent.reset / agent.act (prediction and planning)

    def observe(self, obs: dict, info: dict) -> None:
        """Log the state after one env.step."""
        self.steps += 1
        self.last = dict(info)
        self.speeds.append(float(obs["ego"][3]))
        self.ttc.append(float(info.get("min_ttc", math.inf)))
        self.dist.append(float(info.get("min_distance", math.inf)))
        if info.get("simulator_collision_with") is not None and not info.get("collision", False):
            self.unconfirmed_reports += 1
        nb = adapters.neighbours(obs)
        for vid, d in zip(nb.ids.tolist(), nb.distances.tolist()):
            if d < MET_RADIUS:
                self.exposure[vid] = self.exposure.get(vid, 0) + 1
        self.styles.update({int(k): float(v) for k, v in (info.get("styles") or {}).items()})
        self.labels.update({int(k): str(v) for k, v in (info.get("style_labels") or {}).items()})


def rollout(env, agent, seed: int, max_steps: int | None = None, observers: Iterable[Observer] = ()) -> EpisodeLog:
    """Drive one episode of ``env`` with ``agent`` from ``env.reset(seed=seed)``; returns its log."""
    observers = list(observers)
    attach = getattr(agent, "attach", None)
    if callable(attach):  # an agent that reads the simulator itself (the oracle)
        attach(env.unwrapped)
    clock = time.perf_counter
    t0 = clock()
    obs, info = env.reset(seed=seed)
    t1 = clock()
    agent.reset(seed, info)
    log = EpisodeLog(info)
    log.sim_s, log.agent_s = t1 - t0, clock() - t1
    while max_steps is None or log.steps < max_steps:
        t0 = clock()
        action = np.asarray(agent.act(obs, info), dtype=np.float32)
        t1 = clock()
        for observer in observers:
            observer(log.steps, obs, info, action, agent)
        t2 = clock()
        obs, _, terminated, truncated, info = env.step(action)
        log.sim_s += clock() - t2
        log.agent_s += t1 - t0
        log.observe(obs, info)
        if terminated or truncated:
            log.terminated = bool(terminated)
            break
    stats = getattr(agent, "episode_stats", None)
    log.agent_stats = dict(stats()) if callable(stats) else {}
    return log
