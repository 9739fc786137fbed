"""The predictor's figures: those of `prefcvae evaluate --plots` and of `prefcvae data stats --plot`.

* :func:`plot_traversal` — figure (a): one window of a scene (its window with the most
  evaluated agents) traversed on the map raster, with metric- and ADE/FDE-vs-level panels;
* :func:`plot_beta_fits` — figure (b): the Betas fitted to the encoded semantic latents,
  one per traversal level;
* :func:`plot_coverage` — minADE_K and miss rate against K per sampler;
* :func:`plot_style_calibration` — the inferred level against the true driver style;
* :func:`plot_speeds` — the speed histogram per split of `prefcvae data stats --plot`.

Each writes a PNG atomically (``common.atomic``) and returns its path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from common import atomic
from common.errors import InputError
from predictor.data.batch import eval_mask
from predictor.metrics import SEMANTIC_METRICS, TRAVERSAL_LEVELS, along_levels, displacement_errors
from predictor.scoring import Semantic, open_split, prior_traversal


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
    plt = _pyplot()
    from predictor.data.maps import has_map, read_map

    ds = open_split(data_root, split, options, scenes=[scene])
    batch, n_eval = _pick_window(ds)
    if n_eval == 0:
        raise InputError(f"{scene}: no window with an agent that has a full 12-frame future")
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        ctx = model.context(batch)
        alpha, beta_ = model.prior(ctx)
        trav = model.decode(ctx, prior_traversal(alpha, beta_, semantic.dim, TRAVERSAL_LEVELS, gen))[0]  # [N, L, 12, 2]
    m = eval_mask(batch)[0].numpy()  # [N]
    past, fut = batch["past"][0].numpy(), batch["fut"][0].numpy()
    past_ok, real = batch["past_mask"][0].numpy(), batch["agent_mask"][0].numpy()
    metric_fn = SEMANTIC_METRICS[semantic.metric]
    n_lv = len(TRAVERSAL_LEVELS)
    vel = along_levels(metric_fn, batch["past"][0], trav, batch["heading"][0, :, -1]).numpy()  # [N, L]
    gt_vel = metric_fn(batch["past"][0], batch["fut"][0], batch["heading"][0, :, -1]).numpy()  # [N]
    trav = trav.numpy()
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
               title=f"{scene}, frame {int(batch['frame'][0])}: traversal of dim {semantic.dim}, z = 0.1 .. 0.9\n"
                     "black: past, red dashed: ground truth, dot: agent colour at right")
    sm = plt.cm.ScalarMappable(cmap="viridis", norm=plt.Normalize(TRAVERSAL_LEVELS[0], TRAVERSAL_LEVELS[-1]))
    fig.colorbar(sm, ax=ax_map, fraction=0.04, label="semantic latent z")
    for j, a in enumerate(np.flatnonzero(m)):
        c = plt.cm.tab10(j % 10)
        ax_vel.plot(TRAVERSAL_LEVELS, vel[a], color=c, marker="o", ms=3)
        ax_vel.axhline(gt_vel[a], color=c, ls="--", lw=0.8)
        ax_err.plot(TRAVERSAL_LEVELS, ade[a], color=c)
        ax_err.plot(TRAVERSAL_LEVELS, fde[a], color=c, ls="--")
    unit = " (m/s)" if semantic.metric == "average_velocity" else " (m)"
    ax_vel.set(xlabel="z", ylabel=semantic.metric.replace("_", " ") + unit,
               title="per agent (dashed: ground truth)")
    ax_err.set(xlabel="z", ylabel="error (m)", title="ADE (solid) / FDE (dashed)")
    fig.tight_layout()
    return _save(fig, out / (f"traversal_{scene}.png" if semantic.dim == 0 else f"traversal_{scene}_dim{semantic.dim}.png"))


def plot_beta_fits(report: dict, res: dict, out: Path) -> Path:
    """Figure (b): the 9 Betas fitted to the encoded semantic latents, one colour per level."""
    plt = _pyplot()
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


def plot_coverage(report: dict, out: Path) -> Path:
    """minADE_K and miss rate against K, one line per sampler (report["coverage"])."""
    plt = _pyplot()
    fig, (ax_ade, ax_miss) = plt.subplots(1, 2, figsize=(10, 4))
    for mode, by_k in report["coverage"].items():
        ks = [int(k) for k in by_k]
        style = dict(marker="o", lw=2) if len(set(v["minADE"] for v in by_k.values())) > 1 else dict(ls="--", lw=1)
        ax_ade.plot(ks, [v["minADE"] for v in by_k.values()], label=mode, **style)
        ax_miss.plot(ks, [v["miss_rate"] for v in by_k.values()], label=mode, **style)
    for ax, what in ((ax_ade, "minADE_K (m)"), (ax_miss, "miss rate (minFDE_K > 2 m)")):
        ax.set(xlabel="K (futures per agent)", ylabel=what, xticks=[int(k) for k in next(iter(report["coverage"].values()))])
        ax.grid(alpha=0.3)
    ax_ade.set_yscale("log")  # static is far above the rest
    from matplotlib.ticker import FormatStrFormatter

    ax_ade.yaxis.set_major_formatter(FormatStrFormatter("%g"))
    ax_ade.yaxis.set_minor_formatter(FormatStrFormatter("%g"))
    ax_ade.set_title(f"coverage at equal K ({report['n_agents']} agents, {report['split']})")
    ax_miss.legend(fontsize=8, loc="upper right", framealpha=0.9)
    fig.tight_layout()
    return _save(fig, out / "coverage.png")


def plot_style_calibration(style: dict, out: Path) -> Path:
    """Inferred level against each vehicle's true aggressiveness, per backend (report["style"]): the default
    (own-past) reading and, where the report has it, the reference reading."""
    plt = _pyplot()
    pts = style["points"]
    readings = [(1, "own past (inferred mode)", "tab:blue", style["by_backend"])]
    if pts and len(pts[0]) > 4:
        readings.append((4, "reference past", "tab:red", style["reference_spearman"]["by_backend"]))
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    edges = np.linspace(0.0, 1.0, 7)
    mid = (edges[:-1] + edges[1:]) / 2
    for ax, backend in zip(axes, ("highway", "sumo")):
        n = sum(p[2] == backend for p in pts)
        for col, name, color, rhos in readings:
            mine = np.array([(p[0], p[col]) for p in pts if p[2] == backend], float).reshape(-1, 2)
            ax.scatter(mine[:, 0], mine[:, 1], s=8, alpha=0.35, color=color)
            bins = np.clip(np.digitize(mine[:, 0], edges) - 1, 0, len(mid) - 1)
            means = [mine[bins == b, 1].mean() if (bins == b).any() else np.nan for b in range(len(mid))]
            rho = rhos.get(backend)
            ax.plot(mid, means, "o-", color=color, lw=2,
                    label=f"{name}: mean per sixth, ρ {'n/a' if rho is None else f'{rho:.2f}'}")
        ax.set(title=f"{'highway-env' if backend == 'highway' else 'SUMO'}: n = {n}",
               xlabel="true aggressiveness (0 conservative, 1 aggressive)", xlim=(0, 1), ylim=(0, 1))
        ax.legend(fontsize=8, loc="lower right", framealpha=0.9)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("inferred semantic level (belief mean)")
    fig.tight_layout()
    return _save(fig, out / "style_calibration.png")


def plot_speeds(rows, path: Path) -> Path:
    """Speed histogram per split (density, step outlines) of ``predictor.data.stats.SplitStats`` rows."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    top = max((np.percentile(r.speeds, 99.5) for r in rows if len(r.speeds)), default=1.0)
    bins = np.linspace(0, max(top, 1.0), 60)
    for r in rows:
        ax.hist(r.speeds, bins=bins, density=True, histtype="step", linewidth=1.5,
                label=f"{r.split} ({len(r.speeds):,} steps)")
    ax.set(xlabel="speed between 2 Hz frames (m/s)", ylabel="density", title="Agent speeds per split")
    ax.legend()
    fig.tight_layout()
    return _save(fig, path)


def _pyplot():
    """matplotlib's pyplot on the Agg backend: figures go to files, never to a display."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    """Save a figure as PNG atomically (the temp file keeps the .png suffix) and close it."""
    plt = _pyplot()
    try:
        atomic.write_with(path, lambda tmp: fig.savefig(tmp, dpi=120))
    finally:
        plt.close(fig)
    return path
