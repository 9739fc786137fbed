"""The closed loop itself: ``rollout(env, agent)`` drives one episode and returns its :class:`EpisodeLog`.

    [agent.attach(env.unwrapped)]  ->  obs, info = env.reset(seed)  ->  agent.reset(seed, info)
    repeat:  action = agent.act(obs, info);  observers(...);  obs, info = env.step(action);  log.observe
    until terminated, truncated or max_steps

:func:`drive_from` runs the same loop from a state the caller already holds (an event branch's
fork). Any agent with ``reset`` / ``act`` (:mod:`benchmarks.engine.agents`) runs through it. The
log is the recorded trajectory: every vehicle's box at every step, the infos' events and
collision facts, the agent's own stats; the metrics (:mod:`benchmarks.metrics`) are functions of
it. An *observer* is a callable ``observer(step, obs, info, action, agent)`` called after every
``act`` (the GIF recorder is one); the loop knows nothing of what observers do.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable

import numpy as np

from common.errors import InputError
from common.timegrid import SIM_DT

Observer = Callable[[int, dict, dict, np.ndarray, object], None]


class EpisodeLog:
    """The recorded trajectory of one episode or branch: states at every 0.1 s step, the last info, stats.

    Row 0 of the tracks is the start (the reset or the fork), row ``i`` the state after step ``i``.
    """

    def __init__(self, env, first_obs: dict, first_info: dict) -> None:
        self._env = env
        self.first_info = dict(first_info)
        self.last: dict = dict(first_info)  # info of the last step (of the start before any step)
        self.steps = 0
        self.terminated = False
        self.agent_stats: dict = {}
        self.agent = None  # the agent that drove, for metrics that read what it predicted
        self.unconfirmed_reports = 0  # steps the simulator reported a collision that no box overlap confirms
        self.sim_s = 0.0  # wall time in env.reset / env.step (the simulator and the observation)
        self.agent_s = 0.0  # wall time in agent.reset / agent.act (prediction and planning)
        self.start_time = float(first_info.get("time", 0.0))
        plan = getattr(env, "event_plan", None)
        self.event_duration = float(plan.duration) if plan is not None else None  # s each scripted event lasts
        self.styles: dict[int, float] = {}
        self.labels: dict[int, str] = {}
        self._ego: list[np.ndarray] = []
        self._speed_limit: list[float] = []
        self._traffic: list[tuple[np.ndarray, np.ndarray]] = []
        self._record(first_obs, first_info)

    def _record(self, obs: dict, info: dict) -> None:
        ego, ids, states = self._env.snapshot()
        self._ego.append(ego)
        self._traffic.append((ids, states))
        self._speed_limit.append(float(obs["speed_limit"][0]))
        self.styles.update({int(k): float(v) for k, v in (info.get("styles") or {}).items()})
        self.labels.update({int(k): str(v) for k, v in (info.get("style_labels") or {}).items()})

    def observe(self, obs: dict, info: dict) -> None:
        """Log the state after one env.step."""
        self.steps += 1
        self.last = dict(info)
        if info.get("simulator_collision_with") is not None and not info.get("collision", False):
            self.unconfirmed_reports += 1
        self._record(obs, info)

    @classmethod
    def from_arrays(cls, ego, ids, others, speed_limits, last_info: dict, first_info: dict | None = None, *,
                    styles: dict | None = None, labels: dict | None = None, agent_stats: dict | None = None,
                    agent=None, terminated: bool = False, event_duration: float | None = None,
                    unconfirmed_reports: int = 0) -> EpisodeLog:
        """A log of a trajectory given as arrays (no simulator): ``ego`` [T, 6], ``ids`` [N], ``others``
        [T, N, 6] (a row holding a NaN: that vehicle is absent at that step), ``speed_limits`` [T] (m/s).

        Row 0 is the start, so the log holds T - 1 steps; ``last_info`` is the info of the last step and
        ``first_info`` (default ``{}``) that of the start (its ``time`` is the start time). Styles and
        labels come from the infos' ``styles`` / ``style_labels`` and from ``styles`` / ``labels``.
        Raises :class:`common.errors.InputError` naming the field on a wrong shape.
        """
        ego, others = np.asarray(ego, np.float64), np.asarray(others, np.float64)
        ids, limits = np.asarray(ids, np.int64).reshape(-1), np.asarray(speed_limits, np.float64)
        if ego.ndim != 2 or ego.shape[1] != 6 or len(ego) == 0:
            raise InputError(f"EpisodeLog.from_arrays: ego must be [T >= 1, 6], got {ego.shape}")
        t = len(ego)
        if others.shape != (t, len(ids), 6):
            raise InputError(f"EpisodeLog.from_arrays: others must be [T, N, 6] = {(t, len(ids), 6)}, "
                             f"got {others.shape}")
        if limits.shape != (t,):
            raise InputError(f"EpisodeLog.from_arrays: speed_limits must be [T] = ({t},), got {limits.shape}")
        first = dict(first_info or {})
        log = cls.__new__(cls)
        log._env = None
        log.first_info, log.last, log.steps, log.terminated = first, dict(last_info), t - 1, bool(terminated)
        log.agent_stats, log.agent = dict(agent_stats or {}), agent
        log.unconfirmed_reports, log.sim_s, log.agent_s = int(unconfirmed_reports), 0.0, 0.0
        log.start_time = float(first.get("time", 0.0))
        log.event_duration = None if event_duration is None else float(event_duration)
        log.styles, log.labels = {}, {}
        for info in (first, log.last):
            log.styles.update({int(k): float(v) for k, v in (info.get("styles") or {}).items()})
            log.labels.update({int(k): str(v) for k, v in (info.get("style_labels") or {}).items()})
        log.styles.update({int(k): float(v) for k, v in (styles or {}).items()})
        log.labels.update({int(k): str(v) for k, v in (labels or {}).items()})
        log._ego, log._speed_limit = list(ego), limits.tolist()
        present = ~np.isnan(others).any(-1)  # [T, N]
        log._traffic = [(ids[present[i]], others[i, present[i]]) for i in range(t)]
        return log

    # --- the trajectory as arrays -----------------------------------------------------
    @property
    def times(self) -> np.ndarray:
        """Simulation time of each recorded row [T] (s)."""
        return self.start_time + SIM_DT * np.arange(len(self._ego))

    @property
    def ego(self) -> np.ndarray:
        """Ego states [T, 6] (x, y, yaw, speed, length, width)."""
        return np.stack(self._ego)

    @property
    def speed_limits(self) -> np.ndarray:
        """The ego lane's speed limit at each row [T] (m/s)."""
        return np.asarray(self._speed_limit)

    def others(self) -> tuple[np.ndarray, np.ndarray]:
        """(ids [N], states [T, N, 6]) of every vehicle ever present; NaN rows where one is absent."""
        ids = sorted({int(v) for vids, _ in self._traffic for v in vids.tolist()})
        col = {v: j for j, v in enumerate(ids)}
        out = np.full((len(self._traffic), len(ids), 6), np.nan)
        for t, (vids, states) in enumerate(self._traffic):
            if len(vids):
                out[t, [col[int(v)] for v in vids.tolist()]] = states
        return np.asarray(ids, np.int64), out

    def track(self, vid: int) -> np.ndarray:
        """States [T, 6] of one vehicle (NaN where absent)."""
        out = np.full((len(self._traffic), 6), np.nan)
        for t, (vids, states) in enumerate(self._traffic):
            hit = np.flatnonzero(vids == vid)
            if len(hit):
                out[t] = states[hit[0]]
        return out


