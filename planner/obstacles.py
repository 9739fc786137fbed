"""Predicted obstacles: validation, resampling onto the MPC grid, slot selection, collision geometry.

Two ways in, documented here once:

* ``validate_obstacles`` (used by ``MPCPlanner.plan``) raises ``common.errors.InputError``
  with one line naming the field on NaN / inf values or wrong shapes: the API caller's bug.
* ``sanitize_obstacles`` (for the simulation loop) drops every obstacle with a non-finite
  value or a bad size and issues one ``warnings.warn`` saying which; wrong array shapes it
  cannot repair still raise ``InputError``.

Collision geometry (rigorous for any relative orientation): the ego is covered by
``n`` discs along its body; each obstacle rectangle (length l, width w) by the ellipse
with semi-axes (l, w) / sqrt(2); a disc of radius r plus the margin m stays clear of it
when its centre lies outside the ellipse with semi-axes (l/sqrt2 + r + m, w/sqrt2 + r + m).
"""

from __future__ import annotations

import warnings

import numpy as np

from common.checks import COORD_LIMIT, float_array, number, within
from common.errors import InputError

from .types import Obstacles

SQRT2 = float(np.sqrt(2.0))


def _shape_check(obs: Obstacles) -> None:
    """Raise InputError on arrays whose shapes do not match [M, K, T, 2], [M, 2], [M, K, T]."""
    c = float_array(obs.centers, "Obstacles.centers")
    if c.ndim != 4 or c.shape[-1] != 2:
        raise InputError(f"Obstacles.centers: expected shape [M, K, T, 2], got {list(c.shape)}")
    m, k, t, _ = c.shape
    if m and (k < 1 or t < 1):
        raise InputError(f"Obstacles.centers: need K >= 1 samples and T >= 1 steps, got {list(c.shape)}")
    s = float_array(obs.sizes, "Obstacles.sizes")
    if s.shape != (m, 2):
        raise InputError(f"Obstacles.sizes: expected shape [{m}, 2], got {list(s.shape)}")
    if obs.headings is not None and float_array(obs.headings, "Obstacles.headings").shape != (m, k, t):
        raise InputError(f"Obstacles.headings: expected shape [{m}, {k}, {t}], got {list(np.shape(obs.headings))}")
    number(obs.dt, "Obstacles.dt", 0.0, 60.0, above=True)


def _bad_obstacles(obs: Obstacles) -> np.ndarray:
    """[M] bool: a non-finite or far-away (> COORD_LIMIT) centre, a non-finite heading, a size not in (0, 100] m."""
    c = np.asarray(obs.centers, dtype=float)
    bad = ~within(c, COORD_LIMIT).all(axis=(1, 2, 3))
    s = np.asarray(obs.sizes, dtype=float)
    bad |= ~(within(s, 100.0).all(axis=1) & (s > 0).all(axis=1))
    if obs.headings is not None:
        bad |= ~within(np.asarray(obs.headings, dtype=float), 1e3).all(axis=(1, 2))
    return bad


def validate_obstacles(obs: Obstacles) -> None:
    """API check: InputError (one line naming the field and obstacle) on bad shapes or values."""
    _shape_check(obs)
    bad = _bad_obstacles(obs)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"Obstacles: obstacle {i} has a NaN/inf centre or heading, or a non-positive size "
                         f"({int(bad.sum())} bad of {len(bad)}); use planner.sanitize_obstacles in a loop")


def sanitize_obstacles(obs: Obstacles) -> Obstacles:
    """Loop-safe: drop the obstacles with bad values (one warning); wrong shapes still raise InputError."""
    _shape_check(obs)
    bad = _bad_obstacles(obs)
    if not bad.any():
        return obs
    warnings.warn(f"planner: ignoring {int(bad.sum())} of {len(bad)} obstacles with NaN/inf or bad sizes "
                  f"(indices {np.flatnonzero(bad).tolist()})", RuntimeWarning, stacklevel=2)
    keep = ~bad
    heads = None if obs.headings is None else np.asarray(obs.headings)[keep]
    return Obstacles(np.asarray(obs.centers)[keep], np.asarray(obs.sizes)[keep], heads, obs.dt)


