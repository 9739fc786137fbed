"""`prefcvae evaluate`: accuracy and controllability of a checkpoint on one split (paper Sec. metrics).

Definitions (one pass over the split's windows, batched; evaluated agents = ``eval_mask``):

* ``minADE_5``, ``minFDE_5`` — best of 5 prior samples, no latent assigned (each minimised
  over the 5 on its own, then averaged over agents).
* Traversal — the semantic latent set to 0.1, 0.2, ..., 0.9 while the other dims keep one
  prior draw (fixed ``--seed``); the expected future is decoded per level. ``vel_min`` /
  ``vel_max`` are the mean over agents of the lowest / highest average velocity along it,
  ``monotonic`` whether the split-mean velocity rises strictly with the level, and
  ``vr_agent`` / ``vr_minibatch`` / ``vr_scene`` the fractions of agents / windows / scenes
  with a violating pair (``predictor.metrics.violation_rates``). ``per_level`` holds the
  ADE, FDE and mean velocity per level.
* Encoder quality — each level's prediction is encoded by the posterior q(z | x, y_hat_i)
  (of ``--encoder-checkpoint`` when given: the cross-model test, that model's encoder with
  this checkpoint's decoder), one semantic latent drawn per agent, a Beta fitted per level:
  ``jsd``, ``loglik_mode``, ``mode_dev`` and ``beta_fits``.

The report is one JSON object (keys fixed in DESIGN.md) written atomically; ``--plots DIR``
adds ``traversal_<scene>.png`` (``--scene`` or the first evaluated scene: its window with the
most evaluated agents, drawn on the map raster, with metric- and ADE/FDE-vs-level panels)
and ``beta_fits.png`` (the 9 fits over all evaluated agents). Windows, counts and fractions
are over ``eval_mask`` agents; a window or scene counts when it holds one. ``--max-windows N``
takes N windows spread evenly over the split. Results are reproducible for a fixed ``--seed``
and ``--batch-size``. Data options (map patch, extent, use_map) come from the checkpoint's
training config; an ``--encoder-checkpoint`` sees the same batches.

Python use: ``evaluate_checkpoint(ckpt, data_root, split, ...) -> (report, per-agent arrays)``;
``run_batches(model, encoder, batches, Semantic(dim, metric), seed)`` and ``summarize(arrays)``
work on any ``TrajectoryCVAE`` and iterable of batches.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from common.errors import InputError
from predictor.data.batch import eval_mask
from predictor.metrics import (
    SEMANTIC_METRICS,
    TRAVERSAL_LEVELS,
    displacement_errors,
    encoder_metrics,
    min_ade_fde,
    traversal_velocity_stats,
    violation_rates,
)
from predictor.model import beta as beta_latent

K_SAMPLES = 5


@dataclass
class Semantic:
    """The latent dimension that is traversed and the metric it should control."""

    dim: int = 0
    metric: str = "average_velocity"


# ------------------------------------------------------------------------------- one batch


def _traversal_latents(alpha, beta_, sem: int, levels: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """One prior draw per agent, repeated per level with the semantic dim set: [B, N, L, nz]."""
    z = beta_latent.rsample(alpha, beta_, n=1, generator=gen)  # [B, N, 1, nz]
    z = z.expand(*z.shape[:2], len(levels), z.shape[-1]).clone()
    z[..., sem] = levels.to(z.dtype)
    return z


@torch.no_grad()
def evaluate_batch(model, encoder, batch: dict, semantic: Semantic, seed: int = 0,
                   levels: np.ndarray = TRAVERSAL_LEVELS) -> dict[str, np.ndarray]:
    """Every per-agent quantity of the report for one batch, over its evaluated agents (A of them).

    Prior and posterior draws use separate generators seeded from ``seed``: Gamma sampling
    consumes a data-dependent amount of randomness, and another encoder must not change
    the decoder's samples (the cross-model test compares like with like).
    """
    gen = torch.Generator().manual_seed(seed)
    gen_post = torch.Generator().manual_seed(seed + 7919)
    ctx = model.context(batch)
    alpha, beta_ = model.prior(ctx)  # [B, N, nz]
    lv = torch.as_tensor(levels, dtype=torch.float32)
    z = torch.cat([beta_latent.rsample(alpha, beta_, n=K_SAMPLES, generator=gen),
                   _traversal_latents(alpha, beta_, semantic.dim, lv, gen)], dim=2)  # [B, N, K + L, nz]
    decoded = model.decode(ctx, z)  # one call for both: [B, N, K + L, 12, 2]
    samples, trav = decoded[:, :, :K_SAMPLES], decoded[:, :, K_SAMPLES:]

    metric_fn = SEMANTIC_METRICS[semantic.metric]
    b_, n_, n_lv = trav.shape[:3]
    past = batch["past"].unsqueeze(2).expand(b_, n_, n_lv, *batch["past"].shape[2:])  # [B, N, L, 4, 2]
    heading = batch["heading"][..., -1]  # [B, N]
    metric = metric_fn(past, trav, heading.unsqueeze(2).expand(b_, n_, n_lv))  # [B, N, L]
    gt_metric = metric_fn(batch["past"], batch["fut"], heading)  # [B, N]

    enc_ctx = ctx if encoder is model else encoder.context(batch)
    full = torch.ones(trav.shape[:2] + trav.shape[3:4], dtype=torch.bool)  # [B, N, 12]: y_hat is complete
    z_hat = []
    for i in range(n_lv):
        aq, bq = encoder.posterior(enc_ctx, trav[:, :, i], full)  # [B, N, nz]
        z_hat.append(beta_latent.rsample(aq[..., semantic.dim:semantic.dim + 1],
                                         bq[..., semantic.dim:semantic.dim + 1], generator=gen_post)[..., 0])
    z_hat = torch.stack(z_hat, -1)  # [B, N, L]

    m = eval_mask(batch)  # [B, N]
    gt = batch["fut"][m].numpy()  # [A, 12, 2]
    min_ade, min_fde = min_ade_fde(samples[m].numpy(), gt)
    ade, fde = displacement_errors(trav[m].numpy(), gt[:, None])  # [A, L]
    win, _ = torch.nonzero(m, as_tuple=True)  # window index within the batch, per agent
    return {
        "win": win.numpy(), "agent_id": batch["agent_id"][m].numpy(),
        "min_ade": min_ade, "min_fde": min_fde, "ade": ade, "fde": fde,
        "metric": metric[m].numpy(), "gt_metric": gt_metric[m].numpy(), "z_hat": z_hat[m].numpy(),
    }


def run_batches(model, encoder, batches, semantic: Semantic, seed: int = 0, total: int | None = None,
                progress: bool = True) -> dict[str, np.ndarray]:
    """``evaluate_batch`` over an iterable of batches, concatenated; adds global window and scene labels."""
    parts, scenes, frames, offset = [], [], [], 0
    for i, batch in enumerate(tqdm(batches, total=total, desc="evaluate", unit="batch", disable=not progress)):
        out = evaluate_batch(model, encoder, batch, semantic, seed=seed * 1_000_003 + i)
        out["scene"] = np.asarray(batch["scene"], dtype=object)[out["win"]]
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
    return report


# ------------------------------------------------------------------------------- files


def write_json(path: str | os.PathLike, obj) -> None:
    """Write JSON atomically (tmp file + os.replace), so a crash never leaves half a report."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2) + "\n")
    os.replace(tmp, path)


