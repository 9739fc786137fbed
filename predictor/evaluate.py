"""Accuracy and controllability of a checkpoint on one split (paper Sec. metrics): `prefcvae evaluate`'s library.

Definitions (one pass over the split's windows, batched; evaluated agents = ``eval_mask``):

* ``minADE_5``, ``minFDE_5`` — best of 5 prior samples, no latent assigned (each minimised
  over the 5 on its own, then averaged over agents).
* Traversal — the semantic latent set to 0.1, 0.2, ..., 0.9 while the other dims keep one
  prior draw (fixed ``seed``); the expected future is decoded per level. ``vel_min`` /
  ``vel_max`` are the mean over agents of the lowest / highest average velocity along it,
  ``monotonic`` whether the split-mean velocity rises strictly with the level, and
  ``vr_agent`` / ``vr_minibatch`` / ``vr_scene`` the fractions of agents / windows / scenes
  with a violating pair (``predictor.metrics.violation_rates``; ``violating_agents`` /
  ``_windows`` / ``_scenes`` the counts). ``per_level`` holds ``z`` and the ADE, FDE and
  mean velocity per level.
* ``coverage[mode][K] = {minADE, minFDE, miss_rate}`` — every sampler at equal K
  (K = 1, 3, 5, 9; :mod:`predictor.coverage`): K prior samples, the controlled set, the prior
  mode, cv and static; a miss is minFDE_K > 2 m.
* Encoder quality — each level's prediction is encoded by the posterior q(z | x, y_hat_i)
  (of ``encoder_checkpoint`` when given: the cross-model test, that model's encoder with
  this checkpoint's decoder), one semantic latent drawn per agent, a Beta fitted per level:
  ``jsd``, ``loglik_mode``, ``mode_dev`` and ``beta_fits`` (``z``, ``alpha``, ``beta``, ``mode``
  per level).

The report is one JSON object: the keys above, the counts ``n_scenes``, ``n_windows``,
``n_agents``, ``n_windows_total``, ``gt_mean_velocity`` (of the ground truth) and the settings
``checkpoint``, ``arch``, ``nz``, ``encoder_checkpoint``, ``semantic_dim``, ``semantic_metric``,
``data``, ``split``, ``seed``, ``batch_size``, ``max_windows``, ``split_windows``, ``k_samples``,
``train_config``, ``wall_s``. Windows, counts and fractions are over ``eval_mask`` agents; a
window or scene counts when it holds one. ``max_windows = N`` takes N windows spread evenly
over the split. Results are reproducible for a fixed ``seed`` and ``batch_size``. Data options
(map patch, extent, use_map) come from the checkpoint's training config; an encoder checkpoint
sees the same batches. The command (``predictor.cli.evaluate``) writes the report and its figures.

Python use: ``evaluate_checkpoint(ckpt, data_root, split, ...) -> (report, per-agent arrays)``;
``run_batches(model, encoder, batches, Semantic(dim, metric), seed)`` and ``summarize(arrays)``
work on any ``TrajectoryCVAE`` and iterable of batches. Their sampling and scoring
(``predictor.scoring``) are also what training's validation (``predictor.training.validate``)
computes its numbers with.
"""

from __future__ import annotations

import os
import time

import numpy as np
import torch
from tqdm import tqdm

from common import atomic
from common.errors import InputError
from predictor.checkpoint import load_checkpoint
from predictor.coverage import coverage_latents, score_coverage, summarize_coverage
from predictor.data.batch import eval_mask
from predictor.metrics import (
    SEMANTIC_METRICS,
    TRAVERSAL_LEVELS,
    encoder_metrics,
    traversal_velocity_stats,
    violation_profile,
    violation_rates,
)
from predictor.model import beta as beta_latent
from predictor.scoring import K_SAMPLES, Semantic, open_split, sample_latents, score_decodes
from predictor.style import has_styles
from predictor.style import validate as validate_styles


