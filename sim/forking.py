"""Exact copies of the world: the oracle's look-ahead and the study's event branches fork the env.

:class:`Forking` is mixed into :class:`sim.base.DrivingEnv`: :meth:`~Forking._fork` is a deep copy
on highway-env (a backend hook: SUMO forks its worker process), :meth:`~Forking.foresee` plays a
copy 6 s on. Imported by ``sim.base`` only.
"""

from __future__ import annotations

import copy

import numpy as np

from common.timegrid import FUTURE_FRAMES, SIM_DT, STEPS_PER_FRAME
from sim.lane_follower import lane_follow_action


class Forking:
    """Copies of a :class:`sim.base.DrivingEnv` whose steps leave the original untouched."""

    def foresee(self, controls=()) -> tuple[np.ndarray, np.ndarray]:
        """The simulator's own future of the traffic, 0.5 .. 6.0 s ahead (the ``oracle`` mode).

        A copy of the world (:meth:`_fork`) runs FUTURE_FRAMES x 0.5 s on with the ego playing
        ``controls`` (float [n, 2], one action per 0.1 s step) and then following its lane
        (:func:`sim.lane_follower.lane_follow_action`); the scripted events fire in the copy as
        they would here. This env is left exactly as it was. Returns ``ids`` int64[N] (every
        vehicle seen in the copy) and ``poses`` float64[N, 12, 3] (x, y, yaw at each 0.5 s
        frame; NaN once a vehicle has left the road).
        """
        controls = np.asarray(controls, np.float64).reshape(-1, 2)
        twin = self._fork()
        try:
            return twin._play(controls, FUTURE_FRAMES * STEPS_PER_FRAME)
        finally:
            self._unfork(twin)

    def _fork(self) -> Forking:
        """A copy of this env whose steps leave this one untouched (backend hook; here a deep copy)."""
        return copy.deepcopy(self, memo=self._shared_memo())

    def _shared_memo(self) -> dict[int, object]:
        """A deepcopy memo that shares what a fork never changes (the lanes, the spaces)."""
        shared = (self.lanes, self.lane_map, self.route, self.observation_space, self.action_space)
        return {id(x): x for x in shared}

    def _unfork(self, twin: Forking) -> None:
        """Release what :meth:`_fork` took (backend hook)."""

    def _play(self, controls: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """Run ``steps`` steps of this (forked) env: ``controls`` first, then the lane follower."""
        frames = steps // STEPS_PER_FRAME
        tracks: dict[int, np.ndarray] = {}
        for i in range(steps):
            if i < len(controls):
                accel, steer = np.clip(controls[i], self.action_space.low, self.action_space.high)
            else:
                accel, steer = lane_follow_action(self._observe()[0])
            self._run_events()
            self._advance(float(accel), float(steer))
            self._record()
            self.time += SIM_DT
            if (i + 1) % STEPS_PER_FRAME == 0:
                ids, states = self._traffic()
                for vid, st in zip(ids.tolist(), states):
                    if vid not in tracks:
                        tracks[vid] = np.full((frames, 3), np.nan)
                    tracks[vid][(i + 1) // STEPS_PER_FRAME - 1] = st[:3]
        ids = np.array(sorted(tracks), np.int64)
        poses = np.stack([tracks[v] for v in ids.tolist()]) if len(ids) else np.zeros((0, frames, 3))
        return ids, poses
