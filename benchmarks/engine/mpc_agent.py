"""The built-in agent: the predictor's futures of the nearest vehicles, and the MPC planning against them.

Per step ``i`` (0.1 s) of :meth:`PredictionMPCAgent.act`:

* every ``predict_every`` steps (5 = 2 Hz, 1 = every step) the nearest ``predict_agents``
  vehicles' 2 Hz histories go to ``Predictor.predict(history, mode, k)``; the K futures are
  cached per vehicle id with the time they were made (agents whose futures are not finite
  get constant velocity: the planner never sees NaN);
* every ``plan_every`` steps (1 or 2 = 0.1 or 0.2 s) the cached futures are re-timed to now
  (vehicles without a prediction yet get constant velocity) and the MPC plans against them;
  between plans the plan's controls are played in time order.

The modes that decode a model get the road too (``spec.use_map``): the observed lanes drawn as
the recorder draws a scene's map (``sim.observation.observation_map``). In the ``inferred``
mode a :class:`predictor.style.StyleEstimator` follows every observed vehicle at 2 Hz and each
prediction places a vehicle's samples at its belief's quantiles.

In the ``oracle`` mode the futures come from the simulator itself: ``env.foresee`` runs a copy of
the world 6 s on with the ego playing the rest of its current plan (then following its lane),
through the ``attach(env)`` hook of the loop; the copy is exact on both backends, and slow
(it is timed as ``predict_ms``).

Deterministic modes give the planner one sample (``Mode.planner_k``). Predictors and
planners are expensive to build, so :class:`AgentCaches` keeps one per checkpoint and per
planner configuration for the life of a worker process; ``planner.reset()`` makes an
episode's outcome independent of the episodes run before it.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np

from benchmarks.engine import adapters
from common.errors import InputError
from common.modes import Mode
from common.timegrid import FUTURE_FRAMES, SIM_DT, STEPS_PER_FRAME
from sim.observation import observation_map


class AgentCaches:
    """Predictors (per checkpoint) and planners (per configuration) built once and reused."""

    def __init__(self) -> None:
        self._predictors: dict[str, object] = {}
        self._planners: dict[str, object] = {}

    def predictor(self, checkpoint: str | None):
        """The predictor of ``checkpoint`` (None: the model-free cv/static baseline)."""
        from predictor.api import Predictor

        name = checkpoint or "<baseline>"
        if name not in self._predictors:
            self._predictors[name] = (Predictor.baseline() if checkpoint is None
                                      else Predictor.from_checkpoint(checkpoint))
        return self._predictors[name]

    def planner(self, options: dict):
        """An MPCPlanner for these PlannerConfig fields, reset for a new episode."""
        from planner import MPCPlanner, make_config

        key = json.dumps(options, sort_keys=True, default=str)
        if key not in self._planners:
            self._planners[key] = MPCPlanner(make_config(**options))
        planner = self._planners[key]
        planner.reset()
        return planner


def planner_options(spec) -> dict:
    """PlannerConfig fields of an episode: its samples and obstacles, then the user's options.

    No wall-clock budget by default: a budget makes outcomes depend on the machine's load.
    """
    options = {"samples": Mode(spec.mode).planner_k(spec.k), "max_obstacles": spec.predict_agents,
               "time_budget_ms": None}
    options.update(spec.planner_options)
    return options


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


def replace_non_finite(fut: np.ndarray, nb: adapters.Neighbours) -> tuple[np.ndarray, int]:
    """Constant velocity for agents whose predicted futures are not finite; (futures, agents replaced)."""
    bad = ~np.isfinite(fut).all(axis=(1, 2, 3))  # [A]
    if bad.any():
        fut = fut.copy()
        fut[bad] = adapters.constant_velocity_tracks(nb, fut.shape[1])[bad]
    return fut, int(bad.sum())


class PredictionMPCAgent:
    """Predictor + MPC (see the module docstring); ``last_frame`` holds what the latest plan saw."""

    def __init__(self, spec, predictor, planner) -> None:
        self.spec, self.predictor, self.planner = spec, predictor, planner
        self.mode = Mode(spec.mode)
        self.k = self.mode.planner_k(spec.k)
        self.levels = self.mode.default_levels(self.k, len(getattr(predictor, "semantic_dims", [0])))
        self.control_dt = float(planner.cfg.dt)
        self.env = None  # the simulator, for the oracle (attach)
        self.style = predictor.style_estimator() if self.mode.uses_beliefs else None
        self.reset(spec.seed, {})

    @classmethod
    def from_spec(cls, spec, caches: AgentCaches | None = None) -> PredictionMPCAgent:
        """The agent of one episode, its predictor and planner taken from ``caches``."""
        caches = caches or AgentCaches()
        predictor = caches.predictor(spec.checkpoint if Mode(spec.mode).needs_model else None)
        return cls(spec, predictor, caches.planner(planner_options(spec)))

    def attach(self, env) -> None:
        """The episode's env (the loop calls this before reset); only the oracle reads it."""
        self.env = env

    def reset(self, seed: int, info: dict) -> None:
        """A new episode: no warm starts, no committed lane, no cached futures."""
        self.planner.reset()
        self.seed, self.step = int(seed), 0
        self.cache = PredictionCache()
        if self.style is not None:
            self.style.reset()
        self.plan, self.plan_step = None, 0
        self.solve_ms: list[float] = []
        self.predict_ms: list[float] = []
        self.fallbacks, self.non_finite = 0, 0
        self.plan_statuses: dict[str, int] = {}  # Plan.status -> plans: ok, soft, or the fallback's cause
        self.agent_errors: dict[str, int] = {}  # what the agent caught and fell back on, by cause
        self.prediction_log: list[tuple[int, np.ndarray, np.ndarray]] = []  # (step, ids, futures used)
        self.last_frame: dict | None = None

    def _predict(self, nb: adapters.Neighbours, obs: dict) -> np.ndarray:
        """Futures [A, k, 12, 2] of the vehicles ``nb`` (random mode: reproducible draws per call)."""
        if len(nb) == 0:
            return np.zeros((0, self.k, FUTURE_FRAMES, 2))
        if self.mode.needs_simulator:
            return self._foresee(nb)
        extra = {"seed": (self.seed * 131 + self.step) % (2**31 - 1)}
        if self.mode.needs_model and self.spec.use_map:
            extra["map"] = observation_map(obs)
        if self.style is not None:
            extra["beliefs"] = self.style.beliefs(nb.ids)
        fut = self.predictor.predict(nb.history.astype(np.float32), self.mode, self.k,
                                     headings=nb.headings.astype(np.float32), sizes=nb.sizes.astype(np.float32),
                                     **extra)
        fut = np.asarray(fut, dtype=np.float64)
        if fut.shape != (len(nb), self.k, FUTURE_FRAMES, 2):
            raise RuntimeError(f"predictor returned shape {fut.shape}, expected {(len(nb), self.k, 12, 2)}")
        return fut

    def _foresee(self, nb: adapters.Neighbours) -> np.ndarray:
        """The simulator's own futures [A, 1, 12, 2] of ``nb``: the ego plays the rest of its plan.

        A vehicle that leaves the road in the copy stays where it was last; one gone within 0.5 s
        gets constant velocity."""
        if self.env is None:
            raise RuntimeError(f"mode {self.mode.value!r} needs the env: run the agent through benchmarks.engine.rollout")
        controls = np.zeros((0, 2))
        if self.plan is not None:
            played = self.step - self.plan_step
            horizon = int(round(len(self.plan.controls) * self.control_dt / SIM_DT))
            controls = np.asarray(self.plan.controls)[[self._control_index(i) for i in range(played, horizon)]]
        ids, poses = self.env.foresee(controls)
        out = adapters.constant_velocity_tracks(nb, 1)
        row = {vid: i for i, vid in enumerate(ids.tolist())}
        for a, vid in enumerate(nb.ids.tolist()):
            if vid in row and np.isfinite(poses[row[vid], 0, 0]):
                seen = np.isfinite(poses[row[vid], :, 0])
                last = np.maximum.accumulate(np.where(seen, np.arange(len(seen)), 0))
                out[a, 0] = poses[row[vid], last, :2]
        return out

    def _control_index(self, played: int) -> int:
        """Index into the plan's controls of the step ``played`` steps after it was made."""
        return min(int(math.floor(played * SIM_DT / self.control_dt + 1e-9)), len(self.plan.controls) - 1)

    def act(self, obs: dict, info: dict) -> np.ndarray:
        spec, step = self.spec, self.step
        now = step * SIM_DT
        nb = adapters.neighbours(obs, spec.predict_agents)
        if self.style is not None and step % STEPS_PER_FRAME == 0:  # its 2 Hz clock; every vehicle in view
            seen = adapters.neighbours(obs)
            self.style.observe(now, seen.ids, seen.positions, seen.headings, seen.sizes)
        if step % spec.predict_every == 0:
            t0 = time.perf_counter()
            fut = self._predict(nb, obs)
            self.predict_ms.append(1e3 * (time.perf_counter() - t0))
            fut, bad = replace_non_finite(fut, nb)
            self.non_finite += bad
            self.cache.update(nb, fut, now)
            self.prediction_log.append((step, nb.ids.copy(), fut))
        if self.plan is None or step % spec.plan_every == 0:
            tracks = self.cache.timed_from(nb, now, self.k)
            self.plan = self._plan(obs, tracks, nb)
            self.plan_step = step
            self.solve_ms.append(float(self.plan.solve_ms))
            self.fallbacks += int(bool(self.plan.fallback))
            self.plan_statuses[self.plan.status] = self.plan_statuses.get(self.plan.status, 0) + 1
            self.last_frame = {"obs": obs, "plan": self.plan, "tracks": tracks, "levels": self.levels,
                               "mode": self.mode, "time": now}
        idx = self._control_index(step - self.plan_step)
        self.step += 1
        return np.asarray(self.plan.controls[idx], dtype=np.float32)

    def _plan(self, obs: dict, tracks: np.ndarray, nb: adapters.Neighbours):
        """The planner's plan, or, on an input the planner rejects (a state the simulator produced, e.g. the
        ego turned across every lane so that no lane is observed), a straight emergency stop, its cause
        counted in ``agent_errors``: the agent never raises on the simulator's state."""
        if not np.asarray(obs["lane_mask"]).any():
            return self._stop("no_lane_observed")
        try:
            return self.planner.plan(adapters.ego_state(obs), adapters.reference(obs, self.spec.speed_factor),
                                     adapters.obstacles(tracks, nb))
        except InputError as exc:
            return self._stop(f"planner_input: {str(exc)[:80]}")

    def _stop(self, cause: str) -> EmergencyStop:
        self.agent_errors[cause] = self.agent_errors.get(cause, 0) + 1
        return EmergencyStop(self.control_dt)

    def episode_stats(self) -> dict:
        return {"solve_ms": self.solve_ms, "fallbacks": self.fallbacks, "predict_ms": self.predict_ms,
                "predict_non_finite": self.non_finite, "plan_statuses": dict(self.plan_statuses),
                "agent_errors": dict(self.agent_errors), "solver": self.planner.solver_identity()}


class EmergencyStop:
    """The plan of an agent whose planner could not be asked: brake at STOP_DECEL, wheels straight."""

    STOP_DECEL = -4.0  # m/s^2
    status, fallback, solve_ms = "emergency_stop", True, 0.0

    def __init__(self, dt: float, horizon_s: float = 2.0) -> None:
        self.controls = np.tile([self.STOP_DECEL, 0.0], (max(int(round(horizon_s / dt)), 1), 1))
