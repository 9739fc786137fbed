"""What ``Predictor.predict`` makes of its inputs: checked, agent by agent, and grouped by interaction range.

* Whole-call errors are an ``InputError``: a ``k`` that is not a positive integer, a history
  that is not a numeric [A, 4, 2] array, headings or sizes of the wrong shape or type, a
  negative size, ``levels`` outside [0, 1], of the wrong shape for the model's semantic dims
  ([k] / [A, k] for one, [k, D] / [A, k, D] for D) or given to a mode that ignores them,
  ``beliefs`` that are not [A, 2] positive Beta concentrations (NaN rows: none) or given to a
  mode other than ``inferred``.
* One agent's bad values spoil only that agent (:attr:`Inputs.bad`): an inf or huge
  (> ``COORD_LIMIT``) position, a NaN/inf heading at an observed frame, a NaN/inf size. It
  gets NaN futures and a warning naming it; the others are predicted as if it were not
  there. NaN positions mark missing frames (not bad); an agent with no observed frame gets
  NaN futures without a warning.
* :func:`interaction_groups`: agents further than ``INTERACTION_RANGE`` from every agent of a
  group (single linkage at the current frame) are predicted in a window of their own, so a
  far agent cannot move a near one's future. Each window is recentred (float64) on its mean
  current position before the model's float32 arithmetic, so map-frame coordinates of
  1e6-1e7 m lose no accuracy.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from common.checks import COORD_LIMIT, float_array, integer, within
from common.errors import InputError
from common.modes import Mode
from common.timegrid import PAST_FRAMES

INTERACTION_RANGE = 50.0  # m between two agents' current positions for them to share a window
MAX_K = 1000
DEFAULT_SIZE = (4.5, 1.9)  # length, width (m): a typical car
MOVING = 0.2  # m per 0.5 s step: below this a displacement says nothing about the heading


@dataclass
class Inputs:
    """One call's inputs after the checks: A agents, of which the ``usable`` ones go to the model."""

    history: np.ndarray  # float64 [A, 4, 2], NaN where missing (and for bad agents)
    mask: np.ndarray  # bool [A, 4] observed frames
    headings: np.ndarray | None  # float64 [A, 4] or None (from the history)
    sizes: np.ndarray  # float64 [A, 2]
    bad: np.ndarray  # bool [A] agents with bad values
    k: int
    levels: np.ndarray | None  # [k, D] or [A, k, D] in [0, 1] (D semantic dims), controlled only
    beliefs: np.ndarray | None  # [A, 2] Beta (alpha, beta) per agent, NaN rows = none; inferred only

    @property
    def usable(self) -> np.ndarray:
        """bool [A]: neither bad nor unobserved."""
        return ~self.bad & self.mask.any(-1)


def check_inputs(history, mode: Mode, k, levels, headings, sizes, beliefs=None, dims: int = 1) -> Inputs:
    """The checked inputs (see the module docstring); InputError on a whole-call error."""
    k = integer(k, "predict: k", 1, MAX_K)
    h = float_array(history, "predict: history")
    if h.ndim != 3 or h.shape[1:] != (PAST_FRAMES, 2):
        raise InputError(f"predict: history must be [agents, {PAST_FRAMES}, 2], got {list(h.shape)}")
    a = len(h)
    bad = (np.isinf(h) | (np.isfinite(h) & ~within(h, COORD_LIMIT))).any(axis=(1, 2))
    mask = np.isfinite(h).all(-1) & ~bad[:, None]
    head = None
    if headings is not None:
        head = float_array(headings, "predict: headings")
        if head.shape == (a,):
            head = np.repeat(head[:, None], PAST_FRAMES, axis=1)
        elif head.shape != (a, PAST_FRAMES):
            raise InputError(f"predict: headings must be [{a}] or [{a}, {PAST_FRAMES}], got {list(head.shape)}")
        bad |= (~within(head, 1e3) & mask).any(-1)
    size = np.tile(DEFAULT_SIZE, (a, 1)) if sizes is None else float_array(sizes, "predict: sizes")
    if size.shape != (a, 2):
        raise InputError(f"predict: sizes must be [{a}, 2] (length, width), got {list(size.shape)}")
    if (np.isfinite(size) & (size <= 0)).any():
        raise InputError(f"predict: sizes must be > 0, got {size[np.isfinite(size) & (size <= 0)][:3].tolist()}")
    bad |= ~within(size, 100.0).all(-1)
    if bad.any():
        warnings.warn(f"predict: agents {np.flatnonzero(bad).tolist()} have inf, huge or NaN positions, headings or "
                      "sizes: their futures are NaN, the others are predicted without them", RuntimeWarning,
                      stacklevel=3)
    return Inputs(np.where(mask[..., None], h, np.nan), mask, head, size, bad, k, _levels(mode, levels, a, k, dims),
                  _beliefs(mode, beliefs, a))


