"""One closed-loop episode: sim (10 Hz) -> predictor (2 Hz histories) -> MPC -> env.step.

Per step ``i`` (0.1 s):

* every ``predict_every`` steps (5 = 2 Hz, 1 = every step) the nearest ``predict_agents``
  vehicles' 2 Hz histories go to ``Predictor.predict(history, mode, k)``; the K futures
  are cached per vehicle id with the time they were made;
* every ``plan_every`` steps (1 or 2 = 0.1 or 0.2 s) the cached futures are re-timed to now
  (vehicles without a prediction yet get constant velocity) and the MPC plans against
  them; between plans the plan's controls are played in time order;
* the control goes to ``env.step`` and the step's safety, progress and comfort are logged.

``mode``, ``cv`` and ``static`` are deterministic, so they give the planner one sample
(K identical samples would only cost solve time). :func:`run_episode` takes and returns
plain dicts so that it runs unchanged in a worker process or a Ray task.
"""

from __future__ import annotations

import json
import math
import time
import zlib
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from benchmarks import adapters
from benchmarks.stats import percentile

SIM_DT = 0.1  # s per env.step (the simulator contract)
NEAR_MISS_TTC = 1.5  # s: a step with TTC below this is a near miss
MET_RADIUS = 30.0  # m: a vehicle closer than this at some step counts as "met"
LEARNED_MODES = ("controlled", "random", "mode")
BASELINE_MODES = ("cv", "static")
MODES = LEARNED_MODES + BASELINE_MODES


@dataclass
class EpisodeSpec:
    """Everything that defines one episode (and nothing that depends on where it runs)."""

    scenario: str
    mode: str
    k: int
    episode: int  # index within (scenario, mode, k); the same index = the same traffic
    seed: int  # simulator seed, shared by every mode and K of this episode index
    checkpoint: str | None = None  # None for cv / static
    max_steps: int | None = None  # cap on env steps (None: the scenario's time limit)
    predict_every: int = 5  # env steps between predictions (5 = 2 Hz)
    plan_every: int = 2  # env steps between MPC solves (2 = 0.2 s)
    predict_agents: int = 8  # nearest vehicles predicted and handed to the planner
    speed_factor: float = 1.0  # desired speed = factor x speed limit
    sim_options: dict = field(default_factory=dict)  # passed to sim.make
    planner_options: dict = field(default_factory=dict)  # PlannerConfig fields
    record: str | None = None  # GIF path, or None

    @property
    def key(self) -> str:
        """Identity of the episode in episodes.jsonl (resume skips finished keys)."""
        return f"{self.scenario}|{self.mode}|k{self.k}|e{self.episode}"

    @property
    def planner_k(self) -> int:
        """Samples the planner receives: K for the stochastic modes, 1 for the deterministic ones."""
        return self.k if self.mode in ("controlled", "random") else 1

    def to_dict(self) -> dict:
        return asdict(self)


def episode_seed(base_seed: int, scenario: str, episode: int) -> int:
    """Simulator seed of one episode index: independent of mode, K and run order."""
    return (base_seed * 1_000_003 + zlib.crc32(scenario.encode()) + episode * 7919) % (2**31 - 1)


_PREDICTORS: dict[str, object] = {}


def load_predictor(checkpoint: str | None):
    """The predictor for a checkpoint (or the model-free baseline), cached per process."""
    from predictor.api import Predictor

    name = checkpoint or "<baseline>"
    if name not in _PREDICTORS:
        _PREDICTORS[name] = Predictor.baseline() if checkpoint is None else Predictor.from_checkpoint(checkpoint)
    return _PREDICTORS[name]


