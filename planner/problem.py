"""The optimal-control problem of one ``plan()`` call, as numbers: its scene, bounds, guess and desired speed.

:mod:`planner.nlp` states the problem once, symbolically; this module fills in what changes per
call: the predicted obstacles on the MPC grid (:func:`prepare_obstacles`, a
:class:`planner.solve.Scene`, with :func:`without_standing_hits` for a standing ego), the speed
bounds the rate limits can reach (:func:`speed_bounds`), a dynamically consistent first guess
rolled out by pure pursuit and IDM (:func:`rollout_guess`), the desired speed behind a leader
(:func:`headway_speed`) and whether the start is already infeasible (:func:`cut_through`).
Pure functions of the config and their arguments; imported by :mod:`planner.strategy` and
:mod:`planner.mpc`.
"""

from __future__ import annotations

import math

import numpy as np

from common.kinematics import IDM_ACCEL, IDM_DECEL, IDM_GAP, IDM_HEADWAY, idm_accel, rk4_floats

from . import fallback
from .config import PlannerConfig
from .nlp import NZ, Layout
from .obstacles import (
    clearance,
    ellipse_axes,
    ellipse_measure,
    fit_samples,
    motion_headings,
    resample,
    resample_headings,
    select_relevant,
)
from .reference import Polyline, nearest_lane_headings
from .solve import Scene
from .types import Obstacles

PAD_OFFSET = 500.0  # m: unused obstacle slots sit this far away (and are switched off)
STANDING_SPEED = 0.5  # m/s: the ego counts as standing (``ignore_standing_hits``)


def prepare_obstacles(cfg: PlannerConfig, obstacles: Obstacles, ego: np.ndarray, lines: list[Polyline | None],
                      path: np.ndarray, disc_radius: float) -> Scene:
    """Resample onto the MPC grid, pick the M relevant nearest, pack the slots (padding switched off)."""
    n = cfg.horizon
    m_slots, k_slots = cfg.max_obstacles, cfg.samples
    if len(obstacles.centers) == 0:
        return Scene(np.zeros((0, k_slots, n, 2)), np.zeros((0, k_slots, n)), np.zeros((0, 2)),
                     ego[:2] + PAD_OFFSET)
    centers = fit_samples(np.asarray(obstacles.centers, dtype=float), k_slots)  # [M0, K, T, 2]
    centers = resample(centers, obstacles.dt, cfg.dt, n)  # [M0, K, N, 2]
    sizes = np.asarray(obstacles.sizes, dtype=float)
    t = cfg.dt * np.arange(1, n + 1)
    reach = ego[3] * t + 0.5 * cfg.accel_bounds[1] * t**2 + cfg.ego_length
    idx = select_relevant(centers, sizes, ego[:2], path, reach, m_slots)
    centers = centers[idx]
    if obstacles.headings is not None:
        heads = resample_headings(fit_samples(np.asarray(obstacles.headings, dtype=float)[idx], k_slots),
                                  obstacles.dt, cfg.dt, n)
    else:  # from the motion; a car standing still points along its nearest lane
        heads = motion_headings(centers, lambda xy: nearest_lane_headings(xy, lines))
    return Scene(centers, heads, ellipse_axes(sizes[idx], disc_radius, cfg.margin).reshape(-1, 2),
                 ego[:2] + PAD_OFFSET)


def without_standing_hits(cfg: PlannerConfig, state: np.ndarray, scene: Scene, offsets: np.ndarray) -> Scene:
    """(``ignore_standing_hits``) While the ego stands, the steps at which a sample covers it where it
    stands are not constrained (moved to ``scene.far``): a car that drives into a standing ego is not
    the ego's to avoid (the at-fault rule), and no plan that stays could."""
    if not cfg.ignore_standing_hits or state[3] > STANDING_SPEED or scene.centers.shape[0] == 0:
        return scene
    pose = np.tile(np.array([state[0], state[1], state[2], 0.0]), (scene.centers.shape[2], 1))
    hit = ellipse_measure(pose, scene.centers, scene.trig, scene.axes, offsets) < 0.0  # [m, K, N]
    if not hit.any():
        return scene
    centers = scene.centers.copy()
    centers[hit] = scene.far
    return Scene(centers, scene.headings, scene.axes, scene.far)


def speed_bounds(cfg: PlannerConfig, v0: float, a0: float, limit: float) -> tuple[np.ndarray, np.ndarray]:
    """[N] speed bounds at steps 1..N, relaxed only where the rate limits make [0, limit] unreachable."""
    n = cfg.horizon
    k = np.arange(1, n + 1)
    a_dn = np.maximum(cfg.accel_bounds[0], a0 - cfg.jerk_bound * cfg.dt * k)
    a_up = np.minimum(cfg.accel_bounds[1], a0 + cfg.jerk_bound * cfg.dt * k)
    v_min = v0 + cfg.dt * np.cumsum(a_dn)  # slowest reachable speeds
    v_max = v0 + cfg.dt * np.cumsum(a_up)  # fastest
    hi = np.maximum(limit, np.minimum.accumulate(v_min) + 1e-3)
    lo = np.minimum(0.0, v_max - 1e-3)
    return lo, hi


