"""Prediction windows: 2 Hz, past 4 frames (current included), future 12 frames.

A scene's rows become dense tracks (:class:`SceneTracks`: frames x agents). The frame
axis runs contiguously from the scene's first to its last frame index, so a frame
without rows is simply a frame where nobody is present.

**Which frames form windows.** Frame t is a window (its *current* frame) when the whole
past window t-3..t lies inside the scene (t is at least the scene's 4th frame, as in
AgentFormer) and at least one agent present at t is also present at all 12 future
frames t+1..t+12; those agents are the *evaluated* ones (``batch.eval_mask``). With
this rule the shared data's README figures come back exactly: in val, the windows
holding an agent flagged at t and present over t-1..t+12 number 3,449, those
agent-windows 7,825 (``tests/test_data_real.py``). Every agent present at t is in
the window, evaluated or not, with whatever past (t-3..t) and future it has; frames
outside the scene or where the agent has no row are masked out (value 0). The past
may therefore be partial (e.g. at t = 0 only the current frame is observed).

Per agent: positions, heading (the label's yaw), velocity by finite differences of the
past positions only (:func:`finite_difference_velocity`; no look at the future, so
training and inference from a 4-frame history agree), size (length, width), category
index into ``batch.CATEGORIES`` (unknown class names -> ``"Other"``), the challenge flag
at t, and the agent's index within the scene.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.labels import LabelTable
from predictor.data.batch import CATEGORIES, FRAME_DT, FUTURE_FRAMES, PAST_FRAMES

_CATEGORY_INDEX = {name: i for i, name in enumerate(CATEGORIES)}
OTHER = CATEGORIES.index("Other")


def category_index(names) -> np.ndarray:
    """Class names -> int64 indices into CATEGORIES (unknown names -> "Other")."""
    return np.array([_CATEGORY_INDEX.get(str(n), OTHER) for n in names], dtype=np.int64)


@dataclass
class SceneTracks:
    """One scene as dense arrays over (T frames, A agents); missing entries are 0 / False."""

    name: str
    frames: np.ndarray     # int64 [T] frame index of each row (first..last, contiguous)
    agents: np.ndarray     # int64 [A] agent index within the scene, sorted
    xy: np.ndarray         # float64 [T, A, 2] world positions
    yaw: np.ndarray        # float64 [T, A]
    present: np.ndarray    # bool [T, A]
    challenge: np.ndarray  # bool [T, A]
    size: np.ndarray       # float32 [T, A, 2] (length, width)
    category: np.ndarray   # int64 [T, A]

    def __post_init__(self):
        self.full = self._full_future()  # bool [T, A], cached: every window lookup needs it

    @classmethod
    def from_table(cls, name: str, table: LabelTable) -> SceneTracks:
        """Scatter the rows of a label table onto the (frame, agent) grid."""
        if len(table) == 0:
            frames, agents = np.zeros(0, np.int64), np.zeros(0, np.int64)
        else:
            frames = np.arange(table.frame.min(), table.frame.max() + 1)
            agents = np.unique(table.agent)
        t = table.frame - (frames[0] if len(frames) else 0)
        a = np.searchsorted(agents, table.agent)
        shape = (len(frames), len(agents))
        xy, yaw = np.zeros(shape + (2,)), np.zeros(shape)
        present, challenge = np.zeros(shape, bool), np.zeros(shape, bool)
        size, category = np.zeros(shape + (2,), np.float32), np.full(shape, OTHER, np.int64)
        xy[t, a] = table.xy
        yaw[t, a] = table.yaw
        present[t, a] = True
        challenge[t, a] = table.challenge
        size[t, a] = table.size[:, [2, 0]]  # file: width, height, length -> (length, width)
        category[t, a] = category_index(table.category)
        return cls(name, frames, agents, xy, yaw, present, challenge, size, category)

    def _full_future(self) -> np.ndarray:
        """bool [T, A]: present at t and at every one of t+1..t+12."""
        n_t = len(self.frames)
        out = self.present.copy()
        for k in range(1, FUTURE_FRAMES + 1):
            shifted = np.zeros_like(self.present)
            shifted[: max(n_t - k, 0)] = self.present[k:]
            out &= shifted
        return out

    def window_frames(self) -> np.ndarray:
        """Row indices t (into ``frames``) that form windows, int64 [W]."""
        rows = np.flatnonzero(self.full.any(axis=1))
        return rows[rows >= PAST_FRAMES - 1]

    def speeds(self) -> np.ndarray:
        """Speeds (m/s) between consecutive frames where the agent is present at both, float64 [S]."""
        both = self.present[1:] & self.present[:-1]
        step = np.linalg.norm(self.xy[1:] - self.xy[:-1], axis=-1)
        return step[both] / FRAME_DT


def finite_difference_velocity(past: np.ndarray, mask: np.ndarray, dt: float = FRAME_DT) -> np.ndarray:
    """Velocities [..., 4, 2] from past positions [..., 4, 2] and mask [..., 4] (m/s).

    Backward difference where the previous frame is observed, else forward difference
    to the next *past* frame, else 0 (a lone observation, or a masked frame).
    """
    past = np.asarray(past, np.float64)
    mask = np.asarray(mask, bool)
    diff = (past[..., 1:, :] - past[..., :-1, :]) / dt          # [..., 3, 2]
    ok = mask[..., 1:] & mask[..., :-1]                          # [..., 3]
    vel = np.zeros_like(past)
    back = np.zeros(mask.shape, bool)
    back[..., 1:] = ok
    vel[..., 1:, :] = np.where(ok[..., None], diff, 0.0)
    fwd = np.zeros(mask.shape, bool)
    fwd[..., :-1] = ok & ~back[..., :-1]
    vel[..., :-1, :] = np.where(fwd[..., :-1, None], diff, vel[..., :-1, :])
    return vel.astype(np.float32)


def _frame_slice(tracks: SceneTracks, start: int, stop: int, cols: np.ndarray):
    """Rows start..stop-1 (may run off the scene) for agent columns: (xy, yaw, present), zero-padded."""
    n = stop - start
    xy = np.zeros((n, len(cols), 2))
    yaw = np.zeros((n, len(cols)))
    present = np.zeros((n, len(cols)), bool)
    lo, hi = max(start, 0), min(stop, len(tracks.frames))
    if hi > lo:
        xy[lo - start:hi - start] = tracks.xy[lo:hi][:, cols]
        yaw[lo - start:hi - start] = tracks.yaw[lo:hi][:, cols]
        present[lo - start:hi - start] = tracks.present[lo:hi][:, cols]
    return xy.transpose(1, 0, 2), yaw.T, present.T  # [N, n, 2], [N, n], [N, n]


def window_agents(tracks: SceneTracks, t: int, max_agents: int | None = None) -> np.ndarray:
    """Agent columns in the window at row t: present at t, sorted by agent index.

    With ``max_agents``, evaluated agents (full future) are kept first, then
    challenge-flagged ones, then the rest by agent index.
    """
    cols = np.flatnonzero(tracks.present[t])
    if max_agents is None or len(cols) <= max_agents:
        return cols
    full = tracks.full[t, cols]
    rank = np.lexsort((cols, ~tracks.challenge[t, cols], ~full))
    return np.sort(cols[rank[:max_agents]])


def build_window(tracks: SceneTracks, t: int, cols: np.ndarray) -> dict:
    """One window's per-agent numpy arrays (no map) for the agent columns ``cols`` at row t."""
    past, heading, past_mask = _frame_slice(tracks, t - PAST_FRAMES + 1, t + 1, cols)
    fut, _, fut_mask = _frame_slice(tracks, t + 1, t + 1 + FUTURE_FRAMES, cols)
    return {
        "past": np.where(past_mask[..., None], past, 0).astype(np.float32),   # [N, 4, 2]
        "past_mask": past_mask,                                                # [N, 4]
        "fut": np.where(fut_mask[..., None], fut, 0).astype(np.float32),      # [N, 12, 2]
        "fut_mask": fut_mask,                                                  # [N, 12]
        "heading": np.where(past_mask, heading, 0).astype(np.float32),        # [N, 4]
        "vel": finite_difference_velocity(past, past_mask),                   # [N, 4, 2]
        "size": tracks.size[t, cols],                                          # [N, 2]
        "category": tracks.category[t, cols],                                  # [N]
        "challenge": tracks.challenge[t, cols],                                # [N]
        "agent_id": tracks.agents[cols],                                       # [N]
        "frame": int(tracks.frames[t]),
        "scene": tracks.name,
    }
