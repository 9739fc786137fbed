"""The inference API the planner uses: ``Predictor``.

Contract (the planner, the simulators' predictor wrapper and the benchmarks rely on it)::

    p = Predictor.from_checkpoint(path=DEFAULT_CHECKPOINT, device="cpu")   # or Predictor.baseline()
    futures = p.predict(history, mode, k, levels=None, headings=None, sizes=None, seed=None,
                        map=None, beliefs=None)
    alpha, beta = p.posterior(history, future)     # q(z | past, future), [A, nz] each

* ``history`` float [A, 4, 2]: each agent's last 4 world positions at 2 Hz, oldest first
  (index 3 = now); NaN marks a missing frame. Missing frames are masked for the model and
  filled (linearly, from the observed ones) only where an anchor is needed; an agent with no
  observed frame at all gets NaN futures.
* returns float64 [A, k, 12, 2]: world positions at t+0.5 s .. t+6.0 s (float64, so that map-frame
  coordinates of 1e7 m keep centimetres).
* ``mode``: a :class:`common.modes.Mode` or its name (an unknown one is an ``InputError``);
  the time grid (2 Hz, 4 past and 12 future frames) is ``common.timegrid``'s.
* modes: ``controlled`` — semantic latent on ``levels`` (default
  ``Mode.CONTROLLED.default_levels(k, D)``: linspace(0.1, 0.9, k), 0.5 for k = 1; a [k]
  array shared by all agents or an [A, k] array per agent), other dims at the prior mode. A
  model with D = 2 semantic dims (``semantic_dims``, e.g. velocity and lateral displacement)
  takes [k, 2] or [A, k, 2] (default :func:`common.modes.plane_levels`: a 3 x 3 grid at k = 9,
  a plus around the centre at k = 5); ``inferred`` — the first semantic dim at each agent's
  belief's quantiles ``Mode.INFERRED.belief_quantiles(k)``: ``beliefs`` [A, 2] Beta (alpha,
  beta) per agent from a :class:`predictor.style.StyleEstimator` (:meth:`style_estimator`),
  a NaN row (or ``beliefs=None``) = the agent's prior; ``random`` — k draws from the prior
  (``seed`` makes them reproducible); ``mode`` — the prior mode, repeated k times; ``cv`` —
  constant velocity from the last two observed frames; ``static`` — frozen at the current
  position. ``cv``/``static`` need no model (``Predictor.baseline()``). Each mode is a
  registered :class:`common.modes.ModeSpec` whose ``draw`` names a draw of
  :mod:`predictor.sampling`; a mode whose draw is not defined there is an ``InputError``, as is
  an unknown mode.
* ``headings`` [A] or [A, 4] rad (default: from the history's displacements; 0 for an agent
  that did not move), ``sizes`` [A, 2] (length, width; default 4.5 x 1.9 m).
* ``map``: a :class:`common.raster.MapRaster` (world frame) around the agents, or None. Each
  agent gets the patch the training data gives it (``predictor.data.maps.map_patches`` at its
  current position and heading, the checkpoint's patch size and extent) and ``has_map`` is
  True; without a map the patch is all zeros and ``has_map`` False, as for a scene without a
  raster in training. The closed loop passes the observed lanes
  (``sim.observation.observation_map``).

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

from common.checks import COORD_LIMIT, float_array, within
from common.errors import InputError
from common.modes import Mode, ModeView
from common.timegrid import FUTURE_FRAMES, PAST_FRAMES
from predictor import sampling
from predictor.data.maps import DEFAULT_AHEAD, DEFAULT_EXTENT, MapRaster, map_patches, pool_factor
from predictor.data.windows import finite_difference_velocity
from predictor.inputs import (
    DEFAULT_SIZE,
    check_inputs,
    fill_missing,
    headings_from_history,
    interaction_groups,
)

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "nuscenes-prefcvae.pt"
MODES = ModeView(lambda m: not m.needs_simulator)  # the modes a predictor serves, in registration order (live)


def _check_map(raster) -> None:
    if raster is not None and not isinstance(raster, MapRaster):
        raise InputError(f"predict: map must be a predictor.data.maps.MapRaster or None, got {type(raster).__name__}")


def baseline_futures(filled: np.ndarray, mask: np.ndarray, mode: Mode | str, k: int) -> np.ndarray:
    """A model-free mode's futures [A, k, 12, 2] from gap-filled histories [A, 4, 2] (``fill_missing``)
    and their observed frames ``mask`` [A, 4]: the mode's futures draw (:mod:`predictor.sampling`)."""
    return sampling.futures_draw(Mode.parse(mode, "baseline_futures"), "baseline_futures")(filled, mask, k)