def rollout_guess(cfg: PlannerConfig, lay: Layout, init: np.ndarray, line: Polyline, v_des: float,
                  scene: Scene) -> np.ndarray:
    """A dynamically consistent first guess: the roll-out that steers onto `line` (pure pursuit) and follows
    the nearest sample ahead (IDM) within the rate limits, so it closes every dynamics gap."""
    z = np.zeros((lay.n + 1, NZ))
    w = np.zeros((lay.n, 4))
    z[0, :6] = init
    state, (a, d) = tuple(float(v) for v in init[:4]), (float(init[4]), float(init[5]))
    s_line = float(line.project(init[None, :2])[0][0])  # then advanced along the local tangent
    for k in range(lay.n):  # plain floats: this loop runs on every cold start
        a_want = _clip(idm(cfg, z[k, :4], v_des, scene, k), *cfg.accel_bounds)
        d_want = fallback.pure_pursuit(z[k, :4], line, cfg.wheelbase, cfg.steer_bound, s=s_line)
        jerk = _clip((a_want - a) / cfg.dt, -cfg.jerk_bound, cfg.jerk_bound)
        rate = _clip((d_want - d) / cfg.dt, -cfg.steer_rate_bound, cfg.steer_rate_bound)
        a, d = a + cfg.dt * jerk, d + cfg.dt * rate
        nxt = rk4_floats(*state, a, d, cfg.dt, cfg.wheelbase)
        s_line, state = fallback.advance_arc(line, s_line, state, nxt), nxt
        w[k, :2] = jerk, rate
        z[k + 1, :6] = (*state, a, d)
    return lay.join(z, w)


def idm(cfg: PlannerConfig, state: np.ndarray, v_des: float, scene: Scene, k: int) -> float:
    """Intelligent-driver acceleration behind the nearest obstacle sample ahead at step k (taken as standing).

    The free-road term is :func:`common.kinematics.idm_accel`'s. The leader term is IDM's
    with closing speed = v, but its desired gap is *not* clipped at 0 as ``idm_accel``
    clips it: the cold roll-out is not clipped at v = 0 either, and at speeds in about
    (-4.5, -1.9) m/s the desired gap is negative, where ``idm_accel(v, v_desired, gap,
    closing=v)`` would give other guesses and so other plans.
    """
    v, v_desired = float(state[3]), max(v_des, 0.5)
    free = idm_accel(v, v_desired)
    gap = gap_ahead(state, scene, k, cfg.ego_length)
    if gap is None:
        return free
    wanted = IDM_GAP + IDM_HEADWAY * v + v * v / (2.0 * math.sqrt(IDM_ACCEL * IDM_DECEL))
    return free - IDM_ACCEL * (wanted / gap) ** 2


def gap_ahead(state, scene: Scene, k: int, ego_length: float) -> float | None:
    """Bumper gap (>= 0.5 m) to the nearest sample at step k ahead in the ego's path; None when none blocks.

    A sample blocks when it lies ahead of the ego and within its obstacle's semi-axis b + 0.5 m of the
    ego's heading line (the cold roll-out asks once per step)."""
    if scene.centers.shape[0] == 0:
        return None
    xs, ys, axes = scene.samples_by_step
    cy, sy = math.cos(state[2]), math.sin(state[2])
    rx, ry = xs[k] - float(state[0]), ys[k] - float(state[1])
    ahead = rx * cy + ry * sy
    blocks = (ahead > 0) & (np.abs(-rx * sy + ry * cy) < axes[:, 1] + 0.5)
    if not blocks.any():
        return None
    return max(float((ahead[blocks] - axes[blocks, 0] - 0.5 * ego_length).min()), 0.5)


def headway_speed(cfg: PlannerConfig, line: Polyline, half_width: float, s_ego: float, scene: Scene,
                  disc_radius: float) -> float:
    """The speed the cost asks for behind the nearest sample ahead in the lane: the one at which the
    gap would be ``headway_gap`` + ``headway_s`` x speed (inf without a leader or with headway_s = 0).

    The collision constraints only keep the ego off the samples; without this the desired speed
    pulls it up to any leader, at a gap no prediction error can be absorbed in (a leader that
    brakes harder than its samples say). A leader is a sample one step on whose centre lies in the
    lane (within ``half_width`` of its centreline) ahead of the ego; the gap runs along the lane,
    bumper to bumper (the obstacle's half-length taken as l / sqrt 2, the ellipse's)."""
    if cfg.headway_s <= 0.0 or scene.centers.shape[0] == 0:
        return np.inf
    k = scene.centers.shape[1]
    s, lat = line.project(scene.centers[:, :, 0].reshape(-1, 2))
    half = np.repeat(scene.axes[:, 0] - disc_radius - cfg.margin, k)  # [m * K]
    gap = s - s_ego - half - 0.5 * cfg.ego_length
    ahead = (np.abs(lat) < half_width) & (s > s_ego)
    if not ahead.any():
        return np.inf
    return max(float(gap[ahead].min()) - cfg.headway_gap, 0.0) / cfg.headway_s


def cut_through(state: np.ndarray, scene: Scene, offsets: np.ndarray, dt: float) -> bool:
    """True when a sample already covers where the ego is one step on (at its speed and heading): no
    control moves the ego far enough in one step, so no plan can clear it (an infeasible start)."""
    if scene.centers.shape[0] == 0:
        return False
    step = state[:2] + dt * state[3] * np.array([np.cos(state[2]), np.sin(state[2])])
    pose = np.array([[step[0], step[1], state[2], state[3]]])
    first = (scene.trig[0][:, :, :1], scene.trig[1][:, :, :1])  # the samples one step on
    return bool(clearance(pose, scene.centers[:, :, :1], first, scene.axes, offsets)[0] < 0.0)


def _clip(v: float, lo: float, hi: float) -> float:
    """min(max(v, lo), hi) for a float (np.clip costs ~5 us per scalar)."""
    return min(max(float(v), lo), hi)
