"""The inference API the planner uses: ``Predictor``.

Contract (the planner, the simulators' predictor wrapper and the benchmarks rely on it)::

    p = Predictor.from_checkpoint(path=DEFAULT_CHECKPOINT, device="cpu")   # or Predictor.baseline()
    futures = p.predict(history, mode, k, levels=None, headings=None, sizes=None, seed=None)

* ``history`` float [A, 4, 2]: each agent's last 4 world positions at 2 Hz, oldest first
  (index 3 = now); NaN marks a missing frame. Missing frames are masked for the model and
  filled (linearly, from the observed ones) only where an anchor is needed; an agent with no
  observed frame at all gets NaN futures.
* returns float32 [A, k, 12, 2]: world positions at t+0.5 s .. t+6.0 s.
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

All agents go in one window and all k samples in one ``decode`` (torch.inference_mode).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from common.errors import InputError
from common.modes import Mode
from common.timegrid import FRAME_DT, FUTURE_FRAMES, PAST_FRAMES
from predictor.data.windows import finite_difference_velocity
from predictor.model import beta as beta_latent

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "nuscenes-prefcvae.pt"
MODES = tuple(Mode)  # every mode, in the order of common.modes
DEFAULT_SIZE = (4.5, 1.9)  # length, width (m): a typical car
MOVING = 0.2  # m per 0.5 s step: below this a displacement says nothing about the heading


def _fill_missing(history: np.ndarray, mask: np.ndarray) -> np.ndarray:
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


def _headings_from_history(filled: np.ndarray, mask: np.ndarray) -> np.ndarray:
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

    # ------------------------------------------------------------------------------ inputs

    def _check(self, history, mode: Mode, k: int) -> np.ndarray:
        if mode.needs_model and self.model is None:
            raise InputError(f"predict: mode {mode.value!r} needs a checkpoint (Predictor.baseline() has "
                             f"{', '.join(m.value for m in Mode if not m.needs_model)})")
        if int(k) < 1:
            raise InputError(f"predict: k must be >= 1, got {k}")
        h = np.asarray(history, dtype=np.float64)
        if h.ndim != 3 or h.shape[1:] != (PAST_FRAMES, 2):
            raise InputError(f"predict: history must be [agents, {PAST_FRAMES}, 2], got {list(h.shape)}")
        return h

    def _batch(self, filled, mask, headings, sizes) -> dict:
        a = len(filled)
        if headings is None:
            head = _headings_from_history(filled, mask)
        else:
            head = np.asarray(headings, dtype=np.float64)
            if head.shape == (a,):
                head = np.repeat(head[:, None], PAST_FRAMES, axis=1)
            elif head.shape != (a, PAST_FRAMES):
                raise InputError(f"predict: headings must be [{a}] or [{a}, {PAST_FRAMES}], got {list(head.shape)}")
        size = np.tile(DEFAULT_SIZE, (a, 1)) if sizes is None else np.asarray(sizes, dtype=np.float64)
        if size.shape != (a, 2):
            raise InputError(f"predict: sizes must be [{a}, 2] (length, width), got {list(size.shape)}")
        model_mask = mask.copy()
        model_mask[:, -1] = True  # the (filled) current position is the anchor every model needs
        past = np.where(model_mask[..., None], filled, 0.0)

        def t(x, dtype=torch.float32):
            return torch.as_tensor(np.asarray(x), dtype=dtype, device=self.device).unsqueeze(0)

        p = self.map_patch
        return {
            "past": t(past), "past_mask": t(model_mask, torch.bool),
            "heading": t(np.where(model_mask, head, 0.0)),
            "vel": t(finite_difference_velocity(past, model_mask)),
            "size": t(size), "category": torch.zeros(1, a, dtype=torch.long, device=self.device),
            "challenge": torch.zeros(1, a, dtype=torch.bool, device=self.device),
            "agent_mask": torch.ones(1, a, dtype=torch.bool, device=self.device),
            "agent_id": torch.arange(a, device=self.device).unsqueeze(0),
            "map": torch.zeros(1, a, 3, p, p, device=self.device),
            "has_map": torch.zeros(1, dtype=torch.bool, device=self.device),
            "frame": torch.zeros(1, dtype=torch.long, device=self.device), "scene": ["api"],
            "fut": torch.zeros(1, a, FUTURE_FRAMES, 2, device=self.device),
            "fut_mask": torch.zeros(1, a, FUTURE_FRAMES, dtype=torch.bool, device=self.device),
        }

    def _levels(self, levels, a: int, k: int) -> torch.Tensor:
        if levels is None:
            lv = Mode.CONTROLLED.default_levels(k)
        else:
            lv = np.asarray(levels, dtype=np.float64)
        if lv.shape == (k,):
            lv = np.tile(lv, (a, 1))
        if lv.shape != (a, k):
            raise InputError(f"predict: levels must be [{k}] or [{a}, {k}], got {list(lv.shape)}")
        if not np.isfinite(lv).all() or lv.min() < 0 or lv.max() > 1:
            raise InputError("predict: levels must lie in [0, 1]")
        return torch.as_tensor(lv, dtype=torch.float32, device=self.device)

    # ------------------------------------------------------------------------------ predict

    def predict(self, history, mode: Mode | str, k: int, levels=None, headings=None, sizes=None,
                seed: int | None = None) -> np.ndarray:
        """Futures [A, k, 12, 2] (world, float32) for every agent of ``history`` [A, 4, 2]."""
        mode = Mode.parse(mode, "predict")
        h = self._check(history, mode, k)
        a = len(h)
        if a == 0:
            return np.zeros((0, k, FUTURE_FRAMES, 2), np.float32)
        mask = np.isfinite(h).all(-1)  # [A, 4]
        filled = _fill_missing(h, mask)
        if not mode.needs_model:
            out = self._baseline(filled, mask, mode, k)
        else:
            out = self._model_predict(filled, mask, mode, k, levels, headings, sizes, seed)
        out[~mask.any(-1)] = np.nan  # nothing observed: nothing to say
        return out.astype(np.float32)

    def _baseline(self, filled, mask, mode: Mode, k: int) -> np.ndarray:
        now = filled[:, -1]  # [A, 2]
        if mode is Mode.STATIC:
            vel = np.zeros_like(now)
        else:
            vel = np.zeros_like(now)
            for a in range(len(filled)):
                obs = np.flatnonzero(mask[a])
                if len(obs) >= 2:
                    vel[a] = (filled[a, obs[-1]] - filled[a, obs[-2]]) / ((obs[-1] - obs[-2]) * FRAME_DT)
        steps = np.arange(1, FUTURE_FRAMES + 1) * FRAME_DT  # [12]
        fut = now[:, None] + vel[:, None] * steps[:, None]  # [A, 12, 2]
        return np.repeat(fut[:, None], k, axis=1)

    @torch.inference_mode()
    def _model_predict(self, filled, mask, mode, k, levels, headings, sizes, seed) -> np.ndarray:
        batch = self._batch(filled, mask, headings, sizes)
        model = self.model
        ctx = model.context(batch)
        ap, bp = (x.float() for x in model.prior(ctx))  # [1, A, nz]
        a = len(filled)
        if mode is Mode.RANDOM:
            gen = self._gen if seed is None else torch.Generator(device=self.device).manual_seed(int(seed))
            z = beta_latent.rsample(ap, bp, n=k, generator=gen)  # [1, A, k, nz]
        elif mode is Mode.MODE:  # one decode, repeated: the k futures are identical
            z = beta_latent.mode(ap, bp).unsqueeze(2)  # [1, A, 1, nz]
            return model.decode(ctx, z)[0].float().cpu().numpy().repeat(k, axis=1)
        else:  # Mode.CONTROLLED
            z = beta_latent.mode(ap, bp).unsqueeze(2).repeat(1, 1, k, 1)  # [1, A, k, nz]
            z[0, :, :, self.semantic_dim] = self._levels(levels, a, k)
        pred = model.decode(ctx, z)[0]  # [A, k, 12, 2]
        return pred.float().cpu().numpy()