class PredictionCache:
    """The latest futures per vehicle id, with the time they were predicted."""

    def __init__(self) -> None:
        self.tracks: dict[int, np.ndarray] = {}  # id -> [K, 12, 2]
        self.origins: dict[int, np.ndarray] = {}  # id -> [2] position at prediction time
        self.times: dict[int, float] = {}

    def update(self, nb: adapters.Neighbours, futures: np.ndarray, now: float) -> None:
        """Store futures [A, K, 12, 2] of the vehicles ``nb`` predicted at ``now``."""
        for i, vid in enumerate(nb.ids.tolist()):
            self.tracks[vid] = futures[i]
            self.origins[vid] = nb.positions[i].copy()
            self.times[vid] = now

    def timed_from(self, nb: adapters.Neighbours, now: float, k: int) -> np.ndarray:
        """Futures of ``nb`` re-timed to start at ``now``: [A, k, 12, 2]; CV where none is cached."""
        out = adapters.constant_velocity_tracks(nb, k)
        for i, vid in enumerate(nb.ids.tolist()):
            if vid in self.tracks:
                tr = self.tracks[vid][None]  # [1, K, 12, 2]
                out[i] = adapters.shift_tracks(tr, self.origins[vid][None], now - self.times[vid])[0]
        return out


_PLANNERS: dict[str, object] = {}


def make_planner(spec: EpisodeSpec):
    """The MPC planner for this episode: built once per process and config, reset per episode.

    ``reset()`` forgets warm starts, the committed lane and the last plan, so an episode's
    outcome cannot depend on which episodes the process ran before.
    """
    from planner import MPCPlanner, PlannerConfig

    # no wall-clock budget by default: a budget makes outcomes depend on the machine's load
    options = {"samples": spec.planner_k, "max_obstacles": spec.predict_agents, "time_budget_ms": None}
    options.update(spec.planner_options)
    key = json.dumps(options, sort_keys=True, default=str)
    if key not in _PLANNERS:
        _PLANNERS[key] = MPCPlanner(PlannerConfig(**options))
    planner = _PLANNERS[key]
    planner.reset()
    return planner


def planner_dt(planner) -> float:
    """Seconds per control of the planner's plan (its grid, 0.2 s by contract)."""
    cfg = getattr(planner, "config", None) or getattr(planner, "cfg", None)
    return float(getattr(cfg, "dt", 0.2))


def _levels(spec: EpisodeSpec) -> np.ndarray | None:
    """Semantic latent levels of the samples (controlled: linspace(0.1, 0.9, K))."""
    if spec.mode == "controlled":
        return np.linspace(0.1, 0.9, spec.k) if spec.k > 1 else np.array([0.5])
    return None


def _predict(predictor, nb: adapters.Neighbours, spec: EpisodeSpec, step: int) -> np.ndarray:
    """Futures [A, planner_k, 12, 2] of the vehicles ``nb``."""
    if len(nb) == 0:
        return np.zeros((0, spec.planner_k, adapters.PRED_T, 2))
    seed = (spec.seed * 131 + step) % (2**31 - 1)  # random mode: reproducible draws per call
    fut = predictor.predict(nb.history.astype(np.float32), spec.mode, spec.planner_k,
                            headings=nb.headings.astype(np.float32), sizes=nb.sizes.astype(np.float32),
                            seed=seed)
    fut = np.asarray(fut, dtype=np.float64)  # [A, K, 12, 2]
    if fut.shape != (len(nb), spec.planner_k, adapters.PRED_T, 2):
        raise RuntimeError(f"predictor returned shape {fut.shape}, expected {(len(nb), spec.planner_k, 12, 2)}")
    return fut


def replace_non_finite(fut: np.ndarray, nb: adapters.Neighbours) -> tuple[np.ndarray, int]:
    """Constant velocity for agents whose predicted futures are not finite; (futures, agents replaced)."""
    bad = ~np.isfinite(fut).all(axis=(1, 2, 3))  # [A]
    if bad.any():
        fut = fut.copy()
        fut[bad] = adapters.constant_velocity_tracks(nb, fut.shape[1])[bad]
    return fut, int(bad.sum())