class Predictor:
    """Batched predictions from a trained checkpoint (or the cv/static baselines only)."""

    def __init__(self, model=None, info: dict | None = None, device: str = "cpu"):
        self.model = model
        self.info = info or {}
        self.device = device
        cfg = self.info.get("config", {})
        dims = cfg.get("pref", {}).get("dims") or [{"dim": 0}]
        self.semantic_dims = [int(d["dim"] if isinstance(d, dict) else d.dim) for d in dims]
        self.semantic_dim = self.semantic_dims[0]  # the velocity knob: what the inferred mode places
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

    def style_estimator(self, **kwargs):
        """A :class:`predictor.style.StyleEstimator` on this model (for the ``inferred`` mode)."""
        from predictor.style import StyleEstimator

        return StyleEstimator(self, **kwargs)

    # ------------------------------------------------------------------------------ predict

    def predict(self, history, mode: Mode | str, k: int, levels=None, headings=None, sizes=None,
                seed: int | None = None, map: MapRaster | None = None, beliefs=None) -> np.ndarray:
        """Futures [A, k, 12, 2] (world, float64) for every agent of ``history`` [A, 4, 2]."""
        mode = Mode.parse(mode, "predict")
        if mode.needs_simulator:
            raise InputError(f"predict: mode {mode.value!r} is the simulator's own future (DrivingEnv.foresee); "
                             "a predictor cannot serve it")
        if mode.needs_model and self.model is None:
            raise InputError(f"predict: mode {mode.value!r} needs a checkpoint (Predictor.baseline() has "
                             f"{', '.join(m.value for m in MODES if not m.needs_model)})")
        draw = sampling.latent_draw(mode) if mode.needs_model else sampling.futures_draw(mode)  # InputError if none
        inp = check_inputs(history, mode, k, levels, headings, sizes, beliefs, len(self.semantic_dims))
        _check_map(map)
        out = np.full((len(inp.history), inp.k, FUTURE_FRAMES, 2), np.nan)
        use = np.flatnonzero(inp.usable)  # bad and unobserved agents: nothing to say (NaN)
        if len(use):
            mask = inp.mask[use]
            filled = fill_missing(inp.history[use], mask)
            if not mode.needs_model:
                out[use] = draw(filled, mask, inp.k)
            else:
                head = headings_from_history(filled, mask) if inp.headings is None else inp.headings[use]
                levels_ = None if inp.levels is None else np.broadcast_to(
                    inp.levels, (len(inp.history), inp.k, inp.levels.shape[-1]))[use]
                beliefs_ = None if inp.beliefs is None else inp.beliefs[use]
                out[use] = self._model_predict(filled, mask, head, inp.sizes[use], mode, inp.k, levels_, seed,
                                               self._patches(map, filled[:, -1], head[:, -1]), beliefs_)
        return out

    @torch.inference_mode()
    def posterior(self, history, future, headings=None, sizes=None, map: MapRaster | None = None):
        """q(z | past, future): Beta (alpha, beta), each float64 [A, nz], of agents seen to do ``future``.

        ``history`` [A, 4, 2] as for :meth:`predict` (its frame 3 is the window's "now"), ``future``
        [A, 12, 2] the world positions that followed (NaN = not seen; an agent must have been seen
        now). Agents share windows by :func:`interaction_groups` as in ``predict``. Unusable agents
        (bad values, not seen now) get NaN.
        """
        if self.model is None:
            raise InputError("posterior: needs a checkpoint (Predictor.baseline() has no model)")
        inp = check_inputs(history, Mode.MODE, 1, None, headings, sizes)
        _check_map(map)
        fut = float_array(future, "posterior: future")
        if fut.shape != (len(inp.history), FUTURE_FRAMES, 2):
            raise InputError(f"posterior: future must be [{len(inp.history)}, {FUTURE_FRAMES}, 2], got {list(fut.shape)}")
        fut_mask = np.isfinite(fut).all(-1) & within(fut, COORD_LIMIT).all(-1)
        alpha, beta = np.full((2, len(inp.history), max(self.nz, 1)), np.nan)
        use = np.flatnonzero(inp.usable & inp.mask[:, -1])
        if not len(use):
            return alpha, beta
        mask = inp.mask[use]
        filled = fill_missing(inp.history[use], mask)
        head = headings_from_history(filled, mask) if inp.headings is None else inp.headings[use]
        groups = interaction_groups(filled[:, -1])
        batch, origins = self._batch(groups, filled, mask, head, inp.sizes[use],
                                     self._patches(map, filled[:, -1], head[:, -1]))
        fb, fm = batch["fut"].clone(), batch["fut_mask"].clone()
        for w, g in enumerate(groups):
            rel = np.where(fut_mask[use[g], :, None], fut[use[g]] - origins[w], 0.0)
            fb[w, : len(g)] = torch.as_tensor(rel, dtype=fb.dtype)
            fm[w, : len(g)] = torch.as_tensor(fut_mask[use[g]])
        ctx = self.model.context(batch)
        aq, bq = (x.double().cpu().numpy() for x in self.model.posterior(ctx, fb, fm))
        for w, g in enumerate(groups):
            alpha[use[g]], beta[use[g]] = aq[w, : len(g)], bq[w, : len(g)]
        return alpha, beta

    def _patches(self, raster: MapRaster | None, now: np.ndarray, yaw: np.ndarray) -> np.ndarray | None:
        """Map patches [A, 3, P, P] at the agents' current positions and headings, as in training."""
        if raster is None or getattr(self.model, "map_enc", None) is None:  # no map, or a model that reads none
            return None
        data = self.info.get("config", {}).get("data", {})
        extent = float(data.get("map_extent", DEFAULT_EXTENT))
        reach = extent * 1.5
        crop = raster.cropped(now[:, 0].min() - reach, now[:, 0].max() + reach,
                              now[:, 1].min() - reach, now[:, 1].max() + reach)
        crop = crop.pooled(pool_factor(crop, self.map_patch, extent))
        return map_patches(crop, now, yaw, self.map_patch, extent, float(data.get("map_ahead", DEFAULT_AHEAD)))

    def _batch(self, groups: list[np.ndarray], filled, mask, head, size, patches=None) -> tuple[dict, np.ndarray]:
        """One window per interaction group, each recentred on its agents' mean current position.

        Returns the batch (B windows x N agents, padding masked) and the origins [B, 2] (float64).
        ``patches`` [A, 3, P, P] (or None: all zeros, ``has_map`` False) are the agents' map patches.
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
        maps = np.zeros((b, n, 3, p, p), np.float32)
        if patches is not None:
            for w, g in enumerate(groups):
                maps[w, : len(g)] = patches[g]
        batch = {
            "past": t(past), "past_mask": t(pmask, torch.bool), "heading": t(heading), "vel": t(vel),
            "size": t(sizes), "category": torch.zeros(b, n, dtype=torch.long, device=dev),
            "challenge": torch.zeros(b, n, dtype=torch.bool, device=dev), "agent_mask": t(agents, torch.bool),
            "agent_id": torch.arange(n, device=dev).repeat(b, 1),
            "map": t(maps), "has_map": torch.full((b,), patches is not None, dtype=torch.bool, device=dev),
            "frame": torch.zeros(b, dtype=torch.long, device=dev), "scene": ["api"] * b,
            "fut": torch.zeros(b, n, FUTURE_FRAMES, 2, device=dev),
            "fut_mask": torch.zeros(b, n, FUTURE_FRAMES, dtype=torch.bool, device=dev),
        }
        return batch, origins

    @torch.inference_mode()
    def _model_predict(self, filled, mask, head, size, mode: Mode, k: int, levels, seed, patches=None,
                       beliefs=None) -> np.ndarray:
        groups = interaction_groups(filled[:, -1])
        batch, origins = self._batch(groups, filled, mask, head, size, patches)
        model = self.model
        ctx = model.context(batch)
        ap, bp = (x.float() for x in model.prior(ctx))  # [B, N, nz]
        gen = self._gen if seed is None else torch.Generator(device=self.device).manual_seed(int(seed))
        z = sampling.draw_latents(sampling.LatentRequest(mode, k, ap, bp, groups, self.semantic_dims, levels,
                                                         beliefs, gen))  # [B, N, k | 1, nz]
        pred = model.decode(ctx, z).float().cpu().numpy().astype(np.float64)  # [B, N, k | 1, 12, 2]
        out = np.empty((len(filled), pred.shape[2], FUTURE_FRAMES, 2))
        for w, g in enumerate(groups):
            out[g] = pred[w, : len(g)] + origins[w]
        return out.repeat(k, axis=1) if out.shape[1] == 1 and k > 1 else out  # one latent: k equal futures