@torch.no_grad()
def evaluate_batch(model, encoder, batch: dict, semantic: Semantic, seed: int = 0,
                   levels: np.ndarray = TRAVERSAL_LEVELS, coverage_dims=None) -> dict[str, np.ndarray]:
    """Every per-agent quantity of the report for one batch: ``score_decodes`` plus the encoder's.

    Adds ``gt_metric`` (the semantic metric of the ground truth) and ``z_hat`` [A, L] (the
    semantic latent the encoder draws from each level's prediction). Prior and posterior draws
    use separate generators seeded from ``seed``: Gamma sampling consumes a data-dependent
    amount of randomness, and another encoder must not change the decoder's samples (the
    cross-model test compares like with like).
    """
    gen = torch.Generator().manual_seed(seed)
    gen_post = torch.Generator().manual_seed(seed + 7919)
    ctx = model.context(batch)
    alpha, beta_ = model.prior(ctx)  # [B, N, nz]
    decoded = model.decode(ctx, sample_latents(alpha, beta_, semantic.dim, levels, gen))  # [B, N, K + L, 12, 2]
    out = score_decodes(batch, decoded, semantic)
    trav = decoded[:, :, K_SAMPLES:]
    heading = batch["heading"][..., -1]  # [B, N]
    gt_metric = SEMANTIC_METRICS[semantic.metric](batch["past"], batch["fut"], heading)  # [B, N]

    enc_ctx = ctx if encoder is model else encoder.context(batch)
    full = torch.ones(trav.shape[:2] + trav.shape[3:4], dtype=torch.bool)  # [B, N, 12]: y_hat is complete
    z_hat = []
    for i in range(trav.shape[2]):
        aq, bq = encoder.posterior(enc_ctx, trav[:, :, i], full)  # [B, N, nz]
        z_hat.append(beta_latent.rsample(aq[..., semantic.dim:semantic.dim + 1],
                                         bq[..., semantic.dim:semantic.dim + 1], generator=gen_post)[..., 0])
    m = eval_mask(batch)
    out.update(gt_metric=gt_metric[m].numpy(), z_hat=torch.stack(z_hat, -1)[m].numpy())  # z_hat: [A, L]
    if coverage_dims is not None:  # the controlled set on these semantic dims
        gen_cov = torch.Generator().manual_seed(seed + 104_729)  # its own draws: the numbers above stay as they were
        out.update(score_coverage(batch, model.decode(ctx, coverage_latents(alpha, beta_, coverage_dims, gen_cov))))
    return out


def run_batches(model, encoder, batches, semantic: Semantic, seed: int = 0, total: int | None = None,
                progress: bool = True, coverage_dims=None) -> dict[str, np.ndarray]:
    """``evaluate_batch`` over an iterable of batches, concatenated; adds global window and scene labels.

    ``coverage_dims`` (the semantic dims of the controlled set) adds the coverage scores."""
    parts, scenes, frames, offset = [], [], [], 0
    for i, batch in enumerate(tqdm(batches, total=total, desc=f"evaluate dim {semantic.dim}", unit="batch",
                                   disable=not progress)):
        out = evaluate_batch(model, encoder, batch, semantic, seed=seed * 1_000_003 + i, coverage_dims=coverage_dims)
        out["window"] = out.pop("win") + offset
        offset += len(batch["scene"])
        scenes += list(batch["scene"])
        frames += batch["frame"].tolist()
        parts.append(out)
    if not parts or sum(len(p["window"]) for p in parts) == 0:
        raise InputError("no evaluated agents (no window has an agent with a full 12-frame future)")
    res = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    res["window_scene"], res["window_frame"] = np.asarray(scenes, dtype=object), np.asarray(frames)
    return res


def summarize(res: dict[str, np.ndarray], levels: np.ndarray = TRAVERSAL_LEVELS) -> dict:
    """The report's metrics from the per-agent arrays of ``run_batches``."""
    vel = traversal_velocity_stats(res["metric"])
    report = {
        "minADE_5": float(res["min_ade"].mean()),
        "minFDE_5": float(res["min_fde"].mean()),
        "vel_min": vel["vel_min"],
        "vel_max": vel["vel_max"],
        "monotonic": vel["monotonic"],
        **violation_rates(res["metric"], res["window"], res["scene"].astype(str)),
        "violations": violation_profile(res["metric"]),
    }
    try:
        enc = encoder_metrics(res["z_hat"], levels)
    except ValueError:  # fewer than two agents, or a posterior that always encodes the same value
        enc = {"jsd": None, "loglik_mode": None, "mode_dev": None, "beta_fits": []}
    report.update({k: enc[k] for k in ("jsd", "loglik_mode", "mode_dev")})
    report.update({
        "n_scenes": int(len(np.unique(res["scene"].astype(str)))),
        "n_windows": int(len(np.unique(res["window"]))),
        "n_agents": int(len(res["window"])),
        "n_windows_total": int(len(res["window_scene"])),
        "gt_mean_velocity": float(res["gt_metric"].mean()),
        "per_level": {
            "z": [float(z) for z in levels],
            "ade": res["ade"].mean(0).tolist(),
            "fde": res["fde"].mean(0).tolist(),
            "mean_velocity": vel["level_mean_velocity"],
        },
        "beta_fits": enc["beta_fits"],
    })
    if any(k.startswith("cov_ade/") for k in res):
        report["coverage"] = summarize_coverage(res)
    return report


# ------------------------------------------------------------------------------- files


def write_json(path: str | os.PathLike, obj) -> None:
    """Write a report as indented JSON, atomically (``common.atomic``): a crash never leaves half a report."""
    atomic.write_json(path, obj, indent=2)