class EpisodeLog:
    """Per-step measurements of one episode, reduced to one row at the end."""

    def __init__(self) -> None:
        self.speeds: list[float] = []
        self.ttc: list[float] = []
        self.dist: list[float] = []
        self.solve_ms: list[float] = []
        self.predict_ms: list[float] = []
        self.fallbacks = 0
        self.non_finite = 0  # predicted agents replaced by constant velocity (non-finite output)
        self.exposure: dict[int, int] = {}  # vehicle id -> steps within MET_RADIUS
        self.styles: dict[int, float] = {}
        self.labels: dict[int, str] = {}

    def observe(self, obs: dict, info: dict) -> None:
        """Log the state after one env.step."""
        self.speeds.append(float(obs["ego"][3]))
        self.ttc.append(float(info.get("min_ttc", math.inf)))
        self.dist.append(float(info.get("min_distance", math.inf)))
        nb = adapters.neighbours(obs)
        for vid, d in zip(nb.ids.tolist(), nb.distances.tolist()):
            if d < MET_RADIUS:
                self.exposure[vid] = self.exposure.get(vid, 0) + 1
        self.styles.update({int(k): float(v) for k, v in (info.get("styles") or {}).items()})
        self.labels.update({int(k): str(v) for k, v in (info.get("style_labels") or {}).items()})

    def styles_met(self) -> dict:
        """Vehicles met per style label, the mean aggressiveness met, and the dominant style."""
        counts: dict[str, int] = {}
        steps: dict[str, int] = {}
        for vid, n in self.exposure.items():
            lab = self.labels.get(vid, "unknown")
            counts[lab] = counts.get(lab, 0) + 1
            steps[lab] = steps.get(lab, 0) + n
        aggr = [self.styles[v] for v in self.exposure if v in self.styles]
        return {
            "styles_met": counts,
            "style_exposure_steps": steps,
            "aggressiveness_met": float(np.mean(aggr)) if aggr else math.nan,
            # the style the ego spent most vehicle-steps near; the grouping for "by driver style met"
            "dominant_style": max(steps, key=lambda s: (steps[s], s)) if steps else "none",
        }

    def jerk_rms(self) -> float:
        """RMS longitudinal jerk (m/s^3) from the ego speed at 10 Hz."""
        v = np.asarray(self.speeds)
        if v.size < 3:
            return math.nan
        jerk = np.diff(v, n=2) / SIM_DT**2
        return float(np.sqrt(np.mean(jerk**2)))

    def near_miss_events(self) -> int:
        """Number of times TTC dropped below the near-miss threshold."""
        below = np.asarray(self.ttc) < NEAR_MISS_TTC
        return int(below[0]) + int(np.sum(below[1:] & ~below[:-1])) if below.size else 0


def _finite(x: float) -> float | None:
    """JSON-safe number: None for inf / NaN."""
    return float(x) if x is not None and math.isfinite(x) else None


def _row(spec: EpisodeSpec, log: EpisodeLog, last: dict, steps: int, terminated: bool, wall: float) -> dict:
    """The episodes.jsonl row of a finished episode."""
    partner = last.get("collision_with")
    collided = bool(last.get("collision", False))
    row = {
        "key": spec.key, "status": "ok", "scenario": spec.scenario, "mode": spec.mode, "k": spec.k,
        "episode": spec.episode, "seed": spec.seed, "checkpoint": spec.checkpoint,
        "steps": steps, "sim_time_s": round(steps * SIM_DT, 3), "terminated": terminated,
        "collision": collided,
        "collision_time_s": round(float(last.get("time", steps * SIM_DT)), 3) if collided else None,
        "collision_with": int(partner) if collided and partner is not None else None,
        "collision_with_style": log.labels.get(int(partner), "unknown") if collided and partner is not None else None,
        "offroad": bool(last.get("offroad", False)),
        "progress_m": float(last.get("progress", 0.0)),
        "mean_speed": float(np.mean(log.speeds)) if log.speeds else 0.0,
        "min_ttc_s": _finite(min(log.ttc, default=math.inf)),
        "min_distance_m": _finite(min(log.dist, default=math.inf)),
        "near_miss": bool(np.any(np.asarray(log.ttc) < NEAR_MISS_TTC)),
        "near_miss_events": log.near_miss_events(),
        "near_miss_steps": int(np.sum(np.asarray(log.ttc) < NEAR_MISS_TTC)),
        "jerk_rms": _finite(log.jerk_rms()),
        "plans": len(log.solve_ms),
        "solve_ms_median": _finite(percentile(log.solve_ms, 50)),
        "solve_ms_p95": _finite(percentile(log.solve_ms, 95)),
        "fallbacks": log.fallbacks,
        "predictions": len(log.predict_ms),
        "predict_ms_median": _finite(percentile(log.predict_ms, 50)),
        "predict_non_finite": log.non_finite,
        "solve_ms": [round(x, 2) for x in log.solve_ms],
        "predict_ms": [round(x, 2) for x in log.predict_ms],
        "wall_s": round(wall, 2),
    }
    row.update(log.styles_met())
    row["aggressiveness_met"] = _finite(row["aggressiveness_met"])
    return row