def drive_from(env, agent, obs: dict, info: dict, max_steps: int | None,
               observers: Iterable[Observer] = (), log: EpisodeLog | None = None) -> EpisodeLog:
    """Drive ``env`` (a gymnasium env or a bare :class:`sim.base.DrivingEnv`) with ``agent`` from the state
    that ``obs`` / ``info`` describe, for at most ``max_steps`` steps; returns the log."""
    observers = list(observers)
    log = log or EpisodeLog(env.unwrapped, obs, info)
    clock = time.perf_counter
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
    log.agent = agent
    return log


def rollout(env, agent, seed: int, max_steps: int | None = None, observers: Iterable[Observer] = ()) -> EpisodeLog:
    """Drive one episode of ``env`` with ``agent`` from ``env.reset(seed=seed)``; returns its log."""
    attach = getattr(agent, "attach", None)
    if callable(attach):  # an agent that reads the simulator itself (the oracle)
        attach(env.unwrapped)
    clock = time.perf_counter
    t0 = clock()
    obs, info = env.reset(seed=seed)
    t1 = clock()
    agent.reset(seed, info)
    log = EpisodeLog(env.unwrapped, obs, info)
    log.sim_s, log.agent_s = t1 - t0, clock() - t1
    return drive_from(env, agent, obs, info, max_steps, observers, log)