def _config_dict(info: dict) -> dict:
    """The training config stored with a checkpoint, as a plain dict ({} when absent)."""
    cfg = info.get("config") if isinstance(info, dict) else None
    if cfg is None:
        return {}
    return cfg.to_dict() if hasattr(cfg, "to_dict") else dict(cfg)


def semantic_of(info: dict) -> Semantic:
    """The traversed dim: the one taught average velocity if any, else the first semantic dim, else 0."""
    dims = (_config_dict(info).get("pref") or {}).get("dims") or []
    dims = [d if isinstance(d, dict) else {"dim": d.dim, "metric": d.metric} for d in dims]
    for d in dims:
        if d.get("metric") == "average_velocity":
            return Semantic(int(d.get("dim", 0)), "average_velocity")
    if dims:
        return Semantic(int(dims[0].get("dim", 0)), str(dims[0].get("metric", "average_velocity")))
    return Semantic()


def data_options(info: dict) -> dict:
    """TrajectoryDataset keyword arguments the checkpoint was trained with (map patch, extent, use_map)."""
    data = _config_dict(info).get("data") or {}
    keys = ("map_patch", "map_extent", "use_map", "max_agents")
    return {k: data[k] for k in keys if k in data}


def load_model(path: str | os.PathLike):
    """(model in eval mode, info) from a checkpoint; InputError when it is missing or unreadable."""
    from predictor.checkpoint import load_checkpoint

    if not Path(path).is_file():
        raise InputError(f"{path}: checkpoint not found")
    model, info = load_checkpoint(path, device="cpu")
    return model.eval(), info


