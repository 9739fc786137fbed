"""One closed-loop episode from its spec: the env, the agent, :func:`benchmarks.engine.rollout.rollout`, the metrics.

:class:`EpisodeSpec` says everything that decides an episode (scenario, mode, K, seed,
options; ``agent``: a user's ``package.module:factory``, else the built-in predictor + MPC
agent of :mod:`benchmarks.engine.mpc_agent`). :func:`run_episode` takes and returns plain dicts so
that it runs unchanged in a worker process or a Ray task; :func:`run_agent` is the Python
entry for one episode of any agent object.
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field

from benchmarks.engine.agents import check_agent, load_factory
from benchmarks.engine.mpc_agent import AgentCaches, PredictionMPCAgent
from benchmarks.engine.rollout import EpisodeLog, Observer, rollout
from benchmarks.metrics.episode import episode_metrics
from common.timegrid import SIM_DT

EARLY_COLLISION_S = 1.0  # s: a collision this early is the scenario's, not the agent's
SCENARIO_ATTEMPTS = 3  # starts tried per episode before it is a scenario error


@dataclass
class EpisodeSpec:
    """Everything that defines one episode (and nothing that depends on where it runs)."""

    scenario: str
    mode: str  # a prediction mode (common.modes), or the label of a user's agent
    k: int
    episode: int  # index within (scenario, mode, k); the same index = the same traffic
    seed: int  # simulator seed, shared by every mode and K of this episode index
    checkpoint: str | None = None  # None for the modes that need no model
    max_steps: int | None = None  # cap on env steps (None: the scenario's time limit)
    predict_every: int = 5  # env steps between predictions (5 = 2 Hz)
    plan_every: int = 2  # env steps between MPC solves (2 = 0.2 s)
    predict_agents: int = 8  # nearest vehicles predicted and handed to the planner
    speed_factor: float = 1.0  # desired speed = factor x speed limit
    use_map: bool = True  # the learned modes' predictor sees the observed lanes as its map
    sim_options: dict = field(default_factory=dict)  # passed to sim.make
    planner_options: dict = field(default_factory=dict)  # PlannerConfig fields
    record: str | None = None  # GIF path, or None
    agent: str | None = None  # "package.module:factory" of a user's agent (None: predictor + MPC)

    kind = "episode"  # what runs it (benchmarks.engine.workers.RUNNERS); not a field

    @property
    def key(self) -> str:
        """Identity of the episode in episodes.jsonl (resume skips finished keys)."""
        return f"{self.scenario}|{self.mode}|k{self.k}|e{self.episode}"

    def to_dict(self) -> dict:
        return asdict(self)


def episode_seed(base_seed: int, scenario: str, episode: int) -> int:
    """Simulator seed of one episode index: independent of mode, K and run order."""
    return (base_seed * 1_000_003 + zlib.crc32(scenario.encode()) + episode * 7919) % (2**31 - 1)


def make_agent(spec: EpisodeSpec, caches: AgentCaches | None = None):
    """The agent of an episode: the user's factory called with the spec, else predictor + MPC."""
    if spec.agent is not None:
        return check_agent(load_factory(spec.agent)(spec), spec.agent)
    return PredictionMPCAgent.from_spec(spec, caches)


def _identity(spec: EpisodeSpec) -> dict:
    return {"key": spec.key, "status": "ok", "scenario": spec.scenario, "mode": spec.mode, "k": spec.k,
            "episode": spec.episode, "seed": spec.seed, "checkpoint": spec.checkpoint, "agent": spec.agent}


def episode_row(spec: EpisodeSpec, log: EpisodeLog, wall_s: float) -> dict:
    """The episodes.jsonl row of a finished episode: its identity, every metric, the wall time (and the
    seconds of it spent in the simulator, ``sim_s``, and in the agent, ``agent_s``)."""
    return {**_identity(spec), **episode_metrics(log), "solver": log.agent_stats.get("solver"),
            "wall_s": round(wall_s, 2), "sim_s": round(log.sim_s, 3), "agent_s": round(log.agent_s, 3)}


def retry_seed(seed: int, attempt: int) -> int:
    """The simulator seed of the ``attempt``-th retry of an episode whose start was a scenario error."""
    return (seed + 104_729 * attempt) % (2**31 - 1)


