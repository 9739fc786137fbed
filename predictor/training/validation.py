"""Validation during training: the numbers of ``predictor.evaluate`` on a fixed set of batches."""

from __future__ import annotations

import numpy as np
import torch

from predictor.data.batch import eval_mask
from predictor.metrics import TRAVERSAL_LEVELS, traversal_velocity_stats, violation_rates
from predictor.model import beta as beta_latent
from predictor.scoring import Semantic, sample_latents, score_decodes
from predictor.training.batches import to_device

VAL_SEED = 1234  # validation's own generator: comparable between epochs, the training RNG untouched


@torch.inference_mode()
def validate(model, loader, device: str, semantic: Semantic) -> dict:
    """Validation metrics of ``model`` on ``loader``'s batches (evaluated agents = ``eval_mask``).

    ``minADE_5`` / ``minFDE_5`` of ``predictor.evaluate``'s K = 5 prior samples, and its 9-level
    traversal of the ``semantic`` dim with the other dims at the prior mode: ``traversal`` (the
    level means of the metric, rounded), ``vel_min`` / ``vel_max`` (its first and last level),
    ``monotonic`` and ``vr_agent``. A fixed generator keeps the numbers comparable between
    epochs without touching the training RNG. The full evaluation is ``predictor.evaluate``.
    """
    model.eval()
    gen = torch.Generator(device=device).manual_seed(VAL_SEED)
    parts, windows = [], 0
    for batch in loader:
        batch = to_device(batch, device)
        if not eval_mask(batch).any():
            continue  # no draws either: the later batches keep their samples
        ctx = model.context(batch)
        ap, bp = (x.float() for x in model.prior(ctx))
        z = sample_latents(ap, bp, semantic.dim, TRAVERSAL_LEVELS, gen, base=beta_latent.mode(ap, bp))
        out = score_decodes(batch, model.decode(ctx, z).float(), semantic)
        out["window"] = out.pop("win") + windows
        windows += len(batch["scene"])
        parts.append(out)
    model.train()
    if not parts:
        return {"minADE_5": float("nan"), "minFDE_5": float("nan"), "n_agents": 0}
    res = {k: np.concatenate([p[k] for p in parts]) for k in ("min_ade", "min_fde", "metric", "window", "scene")}
    for k in ("min_ade", "min_fde", "metric"):  # float64 means: float32 loses ~1e-5 over a split's agents
        res[k] = res[k].astype(np.float64)
    vel = traversal_velocity_stats(res["metric"])
    level_mean = vel["level_mean_velocity"]
    return {"minADE_5": float(res["min_ade"].mean()), "minFDE_5": float(res["min_fde"].mean()),
            "vr_agent": violation_rates(res["metric"], res["window"], res["scene"].astype(str))["vr_agent"],
            "vel_min": level_mean[0], "vel_max": level_mean[-1],
            "monotonic": vel["monotonic"],
            "traversal": [round(v, 3) for v in level_mean], "n_agents": len(res["min_ade"])}