def window_subset(n_total: int, max_windows: int | None) -> list[int]:
    """Indices of at most ``max_windows`` windows spread evenly over the split (all when None/0)."""
    if not max_windows or max_windows >= n_total:
        return list(range(n_total))
    return sorted(set(np.linspace(0, n_total - 1, max_windows).round().astype(int).tolist()))


def open_split(data_root, split: str, options: dict, scenes: list[str] | None = None):
    """The split's TrajectoryDataset; InputError for a missing split folder or a split without windows."""
    from predictor.data import TrajectoryDataset

    folder = Path(data_root) / "label" / split
    if not folder.is_dir():
        raise InputError(f"{folder}: split folder not found")
    ds = TrajectoryDataset(data_root, split, scenes=scenes, **options)
    if len(ds) == 0:
        raise InputError(f"{folder}: split has no prediction windows")
    return ds


def evaluate_checkpoint(checkpoint, data_root, split: str = "val", *, encoder_checkpoint=None,
                        batch_size: int = 32, seed: int = 0, max_windows: int | None = None,
                        scenes: list[str] | None = None, progress: bool = True) -> tuple[dict, dict]:
    """Evaluate one checkpoint on one split: (report dict, per-agent arrays)."""
    from torch.utils.data import DataLoader, Subset

    from predictor.data import collate_windows

    t0 = time.perf_counter()
    model, info = load_model(checkpoint)
    encoder, enc_info = (model, info) if encoder_checkpoint is None else load_model(encoder_checkpoint)
    semantic = semantic_of(info)
    if semantic.dim >= model.nz or semantic.dim >= encoder.nz:
        raise InputError(f"{encoder_checkpoint}: latent size {encoder.nz} has no semantic dim {semantic.dim}")
    ds = open_split(data_root, split, data_options(info), scenes)
    idx = window_subset(len(ds), max_windows)
    loader = DataLoader(Subset(ds, idx), batch_size=batch_size, shuffle=False, collate_fn=collate_windows)
    res = run_batches(model, encoder, loader, semantic, seed=seed, total=len(loader), progress=progress)
    report = summarize(res)
    report.update({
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


# ------------------------------------------------------------------------------- figures


def _pick_window(ds) -> tuple[dict, int]:
    """The scene's window with the most evaluated agents (ties: most full pasts, then the first): (batch, count)."""
    from predictor.data import collate_windows

    best, best_key = None, (-1, -1)
    for i in range(len(ds)):
        batch = collate_windows([ds[i]])
        m = eval_mask(batch)
        key = (int(m.sum()), int((m & batch["past_mask"].all(-1)).sum()))  # then: full pasts to draw
        if key > best_key:
            best, best_key = batch, key
    return best, best_key[0]


def plot_traversal(model, semantic: Semantic, data_root, split: str, scene: str, options: dict,
                   out: Path, seed: int = 0) -> Path:
    """Figure (a): one window of ``scene`` traversed on its map, with metric- and ADE/FDE-vs-level panels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from predictor.data.maps import has_map, read_map

    ds = open_split(data_root, split, options, scenes=[scene])
    batch, n_eval = _pick_window(ds)
    if n_eval == 0:
        raise InputError(f"{scene}: no window with an agent that has a full 12-frame future")
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        ctx = model.context(batch)
        alpha, beta_ = model.prior(ctx)
        lv = torch.as_tensor(TRAVERSAL_LEVELS, dtype=torch.float32)
        trav = model.decode(ctx, _traversal_latents(alpha, beta_, semantic.dim, lv, gen))[0].numpy()  # [N, L, 12, 2]
    m = eval_mask(batch)[0].numpy()  # [N]
    past, fut = batch["past"][0].numpy(), batch["fut"][0].numpy()
    past_ok, real = batch["past_mask"][0].numpy(), batch["agent_mask"][0].numpy()
    metric_fn = SEMANTIC_METRICS[semantic.metric]
    n_lv = len(TRAVERSAL_LEVELS)
    vel = metric_fn(torch.as_tensor(past)[:, None].expand(-1, n_lv, -1, -1), torch.as_tensor(trav),
                    batch["heading"][0, :, -1:].expand(-1, n_lv)).numpy()  # [N, L]
    gt_vel = metric_fn(batch["past"][0], batch["fut"][0], batch["heading"][0, :, -1]).numpy()  # [N]
    ade, fde = displacement_errors(trav, fut[:, None])  # [N, L]

    fig = plt.figure(figsize=(13, 6.5))
    grid = fig.add_gridspec(2, 2, width_ratios=[1.6, 1.0])
    ax_map, ax_vel, ax_err = fig.add_subplot(grid[:, 0]), fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, 1])
    colors = plt.cm.viridis(np.linspace(0, 1, n_lv))
    pts = np.concatenate([past[past_ok], trav[m].reshape(-1, 2), fut[m].reshape(-1, 2)])
    lo, hi = pts.min(0) - 10.0, pts.max(0) + 10.0
    if has_map(data_root, scene):
        r = read_map(data_root, scene)
        # layers are [3, rows = x, cols = y]: transpose so y runs up the image and x to the right
        bg = 1.0 - 0.25 * r.layers[0].T / r.scale() - 0.5 * r.layers[2].T / r.scale()
        ext = [r.x_min, r.x_min + r.layers.shape[1] / r.ppm, r.y_min, r.y_min + r.layers.shape[2] / r.ppm]
        ax_map.imshow(bg, origin="lower", extent=ext, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    for a in np.flatnonzero(real):
        ax_map.plot(*past[a][past_ok[a]].T, color="black", lw=1.5, marker=".", ms=3)
        if not m[a]:
            continue
        for i in range(n_lv):
            ax_map.plot(*np.vstack([past[a, -1], trav[a, i]]).T, color=colors[i], lw=1.2)
        ax_map.plot(*np.vstack([past[a, -1], fut[a]]).T, color="red", lw=1.5, ls="--")
    for j, a in enumerate(np.flatnonzero(m)):  # the agent's colour in the side panels
        ax_map.plot(*past[a, -1], marker="o", ms=7, mfc=plt.cm.tab10(j % 10), mec="black", zorder=5)
    ax_map.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), aspect="equal", xlabel="x (m)", ylabel="y (m)",
               title=f"{scene}, frame {int(batch['frame'][0])}: traversal z = 0.1 .. 0.9\n"
                     "black: past, red dashed: ground truth, dot: agent colour at right")
    sm = plt.cm.ScalarMappable(cmap="viridis", norm=plt.Normalize(TRAVERSAL_LEVELS[0], TRAVERSAL_LEVELS[-1]))
    fig.colorbar(sm, ax=ax_map, fraction=0.04, label="semantic latent z")
    for j, a in enumerate(np.flatnonzero(m)):
        c = plt.cm.tab10(j % 10)
        ax_vel.plot(TRAVERSAL_LEVELS, vel[a], color=c, marker="o", ms=3)
        ax_vel.axhline(gt_vel[a], color=c, ls="--", lw=0.8)
        ax_err.plot(TRAVERSAL_LEVELS, ade[a], color=c)
        ax_err.plot(TRAVERSAL_LEVELS, fde[a], color=c, ls="--")
    unit = " (m/s)" if semantic.metric == "average_velocity" else ""
    ax_vel.set(xlabel="z", ylabel=semantic.metric.replace("_", " ") + unit,
               title="per agent (dashed: ground truth)")
    ax_err.set(xlabel="z", ylabel="error (m)", title="ADE (solid) / FDE (dashed)")
    fig.tight_layout()
    return _save(fig, out / f"traversal_{scene}.png")


def plot_beta_fits(report: dict, res: dict, out: Path) -> Path:
    """Figure (b): the 9 Betas fitted to the encoded semantic latents, one colour per level."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import stats

    x = np.linspace(0.0, 1.0, 2001)[1:-1]
    fig, ax = plt.subplots(figsize=(7, 4))
    colors = plt.cm.viridis(np.linspace(0, 1, len(report["beta_fits"])))
    peak = 0.0
    for i, (fit, c) in enumerate(zip(report["beta_fits"], colors)):
        ax.hist(res["z_hat"][:, i], bins=60, range=(0, 1), density=True, color=c, alpha=0.15)
        pdf = stats.beta.pdf(x, fit["alpha"], fit["beta"])
        peak = max(peak, float(pdf.max()))
        ax.plot(x, pdf, color=c, label=f"z={fit['z']:.1f}")
        ax.axvline(fit["z"], color=c, ls=":", lw=0.8)
    ax.set(xlim=(0, 1), ylim=(0, 1.05 * peak), xlabel="encoded semantic latent",
           ylabel="density", title=f"posterior fits: JSD {report['jsd']:.3f}, log L_mode "
                                   f"{report['loglik_mode']:.2f}, mode dev {report['mode_dev']:.3f}")
    ax.legend(fontsize=7, ncol=3, loc="upper center")
    fig.tight_layout()
    return _save(fig, out / "beta_fits.png")


def _save(fig, path: Path) -> Path:
    """Save a figure as PNG atomically and close it."""
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)
    return path


# ------------------------------------------------------------------------------- CLI


def add_arguments(p) -> None:
    """Options of `prefcvae evaluate`."""
    p.add_argument("--checkpoint", required=True, help="checkpoint (.pt) whose prior and decoder are evaluated")
    p.add_argument("--data", required=True, help="data root with label/<split>/ and map_0.1/")
    p.add_argument("--split", default="val", help="split folder under label/ (default: val)")
    p.add_argument("--out", required=True, help="report JSON path")
    p.add_argument("--plots", default=None, help="folder for the traversal and Beta-fit figures")
    p.add_argument("--scene", default=None, help="scene drawn in the traversal figure (default: the first)")
    p.add_argument("--encoder-checkpoint", default=None,
                   help="cross-model test: encode with this checkpoint's posterior")
    p.add_argument("--batch-size", type=int, default=32, help="windows per batch (default: 32)")
    p.add_argument("--seed", type=int, default=0, help="seed of the prior samples (default: 0)")
    p.add_argument("--max-windows", type=int, default=0,
                   help="evaluate at most N windows spread evenly over the split (0 = all)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    """Evaluate, write the report (and figures); prints a one-line summary."""
    if args.batch_size < 1 or args.max_windows < 0:
        raise InputError("--batch-size must be >= 1 and --max-windows >= 0")
    report, res = evaluate_checkpoint(args.checkpoint, args.data, args.split,
                                      encoder_checkpoint=args.encoder_checkpoint, batch_size=args.batch_size,
                                      seed=args.seed, max_windows=args.max_windows, progress=not args.quiet)
    if args.plots:
        out = Path(args.plots)
        model, info = load_model(args.checkpoint)
        scene = args.scene or str(res["scene"][0])
        figs = [plot_traversal(model, semantic_of(info), args.data, args.split, scene, data_options(info), out,
                               seed=args.seed)]
        if report["beta_fits"]:
            figs.append(plot_beta_fits(report, res, out))
        report["plots"] = [str(f) for f in figs]
    write_json(args.out, report)
    print(f"{args.out}: minADE_5 {report['minADE_5']:.3f} m, minFDE_5 {report['minFDE_5']:.3f} m, "
          f"vel {report['vel_min']:.2f}..{report['vel_max']:.2f} m/s, monotonic {report['monotonic']}, "
          f"VR agent/window/scene {report['vr_agent']:.4f}/{report['vr_minibatch']:.4f}/{report['vr_scene']:.4f}, "
          f"JSD {report['jsd'] if report['jsd'] is None else round(report['jsd'], 3)}, {report['n_agents']} agents, {report['wall_s']:.0f} s")
    return 0