def resample(values: np.ndarray, dt_in: float, dt_out: float, n_out: int) -> np.ndarray:
    """Linear interpolation of [..., T, D] at dt_in..T dt_in onto dt_out..n_out dt_out (linear extrapolation)."""
    t_in = dt_in * np.arange(1, values.shape[-2] + 1)
    t_out = dt_out * np.arange(1, n_out + 1)
    if values.shape[-2] == 1:
        return np.repeat(values, n_out, axis=-2)
    i = np.clip(np.searchsorted(t_in, t_out, side="right") - 1, 0, len(t_in) - 2)
    w = ((t_out - t_in[i]) / (t_in[i + 1] - t_in[i]))[:, None]  # [n_out, 1]
    return values[..., i, :] * (1 - w) + values[..., i + 1, :] * w


def motion_headings(centers: np.ndarray, still_heading) -> np.ndarray:
    """Headings [M, K, N] from the motion of centres [M, K, N, 2].

    Where a centre moves less than 5 cm in a step, ``still_heading(points [S, 2]) -> [S]`` gives
    the heading instead; it is asked only for the obstacles that stand still at some step.
    """
    d = np.diff(centers, axis=2, prepend=centers[:, :, :1])  # [M, K, N, 2]
    d[:, :, 0] = d[:, :, 1] if centers.shape[2] > 1 else 0.0
    moving = np.linalg.norm(d, axis=-1) > 0.05  # m per step
    yaw = np.arctan2(d[..., 1], d[..., 0])
    still = ~moving.all(axis=(1, 2))  # [M]
    if not still.any():
        return yaw
    fallback = np.zeros(len(centers))
    fallback[still] = still_heading(centers[still, 0, 0])
    return np.where(moving, yaw, fallback[:, None, None])


def ellipse_axes(sizes: np.ndarray, disc_radius: float, margin: float) -> np.ndarray:
    """Semi-axes [M, 2] of the ellipse that ego disc centres must stay outside of."""
    return np.asarray(sizes, dtype=float) / SQRT2 + disc_radius + margin


def ego_discs(length: float, width: float, n: int) -> tuple[np.ndarray, float]:
    """Offsets [n] along the body (from the centre) and radius of n discs covering the ego rectangle."""
    seg = length / n
    offsets = -0.5 * length + seg * (np.arange(n) + 0.5)
    return offsets, float(np.hypot(0.5 * seg, 0.5 * width))