def scenario_error(log: EpisodeLog) -> bool:
    """A collision within the first EARLY_COLLISION_S that is not the ego's fault: the scenario's, before the
    agent could act. An early at-fault one is the agent's own doing (every start leaves at least 2 s to
    collision, :mod:`sim.start`), e.g. a plan that swerves into a neighbour at once, and it counts."""
    return (bool(log.last.get("collision")) and not log.last.get("at_fault")
            and log.steps * SIM_DT <= EARLY_COLLISION_S + 1e-9)


def drive(scenario: str, seed: int, sim_options: dict, agent, max_steps: int | None,
           observers: list[Observer]) -> EpisodeLog:
    """One rollout of ``agent`` on a fresh env of ``scenario`` (closed afterwards)."""
    import sim

    env = sim.make(scenario, seed=seed, **sim_options)
    try:
        return rollout(env, agent, seed, max_steps, observers)
    finally:
        env.close()


def run_episode(spec_dict: dict, caches: AgentCaches | None = None, observers: Iterable[Observer] = ()) -> dict:
    """Run one episode described by ``EpisodeSpec(**spec_dict)``; returns its jsonl row.

    A start that collides within EARLY_COLLISION_S, the ego not at fault, is a scenario error: it is
    discarded and the episode rerun on :func:`retry_seed` (the same for every mode, so pairs stay paired as long as
    the early collision does not depend on the mode); the row lists the discarded seeds. After
    SCENARIO_ATTEMPTS such starts the row's status is ``scenario_error`` (never a collision).
    ``spec.record`` adds a GIF recorder (:class:`benchmarks.engine.recorder.GifRecorder`) to the observers.
    """
    spec = EpisodeSpec(**spec_dict)
    t_start = time.perf_counter()
    agent = make_agent(spec, caches)
    observers = list(observers)
    recorder = None
    if spec.record:
        from benchmarks.engine.recorder import GifRecorder

        recorder = GifRecorder(spec.record, title=f"{spec.scenario} · {spec.mode} · K={spec.k}",
                               frame_dt=spec.plan_every * SIM_DT)
        observers.append(recorder)
    discarded: list[int] = []
    for attempt in range(SCENARIO_ATTEMPTS):
        seed = retry_seed(spec.seed, attempt) if attempt else spec.seed
        if recorder is not None:
            recorder.frames.clear()
        log = drive(spec.scenario, seed, spec.sim_options, agent, spec.max_steps, observers)
        if not scenario_error(log):
            break
        discarded.append(seed)
    if recorder is not None and recorder.frames:
        recorder.close()
    row = episode_row(spec, log, time.perf_counter() - t_start)
    row.update({"seed_used": seed, "discarded_seeds": discarded})
    if len(discarded) == SCENARIO_ATTEMPTS:
        row.update({"status": "scenario_error", "error": f"scenario error: a collision within "
                    f"{EARLY_COLLISION_S:g} s on {SCENARIO_ATTEMPTS} seeds {discarded}"})
    return row


def run_agent(scenario: str, agent, seed: int = 0, max_steps: int | None = None, episode: int = 0,
              observers: Iterable[Observer] = (), **sim_options) -> dict:
    """One episode of any ``agent`` object (``reset`` / ``act``) on ``scenario``; its metrics row.

    >>> row = run_agent("highway", MyAgent(), seed=0, max_steps=100, duration=10.0)
    """
    check_agent(agent, type(agent).__name__)
    label = getattr(agent, "name", type(agent).__name__)
    spec = EpisodeSpec(scenario=scenario, mode=str(label), k=1, episode=episode, seed=int(seed),
                       max_steps=max_steps, sim_options=dict(sim_options), agent=type(agent).__qualname__)
    t_start = time.perf_counter()
    log = drive(scenario, spec.seed, spec.sim_options, agent, max_steps, list(observers))
    return episode_row(spec, log, time.perf_counter() - t_start)


def error_row(spec: EpisodeSpec, message: str, attempts: int) -> dict:
    """The row recorded for an episode that failed twice (never dropped)."""
    return {**_identity(spec), "status": "error",
            "error": message.strip().splitlines()[-1][:500] if message.strip() else "unknown error",
            "traceback": message[-4000:], "attempts": attempts}

