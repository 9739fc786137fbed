"""Surrogate safety measures: how close the ego came to a crash, from recorded trajectories with boxes.

Collisions are rare; near misses are not. These functions turn the recorded states of the ego and
the vehicles around it into continuous safety endpoints, in the sense of FHWA's *Surrogate Safety
Assessment Model* report (FHWA-RD-03-050): time to collision (TTC) for the pairs on a collision
course (rear-end and lane-change conflicts alike), time exposed and time integrated below a TTC
threshold (TET, TIT), the deceleration rate to avoid the crash (DRAC), the minimum gap and the
impact speed.

Inputs (every function): states in the layout ``x, y, yaw, speed, length, width`` (m, rad counter-
clockwise from +x, m/s along the yaw), ``ego`` [T, 6] and ``others`` [T, N, 6] sampled every ``dt``
s; a row holding a NaN is a vehicle absent at that step, and is ignored there.

Geometry: every vehicle is its box (length x width about its centre), never its centre point. The
gap between two boxes is the Euclidean distance between their nearest points (0 when they overlap).
TTC extrapolates both boxes with their current velocity vectors (speed along yaw; the yaw is held,
the boxes translate) and gives the first time they overlap, solved exactly on the separating axes:
along each of the four edge normals the projected centre offset moves linearly in time, so the
overlap times on that axis form an interval, and the boxes overlap exactly when all four intervals
do. The result is exact to floating-point rounding (far below 1e-6 s) for the constant-velocity
model; there is no time step and no horizon (any finite TTC is a collision course).

``ssm_metrics`` is what one episode or branch row gets; the building blocks are exported for reuse.
"""

from __future__ import annotations

import numpy as np

from common.errors import InputError

TTC_THRESHOLD = 1.5  # s: TET and TIT count the time below this TTC (SSAM's default)
# s: max DRAC is taken over the conflicts, the pair-steps with a TTC below this (or below the TTC threshold,
# if higher; SUMO's SSM device logs a conflict below 3 s by default). Beyond it a slight drift of a car
# in the next lane, extrapolated, is a collision course at any distance, and the DRAC of a fast car far
# behind (v_c / (2 TTC)) would outweigh the real conflicts.
CONFLICT_TTC = 3.0
_PARALLEL = 1e-12  # m/s: a relative speed along an axis below this is no motion along it


def _velocity(states: np.ndarray) -> np.ndarray:
    """Velocity vectors [..., 2] of states [..., 6]."""
    return states[..., 3:4] * np.stack([np.cos(states[..., 2]), np.sin(states[..., 2])], -1)


_CORNER_X = np.array([1.0, 1.0, -1.0, -1.0])  # around the box: front-left, front-right, rear-right, rear-left
_CORNER_Y = np.array([1.0, -1.0, -1.0, 1.0])