def heading_trig(headings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of the samples' headings [M, K, N]: the ``trig`` the geometry below takes (a scene keeps
    it, :attr:`planner.solve.Scene.trig`, since it is measured many times)."""
    return np.cos(headings), np.sin(headings)


def ellipse_measure(states: np.ndarray, centers: np.ndarray, trig: tuple[np.ndarray, np.ndarray], axes: np.ndarray,
                    offsets: np.ndarray) -> np.ndarray:
    """[M, K, N] ellipse measure (min over the ego discs; >= 0 means clear) of ego states [N, >=3].

    centers [M, K, N, 2], trig the cos and sin [M, K, N] of their headings (:func:`heading_trig`),
    axes [M, 2], the same quantity the MPC constrains.
    """
    cy, sy = np.cos(states[:, 2]), np.sin(states[:, 2])  # [N]
    px = states[:, 0, None] + offsets[None] * cy[:, None]  # [N, n]
    py = states[:, 1, None] + offsets[None] * sy[:, None]
    dx = px[None, None] - centers[..., 0, None]  # [M, K, N, n]
    dy = py[None, None] - centers[..., 1, None]
    c, s = trig[0][..., None], trig[1][..., None]
    u = (c * dx + s * dy) / axes[:, 0, None, None, None]
    w = (-s * dx + c * dy) / axes[:, 1, None, None, None]
    return (u**2 + w**2 - 1.0).min(axis=3)


def clearance(states: np.ndarray, centers: np.ndarray, trig: tuple[np.ndarray, np.ndarray], axes: np.ndarray,
              offsets: np.ndarray) -> np.ndarray:
    """[N] min ellipse measure over obstacles and samples (inf without obstacles)."""
    if centers.shape[0] == 0:
        return np.full(len(states), np.inf)
    return ellipse_measure(states, centers, trig, axes, offsets).reshape(-1, len(states)).min(axis=0)


def fill_slots(states: np.ndarray, centers: np.ndarray, trig: tuple[np.ndarray, np.ndarray], axes: np.ndarray,
               offsets: np.ndarray, slots: int, far: np.ndarray) -> np.ndarray:
    """[N, C, 7] per step: the C samples nearest (ellipse measure) the expected states [N, >=3].

    Columns x, y, cos, sin, a, b, active; unused slots sit at `far` [2], switched off.
    """
    n = len(states)
    out = np.zeros((n, slots, 7))
    out[..., 0], out[..., 1], out[..., 2], out[..., 4], out[..., 5] = far[0], far[1], 1.0, 5.0, 5.0
    m, k = centers.shape[:2]
    if m == 0:
        return out
    h = ellipse_measure(states, centers, trig, axes, offsets).reshape(m * k, n)  # [M*K, N]
    take = min(slots, m * k)
    pick = np.argsort(h, axis=0, kind="stable")[:take]  # [take, N] pair indices, nearest first
    cx = centers[..., 0].reshape(m * k, n)
    cy = centers[..., 1].reshape(m * k, n)
    ax = np.repeat(axes, k, axis=0)  # [M*K, 2]
    steps = np.arange(n)[None, :]
    out[:, :take, 0] = cx[pick, steps].T
    out[:, :take, 1] = cy[pick, steps].T
    out[:, :take, 2] = trig[0].reshape(m * k, n)[pick, steps].T
    out[:, :take, 3] = trig[1].reshape(m * k, n)[pick, steps].T
    out[:, :take, 4] = ax[pick, 0].T
    out[:, :take, 5] = ax[pick, 1].T
    out[:, :take, 6] = 1.0
    return out


def select_relevant(centers: np.ndarray, sizes: np.ndarray, ego_xy: np.ndarray, ego_path: np.ndarray,
                    reach: np.ndarray, max_m: int) -> np.ndarray:
    """Indices (nearest first) of at most max_m obstacles that can come near the ego.

    centers [M, K, N, 2] on the MPC grid; ego_path [N, 2] the expected ego positions;
    reach [N] the farthest the ego can be from its current position at each step. An
    obstacle whose every sample stays out of that reach (plus both sizes) cannot collide.
    """
    if centers.shape[0] == 0:
        return np.zeros(0, dtype=int)
    from_now = np.linalg.norm(centers - ego_xy, axis=-1)  # [M, K, N]
    extent = np.linalg.norm(sizes, axis=1)[:, None, None] + 5.0
    can_reach = (from_now <= reach[None, None] + extent).any(axis=(1, 2))
    near = np.linalg.norm(centers - ego_path[None, None], axis=-1).min(axis=(1, 2))  # [M]
    order = [i for i in np.argsort(near) if can_reach[i]]
    return np.array(order[:max_m], dtype=int)


def resample_headings(headings: np.ndarray, dt_in: float, dt_out: float, n_out: int) -> np.ndarray:
    """Headings [M, K, T] onto the MPC grid [M, K, N] (interpolated on the unwrapped angle)."""
    unwrapped = np.unwrap(np.asarray(headings, dtype=float), axis=-1)
    return resample(unwrapped[..., None], dt_in, dt_out, n_out)[..., 0]


def fit_samples(values: np.ndarray, k: int) -> np.ndarray:
    """[M, K0, ...] -> [M, k, ...]: fewer samples than slots are repeated cyclically (duplicates are harmless)."""
    k0 = values.shape[1]
    if k0 > k:
        raise InputError(f"Obstacles.centers: {k0} samples per obstacle but the planner has {k} sample slots "
                         f"(PlannerConfig.samples); every sample must be constrained")
    return values[:, np.arange(k) % k0]