def run_episode(spec_dict: dict, frame_sink: Callable[[dict], None] | None = None) -> dict:
    """Run one episode described by ``EpisodeSpec(**spec_dict)``; returns its jsonl row."""
    import sim

    spec = EpisodeSpec(**spec_dict)
    t_start = time.perf_counter()
    predictor = load_predictor(spec.checkpoint if spec.mode in LEARNED_MODES else None)
    planner = make_planner(spec)
    ctl_dt = planner_dt(planner)
    recorder = None
    if spec.record and frame_sink is None:
        from benchmarks.demo import GifRecorder

        recorder = GifRecorder(spec.record, title=f"{spec.scenario} · {spec.mode} · K={spec.k}",
                               frame_dt=spec.plan_every * SIM_DT)
        frame_sink = recorder.add
    env = sim.make(spec.scenario, seed=spec.seed, **spec.sim_options)
    try:
        obs, info = env.reset(seed=spec.seed)
        log, cache = EpisodeLog(), PredictionCache()
        plan, plan_step, step, terminated, last = None, 0, 0, False, dict(info)
        while spec.max_steps is None or step < spec.max_steps:
            now = step * SIM_DT
            nb = adapters.neighbours(obs, spec.predict_agents)
            if step % spec.predict_every == 0:
                t0 = time.perf_counter()
                fut = _predict(predictor, nb, spec, step)
                log.predict_ms.append(1e3 * (time.perf_counter() - t0))
                fut, bad = replace_non_finite(fut, nb)  # the planner must never see NaN
                log.non_finite += bad
                cache.update(nb, fut, now)
            if plan is None or step % spec.plan_every == 0:
                tracks = cache.timed_from(nb, now, spec.planner_k)
                plan = planner.plan(adapters.ego_state(obs), adapters.reference(obs, spec.speed_factor),
                                    adapters.obstacles(tracks, nb))
                plan_step = step
                log.solve_ms.append(float(plan.solve_ms))
                log.fallbacks += int(bool(plan.fallback))
                if frame_sink is not None:
                    frame_sink({"obs": obs, "plan": plan, "tracks": tracks, "levels": _levels(spec),
                                "mode": spec.mode, "time": now})
            idx = min(int(math.floor((step - plan_step) * SIM_DT / ctl_dt + 1e-9)), len(plan.controls) - 1)
            action = np.asarray(plan.controls[idx], dtype=np.float32)
            obs, _, terminated, truncated, info = env.step(action)
            step += 1
            last = dict(info)
            log.observe(obs, info)
            if terminated or truncated:
                break
        if recorder is not None:
            recorder.close()
        return _row(spec, log, last, step, bool(terminated), time.perf_counter() - t_start)
    finally:
        env.close()


def error_row(spec: EpisodeSpec, message: str, attempts: int) -> dict:
    """The row recorded for an episode that failed twice (never dropped)."""
    return {"key": spec.key, "status": "error", "scenario": spec.scenario, "mode": spec.mode, "k": spec.k,
            "episode": spec.episode, "seed": spec.seed, "checkpoint": spec.checkpoint,
            "error": message.strip().splitlines()[-1][:500] if message.strip() else "unknown error",
            "traceback": message[-4000:], "attempts": attempts}
