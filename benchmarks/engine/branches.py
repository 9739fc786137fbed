"""Event branches: every arm faces the identical moment before one scripted event.

One :class:`BranchTask` is one (scenario, episode seed). Its **prefix** is driven once, from
``env.reset(seed)``, by the reference agent (the same for every arm). At each scheduled event
``i`` the prefix stops ``lead_s`` before the event's time, and the world is **forked**
(:meth:`sim.base.DrivingEnv._fork`: a deep copy on highway-env, an ``os.fork`` of the SUMO
worker), once per arm:

* the event's vehicle is chosen once, at the fork, from the fork's state (when nobody is in place,
  the prefix goes on 0.5 s at a time, up to the events' patience of 3 s, and the event's time moves
  with the fork)
  (:meth:`~sim.base.DrivingEnv.pin_event`): it carries out the same command at the same time in
  every arm's copy; the later events are cancelled in the copies (one event per branch);
* each arm's agent enters its copy in the same state: the same observation (and with it the
  same 2 Hz history for its predictor), a planner started cold (no arm inherits another's warm
  start), its first prediction and plan at the fork;
* it drives ``horizon_s`` (or until it collides or leaves the road) and its trajectory is scored
  by the metric registry (:mod:`benchmarks.metrics`), as an episode's is.

A branch row is keyed ``scenario|arm|e<episode>|v<event>``: rows of the same (scenario, episode,
event) are the pairs. The task's own row (key :attr:`BranchTask.key`, written last) says how the
prefix went; a task whose own row is missing did not finish and is run again on resume. The
prefix then goes on from the fork with the reference agent, to the next event.

The **criticality** of a branch (:func:`criticality`) is read from the fork's state: the constant
deceleration (m/s^2) the ego would need from the fork on to stay behind the event's vehicle if that
vehicle carries out its scripted command at its time.
"""

from __future__ import annotations

import time
import traceback
from dataclasses import asdict, dataclass, field

import numpy as np

from benchmarks.engine.episode import EpisodeSpec
from benchmarks.engine.mpc_agent import AgentCaches, PredictionMPCAgent
from benchmarks.engine.rollout import drive_from
from benchmarks.metrics import episode_metrics
from common.timegrid import SIM_DT, STEPS_PER_FRAME
from sim.events import EVENT_PATIENCE
from sim.geometry import to_ego_frame


@dataclass(frozen=True)
class Arm:
    """One way of driving a branch: a prediction mode at K samples, a desired-speed factor, a checkpoint."""

    name: str
    mode: str
    k: int
    speed_factor: float = 1.0
    checkpoint: str | None = None  # None: the modes that need no model


@dataclass
class BranchTask:
    """Everything that decides one (scenario, episode seed)'s branches, and nothing about where it runs."""

    scenario: str
    episode: int  # index; the same index = the same traffic for every arm
    seed: int
    arms: list[dict]  # Arm fields
    reference: dict  # Arm fields of the agent that drives the prefix
    lead_s: float = 1.5  # s between the fork and the event's scheduled time
    horizon_s: float = 8.0  # s each arm drives from the fork
    prefix_s: float = 20.0  # s of scenario in which events are scheduled
    predict_every: int = 5
    plan_every: int = 2
    predict_agents: int = 8
    use_map: bool = True
    sim_options: dict = field(default_factory=dict)
    planner_options: dict = field(default_factory=dict)
    phase: str = "main"  # a study's pilot and main run draw their seeds apart; it prefixes the keys

    kind = "branches"  # what runs it (benchmarks.engine.workers.RUNNERS); not a field

    @property
    def key(self) -> str:
        return f"{self.phase}|{self.scenario}|prefix|e{self.episode}"

    def row_key(self, arm: str, event: int) -> str:
        return f"{self.phase}|{self.scenario}|{arm}|e{self.episode}|v{event}"

    def to_dict(self) -> dict:
        return asdict(self)

    def error_row(self, message: str, attempts: int) -> dict:
        """The task's own row when it failed twice: every pair of it counts as errored."""
        return {"key": self.key, "task": self.key, "status": "error", "kind": "prefix", "phase": self.phase,
                "scenario": self.scenario,
                "episode": self.episode, "seed": self.seed,
                "error": message.strip().splitlines()[-1][:500] if message.strip() else "unknown error",
                "traceback": message[-4000:], "attempts": attempts}