def _levels(mode: Mode, levels, a: int, k: int, dims: int) -> np.ndarray | None:
    """[k, D] or [A, k, D] levels; one semantic dim takes [k] or [A, k], D dims [k, D] or [A, k, D]."""
    if not mode.uses_levels:
        if levels is not None:
            raise InputError(f"predict: levels are only used by mode {Mode.CONTROLLED.value!r}, not {mode.value!r}")
        return None
    lv = mode.default_levels(k, dims) if levels is None else float_array(levels, "predict: levels")
    shapes = ((k,), (a, k)) if dims == 1 else ((k, dims), (a, k, dims))
    if lv.shape not in shapes:
        per = "" if dims == 1 else f" (a model with {dims} semantic dims: one level per dim)"
        raise InputError(f"predict: levels must be {list(shapes[0])} or {list(shapes[1])}{per}, got {list(lv.shape)}")
    if not np.isfinite(lv).all() or lv.min(initial=0.0) < 0 or lv.max(initial=0.0) > 1:
        raise InputError("predict: levels must lie in [0, 1]")
    return lv[..., None] if dims == 1 else lv


def _beliefs(mode: Mode, beliefs, a: int) -> np.ndarray | None:
    """[A, 2] Beta concentrations (NaN rows: no belief, the prior is used) for the inferred mode."""
    if not mode.uses_beliefs:
        if beliefs is not None:
            raise InputError(f"predict: beliefs are only used by mode {Mode.INFERRED.value!r}, not {mode.value!r}")
        return None
    if beliefs is None:
        return np.full((a, 2), np.nan)
    b = float_array(beliefs, "predict: beliefs")
    if b.shape != (a, 2):
        raise InputError(f"predict: beliefs must be [{a}, 2] (alpha, beta per agent), got {list(b.shape)}")
    known = np.isfinite(b).all(-1)
    if (np.isnan(b).any(-1) & ~np.isnan(b).all(-1)).any() or (b[known] <= 0).any() or np.isinf(b).any():
        raise InputError("predict: beliefs must be > 0 (a row of NaN = no belief)")
    return b


def interaction_groups(positions: np.ndarray, reach: float = INTERACTION_RANGE) -> list[np.ndarray]:
    """Indices of the agents of each group: single-linkage clusters of positions [A, 2] at ``reach``."""
    n = len(positions)
    label = np.full(n, -1)
    d = np.linalg.norm(positions[:, None] - positions[None], axis=-1) <= reach
    groups = []
    for start in range(n):
        if label[start] >= 0:
            continue
        label[start] = len(groups)
        todo, members = [start], [start]
        while todo:
            i = todo.pop()
            for j in np.flatnonzero(d[i] & (label < 0)):
                label[j] = len(groups)
                todo.append(j)
                members.append(j)
        groups.append(np.array(sorted(members)))
    return groups


def fill_missing(history: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Positions [A, 4, 2] with NaN frames filled by linear inter/extrapolation of the observed ones."""
    out = np.where(mask[..., None], history, 0.0).astype(np.float64)
    t = np.arange(PAST_FRAMES, dtype=np.float64)
    for a in np.flatnonzero(~mask.all(-1) & mask.any(-1)):  # only agents with holes (rare)
        obs = np.flatnonzero(mask[a])
        if len(obs) == 1:
            out[a] = history[a, obs[0]]
            continue
        # a line through the last two observations extrapolates; between them it interpolates
        i0, i1 = obs[-2], obs[-1]
        slope = (history[a, i1] - history[a, i0]) / (i1 - i0)
        for j in np.flatnonzero(~mask[a]):
            inside = obs[(obs < j)], obs[(obs > j)]
            if len(inside[0]) and len(inside[1]):
                lo, hi = inside[0][-1], inside[1][0]
                w = (t[j] - lo) / (hi - lo)
                out[a, j] = (1 - w) * history[a, lo] + w * history[a, hi]
            else:
                out[a, j] = history[a, i1] + slope * (j - i1)
    return out


def headings_from_history(filled: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per-frame headings [A, 4] from displacements, carried over where the agent barely moved."""
    step = filled[:, 1:] - filled[:, :-1]  # [A, 3, 2]
    ok = (np.linalg.norm(step, axis=-1) > MOVING) & mask[:, 1:] & mask[:, :-1]
    ang = np.arctan2(step[..., 1], step[..., 0])
    head = np.zeros(mask.shape)
    for a in range(len(head)):
        valid = np.flatnonzero(ok[a])
        if not len(valid):
            continue
        last = ang[a, valid[0]]
        for j in range(PAST_FRAMES):
            if j >= 1 and ok[a, j - 1]:
                last = ang[a, j - 1]
            head[a, j] = last
    return head
