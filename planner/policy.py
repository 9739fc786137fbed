"""The driving policy's choices: which lanes to solve, which lane to commit to, a blameless stop, why a plan failed.

Pure functions of the candidates (:class:`planner.solve.Candidate`) and the scene;
:class:`planner.mpc.MPCPlanner` keeps the state they read (the committed lane, the last plan) and
:mod:`planner.fallback` the plans when nothing is clear. Imported by :mod:`planner.mpc`.
"""

from __future__ import annotations

import numpy as np

from .config import PlannerConfig
from .fallback import BrakePlans
from .obstacles import ellipse_measure
from .problem import STANDING_SPEED, cut_through
from .reference import Polyline
from .solve import Candidate, Scene
from .strategy import LaneSolver
from .types import Reference


def candidate_lanes(target: int | None, ref: Reference, lines: list[Polyline | None], drivable: np.ndarray,
                    lane_change: bool) -> list[int]:
    """The committed target first, then the ego lane and (``lane_change``) its drivable neighbours."""
    ego_lane = int(ref.ego_lane)
    order = [target] if target is not None else []
    order.append(ego_lane)
    if lane_change:
        order += [ego_lane - 1, ego_lane + 1]
    seen: list[int] = []
    for lane in order:
        if 0 <= lane < len(lines) and lines[lane] is not None and drivable[lane] and lane not in seen:
            seen.append(lane)
    return seen or [ego_lane]


def choose(cands: list[Candidate], target: int | None, cfg: PlannerConfig) -> Candidate | None:
    """Cheapest feasible lane, switching away from the committed target only when clearly better
    (``lane_switch_cost``, ``lane_hysteresis``)."""
    feasible = [c for c in cands if c.status == "ok"]
    if not feasible:
        return None

    def score(c: Candidate) -> float:
        return c.cost + (0.0 if c.lane == target else cfg.lane_switch_cost)
    best = min(feasible, key=score)
    current = next((c for c in feasible if c.lane == target), None)
    if current is not None and best is not current and score(best) > (1 - cfg.lane_hysteresis) * score(current):
        return current
    return best


def failure_cause(state: np.ndarray, scene: Scene, offsets: np.ndarray, dt: float, cands: list[Candidate]) -> str:
    """Why no candidate is a plan: ``infeasible_start`` (a sample already covers the ego's next position),
    ``slack_violation`` (a solution still hits a sample) or ``solver_failed``."""
    if cut_through(state, scene, offsets, dt):
        return "infeasible_start"
    if any(c.status == "slack_violation" for c in cands):
        return "slack_violation"
    return "solver_failed"


def hits_while_standing(states: np.ndarray, scene: Scene, offsets: np.ndarray) -> np.ndarray | None:
    """[m, K, N] where the samples overlap the ego's states [N+1, 4] at steps 1..N, when each of those is
    a step at which the ego stands (below STANDING_SPEED); None when a sample reaches it while it moves."""
    if scene.centers.shape[0] == 0:
        return np.zeros((0,) + scene.centers.shape[1:3], dtype=bool)
    hit = ellipse_measure(states[1:], scene.centers, scene.trig, scene.axes, offsets) < 0.0
    return None if (hit & (states[1:, 3] > STANDING_SPEED)).any() else hit


def blameless_stop(lanes: LaneSolver, init: np.ndarray, state: np.ndarray, reference: Reference,
                   lines: list[Polyline | None], drivable: np.ndarray, scene: Scene, brakes: BrakePlans
                   ) -> Candidate | None:
    """(``blameless_stop``) No lane has a clear plan: a stop in the ego's lane that no sample reaches while
    the ego still moves, or None. ``init``: the NLP's initial state.

    The braking plans along the ego's lane (``brakes``, gentlest first) are searched
    for one that every sample reaching it reaches only where it already stands (below
    ``STANDING_SPEED``): a car that drives into a standing ego is not the ego's to avoid (the at-fault
    rule; ``ignore_standing_hits`` applies it while the ego stands now). With those steps of those samples
    dropped (moved to ``scene.far``), the NLP is solved from scratch for the lane at desired speed 0 (the
    cold roll-out brakes to a stop within the rate limits), every other sample and the followers kept.
    Its plan is taken when, against every sample, it too is reached only where it stands, and it keeps to
    the road as any plan must (its corridor slack at most ``slack_tol``); it is then the lane's warm start."""
    offsets, lane = lanes.disc_offsets, int(reference.ego_lane)
    dropped = None
    for _, states in brakes:
        dropped = hits_while_standing(states, scene, offsets)
        if dropped is not None:
            break
    if dropped is None:
        return None
    centers = scene.centers.copy()
    centers[dropped] = scene.far
    stopping = Scene(centers, scene.headings, scene.axes, scene.far)
    warm = lanes.warm.pop(lane, None)  # the stop starts from the braking roll-out, not the lane's warm start
    s_ego = float(lines[lane].project(state[:2])[0][0])
    cand = lanes.solve(lane, init, state, s_ego, 0.0, reference, lines, drivable, stopping, urgent=True)
    on_road = float(np.max(cand.z[1:, 7])) - 1e-3 <= lanes.cfg.slack_tol  # the roll-outs' slacks carry 1e-3 extra
    if cand.usable and on_road and hits_while_standing(cand.z[:, :4], scene, offsets) is not None:
        lanes.remember(cand)
        return cand
    if warm is not None:
        lanes.warm[lane] = warm
    return None