def _corners(states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Box corners of states [..., 6] in order around the box: x [..., 4], y [..., 4]."""
    c, s = np.cos(states[..., 2:3]), np.sin(states[..., 2:3])
    lx, ly = states[..., 4:5] / 2 * _CORNER_X, states[..., 5:6] / 2 * _CORNER_Y
    return states[..., 0:1] + lx * c - ly * s, states[..., 1:2] + lx * s + ly * c


def _point_edge_distance(px, py, cx, cy) -> np.ndarray:
    """Smallest distance [...] from 4 points (px, py [..., 4]) to the 4 edges of a box (cx, cy [..., 4])."""
    ax, ay = cx[..., None, :], cy[..., None, :]  # [..., 1, 4] edge starts
    ex, ey = np.roll(cx, -1, -1)[..., None, :] - ax, np.roll(cy, -1, -1)[..., None, :] - ay  # edge vectors
    qx, qy = px[..., :, None] - ax, py[..., :, None] - ay  # [..., 4, 4] point relative to each edge start
    t = np.clip((qx * ex + qy * ey) / np.maximum(ex * ex + ey * ey, 1e-12), 0.0, 1.0)
    dx, dy = qx - t * ex, qy - t * ey
    return np.sqrt((dx * dx + dy * dy).min(axis=(-2, -1)))


def _separating_axes(a: np.ndarray, b: np.ndarray):
    """Per pair and per edge normal k of the two boxes (states [..., 6], broadcast): the projected
    centre offset s [..., 4] (of b from a), its rate w [..., 4] under the relative velocity, and the
    sum of the two boxes' half extents h [..., 4]. The boxes overlap where |s| <= h on all four axes.
    s is NaN where either row holds a NaN (absent), so every comparison with it is False."""
    ca, sa, cb, sb = np.cos(a[..., 2]), np.sin(a[..., 2]), np.cos(b[..., 2]), np.sin(b[..., 2])
    # the axes (unit x, y): a's heading and normal, b's heading and normal
    ux = np.stack(np.broadcast_arrays(ca, -sa, cb, -sb), -1)
    uy = np.stack(np.broadcast_arrays(sa, ca, sb, cb), -1)

    def half(states, c, s):  # a box's half extent along each axis
        return (np.abs(states[..., 4:5] / 2 * (ux * c[..., None] + uy * s[..., None]))
                + np.abs(states[..., 5:6] / 2 * (uy * c[..., None] - ux * s[..., None])))

    dx, dy = (b[..., 0] - a[..., 0])[..., None], (b[..., 1] - a[..., 1])[..., None]
    vx = (b[..., 3] * cb - a[..., 3] * ca)[..., None]
    vy = (b[..., 3] * sb - a[..., 3] * sa)[..., None]
    absent = (np.isnan(a).any(-1) | np.isnan(b).any(-1))[..., None]  # any NaN field: absent
    return np.where(absent, np.nan, ux * dx + uy * dy), ux * vx + uy * vy, half(a, ca, sa) + half(b, cb, sb)


def _gap(a: np.ndarray, b: np.ndarray, overlap: np.ndarray) -> np.ndarray:
    ax, ay = _corners(a)
    bx, by = _corners(b)
    gap = np.minimum(_point_edge_distance(ax, ay, bx, by), _point_edge_distance(bx, by, ax, ay))
    gap = np.where(overlap, 0.0, gap)
    return np.where(np.isnan(a).any(-1) | np.isnan(b).any(-1), np.nan, gap)


def box_gap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Minimum distance (m) between two oriented boxes; 0 where they overlap, NaN where either is absent.

    ``a``, ``b``: states [..., 6] (x, y, yaw, speed, length, width; the speed is not used), broadcast
    against each other (e.g. the ego [T, 1, 6] against others [T, N, 6]). Returns [...]. For two
    disjoint convex polygons the nearest points are a corner of one and an edge of the other, so the
    gap is the smallest of the 32 corner-to-edge distances.
    """
    a, b = np.broadcast_arrays(np.asarray(a, np.float64), np.asarray(b, np.float64))
    s, _, h = _separating_axes(a, b)
    return _gap(a, b, _overlap(s, h))


def _ttc(s: np.ndarray, w: np.ndarray, h: np.ndarray) -> np.ndarray:
    moving = np.abs(w) > _PARALLEL
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-h - s) / w, (h - s) / w
    inside = np.abs(s) <= h  # a standing axis overlaps at all times or never
    lo = np.where(moving, np.minimum(t1, t2), np.where(inside, -np.inf, np.inf))
    hi = np.where(moving, np.maximum(t1, t2), np.where(inside, np.inf, -np.inf))
    first, last = lo.max(-1), hi.min(-1)  # the overlap times: the intersection of the four intervals
    course = (first <= last) & (last >= 0.0)
    return np.where(course, np.maximum(first, 0.0), np.inf)  # NaN rows compare False: inf