def _config_dict(info: dict) -> dict:
    """The training config stored with a checkpoint, as a plain dict ({} when absent)."""
    cfg = info.get("config") if isinstance(info, dict) else None
    if cfg is None:
        return {}
    return cfg.to_dict() if hasattr(cfg, "to_dict") else dict(cfg)


def semantics_of(info: dict) -> list[Semantic]:
    """Every semantic dim the checkpoint was taught (``pref.dims``), in config order ([dim 0] if none)."""
    dims = (_config_dict(info).get("pref") or {}).get("dims") or []
    dims = [d if isinstance(d, dict) else {"dim": d.dim, "metric": d.metric} for d in dims]
    return [Semantic(int(d.get("dim", 0)), str(d.get("metric", "average_velocity"))) for d in dims] or [Semantic()]


def semantic_of(info: dict) -> Semantic:
    """The traversed dim: the one taught average velocity if any, else the first semantic dim, else 0."""
    dims = semantics_of(info)
    return next((d for d in dims if d.metric == "average_velocity"), dims[0])


def data_options(info: dict) -> dict:
    """TrajectoryDataset keyword arguments the checkpoint was trained with (map patch, extent, use_map)."""
    data = _config_dict(info).get("data") or {}
    keys = ("map_patch", "map_extent", "use_map", "max_agents")
    return {k: data[k] for k in keys if k in data}


def window_subset(n_total: int, max_windows: int | None) -> list[int]:
    """Indices of at most ``max_windows`` windows spread evenly over the split (all when None/0)."""
    if not max_windows or max_windows >= n_total:
        return list(range(n_total))
    return sorted(set(np.linspace(0, n_total - 1, max_windows).round().astype(int).tolist()))


def evaluate_checkpoint(checkpoint, data_root, split: str = "val", *, encoder_checkpoint=None,
                        batch_size: int = 32, seed: int = 0, max_windows: int | None = None,
                        scenes: list[str] | None = None, progress: bool = True,
                        use_map: bool = True) -> tuple[dict, dict]:
    """Evaluate one checkpoint on one split: (report dict, per-agent arrays); ``use_map=False``: no map."""
    from torch.utils.data import DataLoader, Subset

    from predictor.data import collate_windows

    t0 = time.perf_counter()
    model, info = load_checkpoint(checkpoint)
    encoder = model if encoder_checkpoint is None else load_checkpoint(encoder_checkpoint)[0]
    semantic = semantic_of(info)
    if semantic.dim >= model.nz or semantic.dim >= encoder.nz:
        raise InputError(f"{encoder_checkpoint}: latent size {encoder.nz} has no semantic dim {semantic.dim}")
    options = data_options(info)
    if not use_map:
        options["use_map"] = False
    ds = open_split(data_root, split, options, scenes)
    idx = window_subset(len(ds), max_windows)
    loader = DataLoader(Subset(ds, idx), batch_size=batch_size, shuffle=False, collate_fn=collate_windows)
    dims = semantics_of(info)
    res = run_batches(model, encoder, loader, semantic, seed=seed, total=len(loader), progress=progress,
                      coverage_dims=[d.dim for d in dims])
    report = summarize(res)
    if len(dims) > 1:  # every semantic dim traversed on its own (the others keep the prior draw)
        report["per_dim"] = {}
        for sd in dims:
            one = report if sd == semantic else summarize(
                run_batches(model, encoder, loader, sd, seed=seed, total=len(loader), progress=progress))
            report["per_dim"][f"{sd.dim}:{sd.metric}"] = {
                "dim": sd.dim, "metric": sd.metric, "metric_min": one["vel_min"], "metric_max": one["vel_max"],
                "monotonic": one["monotonic"],
                **{k: one[k] for k in ("vr_agent", "vr_minibatch", "vr_scene", "violations", "jsd")},
                "per_level": one["per_level"]}
    if has_styles(data_root, split):
        from predictor.api import Predictor

        report["style"] = validate_styles(Predictor(model, info), data_root, split, progress=progress)
        report["style_spearman"] = report["style"]["style_spearman"]
    report.update({
        "use_map": bool(options.get("use_map", True)),
        "checkpoint": str(checkpoint),
        "arch": getattr(model, "arch", type(model).__name__),
        "nz": int(model.nz),
        "encoder_checkpoint": None if encoder_checkpoint is None else str(encoder_checkpoint),
        "semantic_dim": semantic.dim,
        "semantic_metric": semantic.metric,
        "data": str(data_root),
        "split": split,
        "seed": seed,
        "batch_size": batch_size,
        "max_windows": max_windows or None,
        "split_windows": len(ds),
        "k_samples": K_SAMPLES,
        "train_config": _config_dict(info),
        "wall_s": round(time.perf_counter() - t0, 2),
    })
    return report, res
