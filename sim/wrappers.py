"""PredictionWrapper: adds a predictor's futures of the surrounding vehicles to ``info``.

The predictor is duck-typed (the Predictor contract of ``predictor.api``):
``predict(history [A, 4, 2] (NaN = missing frame), mode=, k=, levels=, headings=[A, 4],
sizes=[A, 2]) -> [A, k, F, 2]`` world positions at t+0.5 .. t+6.0 s (F =
:data:`common.timegrid.FUTURE_FRAMES` = 12). Added keys: ``futures`` float32 [A, k, F, 2],
``futures_ids`` int64[A] (the rows' vehicle ids, nearest first, as in the observation),
``prediction_mode`` (a :class:`common.modes.Mode`), ``prediction_k`` and, for the modes that
place the semantic latent (controlled), ``latent_levels``: the level of each of the k samples,
:meth:`Mode.default_levels` (linspace(0.1, 0.9, k), [0.5] for k = 1; [k, 2] on the plane layout for a
predictor with two semantic dims, ``predictor.semantic_dims``). The wrapper passes these
levels to ``predict`` itself, so what it reports is what the predictor used. In the ``oracle``
mode the futures are the simulator's own (:meth:`sim.base.DrivingEnv.foresee`, the ego following
its lane in the copy; k = 1) and the predictor is not called.

The modes that decode a model also get the road: ``map`` = the observed lanes drawn as the
recorder draws a scene's map (:func:`sim.observation.observation_map`; ``use_map=False`` leaves
it out, and the model then sees no map). In the ``inferred`` mode the wrapper keeps the
predictor's style estimator (``predictor.style_estimator()``, a
:class:`predictor.style.StyleEstimator`), feeds it at 2 Hz and passes each vehicle's belief
(``beliefs``); ``info["style_beliefs"]`` float64 [A, 2] holds them (Beta alpha, beta; NaN rows:
no belief yet, the prior is used).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from common.errors import InputError
from common.modes import Mode
from common.timegrid import FUTURE_FRAMES, SIM_DT, STEPS_PER_FRAME
from sim.observation import observation_map


def observed_tracks(obs: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(ids [A], history [A, 4, 2] with NaN gaps, headings [A, 4] with NaN gaps, sizes [A, 2])."""
    rows = np.flatnonzero(obs["others_id"] >= 0)
    valid = obs["others_mask"][rows].astype(bool)  # [A, 4]
    history = np.where(valid[..., None], obs["others_hist"][rows], np.nan).astype(np.float32)
    headings = np.where(valid, obs["others_heading"][rows], np.nan).astype(np.float32)
    return obs["others_id"][rows].copy(), history, headings, obs["others_size"][rows].astype(np.float32)


class PredictionWrapper(gym.Wrapper):
    """Calls ``predictor.predict`` on every ``every``-th step and puts the futures in ``info``.

    ``mode``: a :class:`common.modes.Mode` or its name (InputError on an unknown one).
    """

    def __init__(self, env: gym.Env, predictor, mode: Mode | str = Mode.CONTROLLED, k: int = 5, every: int = 1,
                 use_map: bool = True):
        super().__init__(env)
        if not hasattr(predictor, "predict"):
            raise InputError("PredictionWrapper: predictor has no predict() method")
        if int(k) < 1 or int(every) < 1:
            raise InputError(f"PredictionWrapper: k and every must be >= 1, got k={k}, every={every}")
        self.mode = Mode.parse(mode, "PredictionWrapper")
        if self.mode.needs_simulator and int(k) != 1:
            raise InputError(f"PredictionWrapper: mode {self.mode.value!r} gives one future (k=1), got k={k}")
        self.predictor, self.k, self.every = predictor, int(k), int(every)
        # None unless the mode places the latent; [k, 2] for a predictor with two semantic dims
        self.levels = self.mode.default_levels(self.k, len(getattr(predictor, "semantic_dims", [0])))
        self.use_map = bool(use_map) and self.mode.needs_model
        if self.mode.uses_beliefs and not hasattr(predictor, "style_estimator"):
            raise InputError(f"PredictionWrapper: mode {self.mode.value!r} needs predictor.style_estimator()")
        self.style = predictor.style_estimator() if self.mode.uses_beliefs else None
        self._count, self._last = 0, None

    def _predict(self, obs: dict) -> dict:
        frame = self.style is not None and self._count % STEPS_PER_FRAME == 0  # the estimator's 2 Hz clock
        predict = self._count % self.every == 0 or self._last is None
        if frame or predict:
            ids, history, headings, sizes = observed_tracks(obs)
        if frame:
            self.style.observe(self._count * SIM_DT, ids, history[:, -1], headings[:, -1], sizes)
        if predict:
            extra = {}
            if self.levels is not None:
                extra["levels"] = self.levels
            if self.style is not None:
                extra["beliefs"] = self.style.beliefs(ids)
            if self.use_map:
                extra["map"] = observation_map(obs)
            if len(ids) and self.mode.needs_simulator:
                futures = self._foresee(ids)
            elif len(ids):
                futures = np.asarray(self.predictor.predict(history, mode=self.mode, k=self.k, headings=headings,
                                                            sizes=sizes, **extra), np.float32)
            else:
                futures = np.zeros((0, self.k, FUTURE_FRAMES, 2), np.float32)
            self._last = {"futures": futures, "futures_ids": ids, "prediction_mode": self.mode,
                          "prediction_k": self.k}
            if self.levels is not None:
                self._last["latent_levels"] = self.levels.copy()
            if self.style is not None:
                self._last["style_beliefs"] = extra["beliefs"]
        self._count += 1
        return dict(self._last)

    def _foresee(self, ids: np.ndarray) -> np.ndarray:
        """The simulator's own futures [A, 1, F, 2] of these vehicles (NaN once one has left the road)."""
        seen, poses = self.env.unwrapped.foresee()
        row = {vid: i for i, vid in enumerate(seen.tolist())}
        out = np.full((len(ids), 1, FUTURE_FRAMES, 2), np.nan, np.float32)
        for a, vid in enumerate(ids.tolist()):
            if vid in row:
                out[a, 0] = poses[row[vid], :, :2]
        return out

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._count, self._last = 0, None
        if self.style is not None:
            self.style.reset()
        info.update(self._predict(obs))
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info.update(self._predict(obs))
        return obs, reward, terminated, truncated, info
