"""The inference API the planner uses: ``Predictor``.

Contract (the planner, the simulators' predictor wrapper and the benchmarks rely on it)::

    p = Predictor.from_checkpoint(path=DEFAULT_CHECKPOINT, device="cpu")   # or Predictor.baseline()
    futures = p.predict(history, mode, k, levels=None, headings=None, sizes=None, seed=None)

* ``history`` float [A, 4, 2]: each agent's last 4 world positions at 2 Hz, oldest first
  (index 3 = now); NaN marks a missing frame. Missing frames are masked for the model and
  filled (linearly, from the observed ones) only where an anchor is needed; an agent with no
  observed frame at all gets NaN futures.
* returns float64 [A, k, 12, 2]: world positions at t+0.5 s .. t+6.0 s (float64, so that map-frame
  coordinates of 1e7 m keep centimetres).
* ``mode``: a :class:`common.modes.Mode` or its name (an unknown one is an ``InputError``);
  the time grid (2 Hz, 4 past and 12 future frames) is ``common.timegrid``'s.
* modes: ``controlled`` — semantic latent on ``levels`` (default
  ``Mode.CONTROLLED.default_levels(k)``: linspace(0.1, 0.9, k), 0.5 for k = 1; a [k]
  array shared by all agents or an [A, k] array per agent), other dims at the prior mode;
  ``random`` — k draws from the prior (``seed`` makes them reproducible); ``mode`` — the prior
  mode, repeated k times; ``cv`` — constant velocity from the last two observed frames;
  ``static`` — frozen at the current position. ``cv``/``static`` need no model
  (``Predictor.baseline()``).
* ``headings`` [A] or [A, 4] rad (default: from the history's displacements; 0 for an agent
  that did not move), ``sizes`` [A, 2] (length, width; default 4.5 x 1.9 m). There is no map:
  the patch is all zeros and ``has_map`` False, as for a scene without a raster in training.

Bad values are isolated per agent (:mod:`predictor.inputs`): an agent with an inf or huge
position, or a NaN/inf heading or size, gets NaN futures and a warning, and the others are
predicted without it; ``k``, shapes, types, negative sizes and ``levels`` given to a mode
that ignores them are an ``InputError``. Agents within ``INTERACTION_RANGE`` (50 m, single
linkage) of each other share a window; each window is recentred in float64, so map-frame
coordinates of 1e6-1e7 m lose no accuracy. All windows and all k samples go through one
``decode`` (torch.inference_mode).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from common.errors import InputError
from common.modes import Mode
from common.timegrid import FRAME_DT, FUTURE_FRAMES, PAST_FRAMES
from predictor.data.windows import finite_difference_velocity
from predictor.inputs import (
    DEFAULT_SIZE,
    check_inputs,
    fill_missing,
    headings_from_history,
    interaction_groups,
)
from predictor.model import beta as beta_latent

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "nuscenes-prefcvae.pt"
MODES = tuple(m for m in Mode if not m.needs_simulator)  # the modes a predictor serves, in common.modes order


def baseline_futures(filled: np.ndarray, mask: np.ndarray, mode: Mode, k: int) -> np.ndarray:
    """The model-free modes' futures [A, k, 12, 2] from gap-filled histories [A, 4, 2] (``fill_missing``):
    ``cv`` goes on at the velocity of the last two observed frames (``mask`` [A, 4]), ``static`` stays."""
    now = filled[:, -1]  # [A, 2]
    vel = np.zeros_like(now)
    if mode is Mode.CV:
        for a in range(len(filled)):
            obs = np.flatnonzero(mask[a])
            if len(obs) >= 2:
                vel[a] = (filled[a, obs[-1]] - filled[a, obs[-2]]) / ((obs[-1] - obs[-2]) * FRAME_DT)
    steps = np.arange(1, FUTURE_FRAMES + 1) * FRAME_DT  # [12]
    fut = now[:, None] + vel[:, None] * steps[:, None]  # [A, 12, 2]
    return np.repeat(fut[:, None], k, axis=1)


class Predictor:
    """Batched predictions from a trained checkpoint (or the cv/static baselines only)."""

    def __init__(self, model=None, info: dict | None = None, device: str = "cpu"):
        self.model = model
        self.info = info or {}
        self.device = device
        cfg = self.info.get("config", {})
        dims = cfg.get("pref", {}).get("dims") or [{"dim": 0}]
        self.semantic_dim = int(dims[0]["dim"] if isinstance(dims[0], dict) else dims[0].dim)
        self.map_patch = int(cfg.get("data", {}).get("map_patch", 32))
        self.nz = getattr(model, "nz", 0)
        self._gen = torch.Generator(device=device).manual_seed(0)

    @classmethod
    def from_checkpoint(cls, path: str | Path = DEFAULT_CHECKPOINT, device: str = "cpu") -> Predictor:
        from predictor.checkpoint import load_checkpoint

        model, info = load_checkpoint(path, device=device)
        return cls(model, info, device)

    @classmethod
    def baseline(cls) -> Predictor:
        """A model-free predictor: only the ``cv`` and ``static`` modes."""
        return cls()

    # ------------------------------------------------------------------------------ predict

    def predict(self, history, mode: Mode | str, k: int, levels=None, headings=None, sizes=None,
                seed: int | None = None) -> np.ndarray:
        """Futures [A, k, 12, 2] (world, float64) for every agent of ``history`` [A, 4, 2]."""
        mode = Mode.parse(mode, "predict")
        if mode.needs_simulator:
            raise InputError(f"predict: mode {mode.value!r} is the simulator's own future (DrivingEnv.foresee); "
                             "a predictor cannot serve it")
        if mode.needs_model and self.model is None:
            raise InputError(f"predict: mode {mode.value!r} needs a checkpoint (Predictor.baseline() has "
                             f"{', '.join(m.value for m in Mode if not m.needs_model)})")
        inp = check_inputs(history, mode, k, levels, headings, sizes)
        out = np.full((len(inp.history), inp.k, FUTURE_FRAMES, 2), np.nan)
        use = np.flatnonzero(inp.usable)  # bad and unobserved agents: nothing to say (NaN)
        if len(use):
            mask = inp.mask[use]
            filled = fill_missing(inp.history[use], mask)
            if not mode.needs_model:
                out[use] = baseline_futures(filled, mask, mode, inp.k)
            else:
                head = headings_from_history(filled, mask) if inp.headings is None else inp.headings[use]
                levels_ = None if inp.levels is None else np.broadcast_to(inp.levels, (len(inp.history), inp.k))[use]
                out[use] = self._model_predict(filled, mask, head, inp.sizes[use], mode, inp.k, levels_, seed)
        return out

    def _batch(self, groups: list[np.ndarray], filled, mask, head, size) -> tuple[dict, np.ndarray]:
        """One window per interaction group, each recentred on its agents' mean current position.

        Returns the batch (B windows x N agents, padding masked) and the origins [B, 2] (float64).
        """
        b, n = len(groups), max(len(g) for g in groups)
        origins = np.stack([filled[g, -1].mean(0) for g in groups])  # what the model's own origin would be
        model_mask = mask.copy()
        model_mask[:, -1] = True  # the (filled) current position is the anchor every model needs
        past = np.zeros((b, n, PAST_FRAMES, 2))
        pmask = np.zeros((b, n, PAST_FRAMES), bool)
        heading = np.zeros((b, n, PAST_FRAMES))
        sizes = np.tile(np.asarray(DEFAULT_SIZE), (b, n, 1))
        agents = np.zeros((b, n), bool)
        for w, g in enumerate(groups):
            m = len(g)
            past[w, :m] = np.where(model_mask[g, ..., None], filled[g] - origins[w], 0.0)
            pmask[w, :m], heading[w, :m] = model_mask[g], np.where(model_mask[g], head[g], 0.0)
            sizes[w, :m], agents[w, :m] = size[g], True
        vel = np.stack([finite_difference_velocity(past[w], pmask[w]) for w in range(b)])

        def t(x, dtype=torch.float32):
            return torch.as_tensor(np.asarray(x), dtype=dtype, device=self.device)

        p, dev = self.map_patch, self.device
        batch = {
            "past": t(past), "past_mask": t(pmask, torch.bool), "heading": t(heading), "vel": t(vel),
            "size": t(sizes), "category": torch.zeros(b, n, dtype=torch.long, device=dev),
            "challenge": torch.zeros(b, n, dtype=torch.bool, device=dev), "agent_mask": t(agents, torch.bool),
            "agent_id": torch.arange(n, device=dev).repeat(b, 1),
            "map": torch.zeros(b, n, 3, p, p, device=dev), "has_map": torch.zeros(b, dtype=torch.bool, device=dev),
            "frame": torch.zeros(b, dtype=torch.long, device=dev), "scene": ["api"] * b,
            "fut": torch.zeros(b, n, FUTURE_FRAMES, 2, device=dev),
            "fut_mask": torch.zeros(b, n, FUTURE_FRAMES, dtype=torch.bool, device=dev),
        }
        return batch, origins

    @torch.inference_mode()
    def _model_predict(self, filled, mask, head, size, mode: Mode, k: int, levels, seed) -> np.ndarray:
        groups = interaction_groups(filled[:, -1])
        batch, origins = self._batch(groups, filled, mask, head, size)
        model = self.model
        ctx = model.context(batch)
        ap, bp = (x.float() for x in model.prior(ctx))  # [B, N, nz]
        if mode is Mode.RANDOM:
            gen = self._gen if seed is None else torch.Generator(device=self.device).manual_seed(int(seed))
            z = beta_latent.rsample(ap, bp, n=k, generator=gen)  # [B, N, k, nz]
        elif mode is Mode.MODE:  # one decode, repeated: the k futures are identical
            z = beta_latent.mode(ap, bp).unsqueeze(2)  # [B, N, 1, nz]
        else:  # Mode.CONTROLLED
            z = beta_latent.mode(ap, bp).unsqueeze(2).repeat(1, 1, k, 1)  # [B, N, k, nz]
            for w, g in enumerate(groups):
                z[w, : len(g), :, self.semantic_dim] = torch.as_tensor(levels[g], dtype=z.dtype, device=z.device)
        pred = model.decode(ctx, z).float().cpu().numpy().astype(np.float64)  # [B, N, k | 1, 12, 2]
        out = np.empty((len(filled), pred.shape[2], FUTURE_FRAMES, 2))
        for w, g in enumerate(groups):
            out[g] = pred[w, : len(g)] + origins[w]
        return out.repeat(k, axis=1) if mode is Mode.MODE else out