def pair_ttc(ego: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Time to collision (s) of the ego with each vehicle at each step: [T, N].

    ``ego`` [T, 6], ``others`` [T, N, 6]. The first time t >= 0 at which the two boxes overlap when
    both keep their current velocity vectors (see the module: exact, on the separating axes); 0 where
    they overlap now; ``inf`` where they are not on a collision course (diverging, parallel, passing
    clear) and where either vehicle is absent (a NaN row).
    """
    return _ttc(*_separating_axes(np.asarray(ego, np.float64)[:, None, :], np.asarray(others, np.float64)))


def pair_drac(ego: np.ndarray, others: np.ndarray, ttc: np.ndarray | None = None) -> np.ndarray:
    """Deceleration rate to avoid the crash (m/s^2) of the ego with each vehicle at each step: [T, N].

    DRAC = v_c^2 / (2 g_c): the deceleration that brings the pair's closing speed v_c to zero within
    the distance g_c left to contact, both along the line of the conflict, which is the direction of
    their relative velocity. With g_c = v_c x TTC it is v_c / (2 TTC); for a follower closing on its
    leader in a lane it is the usual dv^2 / (2 gap) (dv the speed difference, gap bumper to bumper).
    Defined only for pairs on a collision course that do not overlap yet (0 < TTC < inf; closing by
    construction); NaN elsewhere (diverging, absent, already overlapping). ``ttc``: :func:`pair_ttc`
    of the same arrays, if already computed.
    """
    ego, others = np.asarray(ego, np.float64), np.asarray(others, np.float64)
    ttc = pair_ttc(ego, others) if ttc is None else ttc
    closing = np.linalg.norm(_velocity(others) - _velocity(ego)[:, None, :], axis=-1)
    defined = np.isfinite(ttc) & (ttc > 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(defined, closing / (2.0 * ttc), np.nan)


def time_exposed(ttc: np.ndarray, dt: float = 0.1, threshold: float = TTC_THRESHOLD) -> float:
    """TET (s): the time the ego spent with its TTC below ``threshold``, sum of ``dt`` over those steps.

    ``ttc``: the ego's TTC per step [T] (the minimum over the vehicles; ``inf`` where none is on a
    collision course). A step of TTC 0 (the boxes overlap) counts.
    """
    return float(dt * np.count_nonzero(np.asarray(ttc, np.float64) < threshold))


def time_integrated(ttc: np.ndarray, dt: float = 0.1, threshold: float = TTC_THRESHOLD) -> float:
    """TIT (s^2): the sum over steps of (``threshold`` - TTC) x ``dt`` where TTC < ``threshold``.

    ``ttc`` as in :func:`time_exposed`; weighs each exposed step by how far below the threshold it is.
    """
    ttc = np.asarray(ttc, np.float64)
    below = ttc < threshold
    return float(dt * np.sum(threshold - ttc[below]))


def _overlap(s: np.ndarray, h: np.ndarray) -> np.ndarray:
    return (np.abs(s) <= h).all(-1)  # NaN (absent) compares False


def _impact(ego: np.ndarray, others: np.ndarray, overlap: np.ndarray) -> float | None:
    steps = np.flatnonzero(overlap.any(-1))
    if not len(steps):
        return None
    t = int(steps[0])
    dist = np.where(overlap[t], np.hypot(*(others[t, :, :2] - ego[t, :2]).T), np.inf)
    j = int(np.argmin(dist))
    return float(np.hypot(*(_velocity(ego[t]) - _velocity(others[t, j]))))


def impact_speed(ego: np.ndarray, others: np.ndarray) -> float | None:
    """Relative speed (m/s), |v_ego - v_other| as vectors, at the first step where the ego's box
    overlaps another's; None if no box ever overlaps. When several overlap at that step, the one whose
    centre is nearest (as the simulator names the collision partner). Arrays as in :func:`pair_ttc`."""
    ego, others = np.asarray(ego, np.float64), np.asarray(others, np.float64)
    s, _, h = _separating_axes(ego[:, None, :], others)
    return _impact(ego, others, _overlap(s, h))


def _min_gap(ego: np.ndarray, others: np.ndarray, s: np.ndarray, h: np.ndarray) -> float | None:
    """min over steps and vehicles of :func:`box_gap`, exact, computing it only where it can be the
    minimum: the largest separation on the four axes, max(|s| - h), is a lower bound of the gap, so only
    the pairs whose bound is below the gap of the pair with the smallest bound need the exact gap."""
    bound = np.maximum((np.abs(s) - h).max(-1), 0.0)  # [T, N], NaN where absent
    if not np.isfinite(bound).any():
        return None
    first = np.unravel_index(np.nanargmin(bound), bound.shape)
    best = float(box_gap(ego[first[0]], others[first]))
    t, j = np.nonzero(bound <= best + 1e-9)  # (the two are computed apart: rounding)
    return float(box_gap(ego[t], others[t, j]).min())


def _check(ego, others, dt: float, ttc_threshold: float) -> tuple[np.ndarray, np.ndarray]:
    ego, others = np.asarray(ego, np.float64), np.asarray(others, np.float64)
    if ego.ndim != 2 or ego.shape[1] != 6:
        raise InputError(f"ssm_metrics: ego must be [T, 6] (x, y, yaw, speed, length, width), got {ego.shape}")
    if others.ndim != 3 or others.shape[2] != 6 or others.shape[0] != ego.shape[0]:
        raise InputError(f"ssm_metrics: others must be [T, N, 6] with T = {ego.shape[0]}, got {others.shape}")
    if not (np.isfinite(dt) and dt > 0 and np.isfinite(ttc_threshold) and ttc_threshold > 0):
        raise InputError(f"ssm_metrics: dt and ttc_threshold must be > 0, got {dt}, {ttc_threshold}")
    return ego, others


def ssm_metrics(ego: np.ndarray, others: np.ndarray, dt: float = 0.1, ttc_threshold: float = TTC_THRESHOLD,
                collided: bool = False) -> dict:
    """The surrogate safety measures of one recorded run (one row's fields; None where undefined).

    ``ego`` [T, 6], ``others`` [T, N, 6] (layout and NaN rows as in the module), ``dt`` s between rows,
    ``ttc_threshold`` s for TET and TIT, ``collided``: whether the run ended in a collision. Returns

    - ``min_ttc_s``: the smallest :func:`pair_ttc` over steps and vehicles; None if no pair was ever on
      a collision course (0 if the boxes overlapped);
    - ``tet_s``, ``tit_s2``: :func:`time_exposed` and :func:`time_integrated` of the per-step minimum TTC;
    - ``max_drac_mps2``: the largest :func:`pair_drac` over the conflicts (TTC below ``CONFLICT_TTC`` or
      ``ttc_threshold``, the larger); None without one;
    - ``min_gap_m``: the smallest :func:`box_gap`; None if no other vehicle was ever present;
    - ``impact_speed_mps``: with ``collided``, :func:`impact_speed`; if no vehicle box overlaps in the
      record (a collision with a road object, which stands still), the ego's speed at the last step;
      None without a collision.
    """
    ego, others = _check(ego, others, dt, ttc_threshold)
    s, w, h = _separating_axes(ego[:, None, :], others)  # [T, N, 4] each
    ttc = _ttc(s, w, h)  # [T, N]
    step_ttc = ttc.min(-1) if ttc.shape[1] else np.full(len(ego), np.inf)
    drac = pair_drac(ego, others, ttc)
    drac = np.where(ttc < max(CONFLICT_TTC, ttc_threshold), drac, np.nan)
    impact = None
    if collided:
        impact = _impact(ego, others, _overlap(s, h))
        if impact is None and len(ego):
            impact = float(abs(ego[-1, 3]))
    finite_ttc = step_ttc[np.isfinite(step_ttc)]
    return {
        "min_ttc_s": float(finite_ttc.min()) if finite_ttc.size else None,
        "tet_s": time_exposed(step_ttc, dt, ttc_threshold),
        "tit_s2": time_integrated(step_ttc, dt, ttc_threshold),
        "max_drac_mps2": float(np.nanmax(drac)) if np.isfinite(drac).any() else None,
        "min_gap_m": _min_gap(ego, others, s, h),
        "impact_speed_mps": impact,
    }