def _episode_spec(task: BranchTask, arm: Arm, seed: int) -> EpisodeSpec:
    return EpisodeSpec(scenario=task.scenario, mode=arm.mode, k=arm.k, episode=task.episode, seed=seed,
                       checkpoint=arm.checkpoint, predict_every=task.predict_every, plan_every=task.plan_every,
                       predict_agents=task.predict_agents, speed_factor=arm.speed_factor, use_map=task.use_map,
                       planner_options=dict(task.planner_options))


def criticality(env, event, vid: int, lead_s: float, horizon_s: float = 15.0) -> float | None:
    """The constant deceleration (m/s^2, >= 0) the ego needs from now to stay behind vehicle ``vid``
    if it keeps its speed until the event (``lead_s`` from now) and then carries out the event's
    command (a leader's brake to ``brake_speed`` at ``decel``; a cut-in driver moving into the ego's
    lane, braking at ``cut_in_decel``), along the ego's heading, box to box. None if ``vid`` is gone."""
    ego, ids, states = env.snapshot()
    hit = np.flatnonzero(ids == vid)
    if not len(hit):
        return None
    other = states[hit[0]]
    lon = float(to_ego_frame(ego, other[None, :2])[0, 0])
    gap = lon - (ego[4] + other[4]) / 2
    plan = env.event_plan
    decel = plan.decel if event.kind == "brake" else plan.cut_in_decel
    floor = plan.brake_speed if event.kind == "brake" else max(0.0, other[3] - plan.cut_in_decel * plan.duration)
    t = np.arange(0.0, horizon_s, 0.05)
    after = np.clip(t - lead_s, 0.0, None)
    v_other = np.maximum(other[3] - decel * after, min(floor, other[3]))
    x_other = gap + np.concatenate([[0.0], np.cumsum(0.5 * (v_other[1:] + v_other[:-1]) * np.diff(t))])
    watch = t >= (0.0 if event.kind == "brake" else lead_s)  # a cut-in is in the ego's lane from its time on

    def clear(a: float) -> bool:
        t_stop = ego[3] / a if a > 0 else np.inf
        tt = np.minimum(t, t_stop)
        x_ego = ego[3] * tt - 0.5 * a * tt**2
        return bool(np.all(x_ego[watch] < x_other[watch]))

    if gap <= 0:
        return None  # already alongside or behind: no longitudinal way out to measure
    if clear(0.0):
        return 0.0
    lo, hi = 0.0, 30.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if clear(mid) else (mid, hi)
    return round(hi, 3)


_REFERENCE_CACHES: AgentCaches | None = None  # the reference agents' own planners (never reset by an arm's)


def _reference_agent(task: BranchTask, caches: AgentCaches | None):
    global _REFERENCE_CACHES
    if _REFERENCE_CACHES is None:
        _REFERENCE_CACHES = AgentCaches()
    ref = Arm(**task.reference)
    return PredictionMPCAgent.from_spec(_episode_spec(task, ref, task.seed), _REFERENCE_CACHES)


def _branch_row(task: BranchTask, arm: Arm, index: int, log, wall_s: float, fork: dict) -> dict:
    return {"key": task.row_key(arm.name, index), "task": task.key, "status": "ok", "kind": "branch",
            "phase": task.phase, "scenario": task.scenario, "arm": arm.name, "mode": arm.mode, "k": arm.k,
            "speed_factor": arm.speed_factor, "episode": task.episode, "event": index, "seed": task.seed,
            "checkpoint": arm.checkpoint, **fork, **episode_metrics(log), "solver": log.agent_stats.get("solver"),
            "wall_s": round(wall_s, 2),
            "sim_s": round(log.sim_s, 3), "agent_s": round(log.agent_s, 3)}


def _error_row(task: BranchTask, arm: Arm, index: int, message: str, fork: dict) -> dict:
    return {"key": task.row_key(arm.name, index), "task": task.key, "status": "error", "kind": "branch",
            "phase": task.phase, "scenario": task.scenario, "arm": arm.name, "mode": arm.mode, "k": arm.k, "episode": task.episode,
            "event": index, **fork, "error": message.strip().splitlines()[-1][:500], "traceback": message[-4000:]}


def _drive_arm(base, task: BranchTask, arm: Arm, index: int, obs: dict, info: dict, caches: AgentCaches,
               fork: dict) -> dict:
    t0, c0 = time.perf_counter(), time.process_time()
    twin = base._fork()
    try:
        twin.cancel_events_after(index)
        twin.config = {**twin.config, "duration": twin.time + task.horizon_s + 1.0}
        agent = PredictionMPCAgent.from_spec(_episode_spec(task, arm, task.seed + 1009 * (index + 1)), caches)
        agent.attach(twin)
        agent.reset(agent.seed, info)
        log = drive_from(twin, agent, obs, info, int(round(task.horizon_s / SIM_DT)))
        row = _branch_row(task, arm, index, log, time.perf_counter() - t0, fork)
        # a study holds many thousand branch rows: the per-call lists become their totals
        row["predict_s"] = round(sum(row.pop("predict_ms")) / 1e3, 3)
        row["plan_s"] = round(sum(row.pop("solve_ms")) / 1e3, 3)
        row["cpu_s"] = round(time.process_time() - c0, 2)  # this process's CPU time (a SUMO twin's is its own)
        return row
    except Exception:  # noqa: BLE001 - an arm's failure is its own row, never the pair's loss unseen
        return _error_row(task, arm, index, traceback.format_exc(), fork)
    finally:
        base._unfork(twin)


def run_branch_task(task_dict: dict, caches: AgentCaches | None = None) -> list[dict]:
    """Every branch of one (scenario, episode seed): one row per (event, arm), then the task's own row."""
    import sim

    task = BranchTask(**task_dict)
    caches = caches or AgentCaches()
    arms = [Arm(**a) for a in task.arms]
    t_start = time.perf_counter()
    env = sim.make(task.scenario, seed=task.seed, **{**task.sim_options, "duration": task.prefix_s})
    rows: list[dict] = []
    summary = {"events": 0, "forks": 0, "no_target": 0, "prefix_end": None, "prefix_end_time_s": None}
    try:
        base = env.unwrapped
        ref = _reference_agent(task, caches)
        ref.attach(base)
        obs, info = env.reset(seed=task.seed)
        ref.reset(task.seed, info)
        summary["events"] = len(base.events)
        for index, event in enumerate(list(base.events)):
            fork_time = event.time - task.lead_s
            ended = None
            while base.time < fork_time - 1e-9:
                obs, _, terminated, truncated, info = env.step(ref.act(obs, info))
                if terminated or truncated:
                    ended = "collision" if info.get("collision") else "offroad" if info.get("offroad") else "end"
                    break
            if ended:
                summary["prefix_end"], summary["prefix_end_time_s"] = ended, round(base.time, 2)
                break
            if fork_time < -1e-9 or base.events[index].vehicle is not None or base.events[index].done:
                continue  # fired already, or skipped, before its fork could be taken
            vid = base.pin_event(index)
            waited = 0.0
            while vid is None and waited < EVENT_PATIENCE - 1e-9 and not ended:  # nobody in place yet: the
                for _ in range(STEPS_PER_FRAME):  # event waits, as an unbranched one does, and so does its fork
                    obs, _, terminated, truncated, info = env.step(ref.act(obs, info))
                    if terminated or truncated:
                        ended = "collision" if info.get("collision") else "offroad" if info.get("offroad") else "end"
                        break
                waited += STEPS_PER_FRAME * SIM_DT
                vid = None if ended else base.pin_event(index)  # (it stays skipped meanwhile)
            if ended:
                summary["prefix_end"], summary["prefix_end_time_s"] = ended, round(base.time, 2)
                break
            if vid is None:
                summary["no_target"] += 1
                continue
            event.time = round(base.time + task.lead_s, 1)  # the event keeps its lead after a wait
            summary["forks"] += 1
            fork = {"fork_time_s": round(base.time, 2), "event_time_s": event.time, "event_kind": event.kind,
                    "event_vehicle": vid, "criticality": criticality(base, event, vid, task.lead_s)}
            rows += [_drive_arm(base, task, arm, index, obs, info, caches, fork) for arm in arms]
    finally:
        env.close()
    rows.append({"key": task.key, "task": task.key, "status": "ok", "kind": "prefix", "phase": task.phase,
                 "scenario": task.scenario,
                 "episode": task.episode, "seed": task.seed, **summary,
                 "wall_s": round(time.perf_counter() - t_start, 2)})
    return rows
