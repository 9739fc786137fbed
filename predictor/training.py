"""The pieces `prefcvae train` (``predictor.train``) is built from.

* :class:`LossModule` — the loss of one step (the terms are listed in ``predictor.train``);
* the batches — :func:`open_dataset`, :class:`BucketBatchSampler` (shuffled batches of similar
  agent counts, an equal share per DDP rank), :func:`make_loader`, :func:`to_device`;
* :func:`validate` — the per-epoch validation, computed with ``predictor.evaluate``'s
  sampling and scoring (one definition of minADE / minFDE / violations);
* the run folder — :class:`RunLog` (``log.csv`` + TensorBoard), the epoch checkpoints'
  listing and pruning, and the RNG seeding that makes ``--resume`` exact.
"""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader, Sampler, Subset

from common import atomic
from common.errors import InputError
from predictor.config import Config
from predictor.data.batch import eval_mask
from predictor.metrics import TRAVERSAL_LEVELS, traversal_velocity_stats, violation_rates
from predictor.model import beta as beta_latent
from predictor.prefcvae import preference_from_predictions, sample_pairs
from predictor.scoring import Semantic, sample_latents, score_decodes

VAL_SEED = 1234  # validation's own generator: comparable between epochs, the training RNG untouched


# ------------------------------------------------------------------------------------- losses

def _masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return (x * mask).sum() / mask.sum().clamp_min(1)


class LossModule(nn.Module):
    """model + config -> (total loss, {term: tensor}); the unit DDP wraps (its forward syncs grads)."""

    def __init__(self, model, cfg: Config):
        super().__init__()
        self.model = model
        self.cfg = cfg

    def forward(self, batch: dict):
        t, p = self.cfg.train, self.cfg.pref
        model = self.model
        fut, fmask = batch["fut"], batch["fut_mask"]
        agents = batch["agent_mask"] & fmask.any(-1)  # [B, N] agents with some future to learn from
        ctx = model.context(batch)
        ap, bp = (x.float() for x in model.prior(ctx))  # [B, N, nz]
        aq, bq = (x.float() for x in model.posterior(ctx, fut, fmask))
        b_, n_ = agents.shape
        use_pref = p.weight > 0 and p.use_rate > 0
        z_post = beta_latent.rsample(aq, bq).unsqueeze(2)  # [B, N, 1, nz]
        z_prior = beta_latent.rsample(ap, bp, n=t.sample_k)  # [B, N, K, nz]
        zs = [z_post, z_prior]
        if use_pref:
            z_pair = sample_pairs((b_, n_), model.nz, p.dims, p.z_range, agents.device,
                                  shared_rest=p.shared_rest)  # [B, N, 2P, nz]
            zs.append(z_pair)
        pred = model.decode(ctx, torch.cat(zs, dim=2)).float()  # [B, N, S, 12, 2]
        sq = ((pred - fut.unsqueeze(2)) ** 2).sum(-1) * fmask.unsqueeze(2)  # [B, N, S, 12]
        recon = _masked_mean(sq[:, :, 0].sum(-1), agents)
        variety = _masked_mean(sq[:, :, 1:1 + t.sample_k].sum(-1).min(-1).values, agents)
        kl = _masked_mean(beta_latent.kl_clipped(aq, bq, ap, bp, t.kl_min_clip), agents)
        terms = {"recon": recon, "kl": kl, "variety": variety}
        total = t.recon_weight * recon + t.kl_weight * kl + t.variety_weight * variety
        if use_pref:
            pref, stats = preference_from_predictions(z_pair, pred[:, :, 1 + t.sample_k:], batch, p)
            total = total + pref
            terms["pref"] = pref
            terms.update({k: torch.tensor(v) for k, v in stats.items()})
        terms["total"] = total
        return total, terms


# ------------------------------------------------------------------------------------ batches

def to_device(batch: dict, device: str) -> dict:
    """The batch's tensors on ``device`` (the rest as they are)."""
    return {k: (v.to(device, non_blocking=True) if torch.is_tensor(v) else v) for k, v in batch.items()}


def open_dataset(cfg: Config, split: str, limit: int, scenes=None):
    """The split's windows (its first ``limit`` when > 0, of ``scenes`` when given); InputError without the split."""
    from predictor.data import TrajectoryDataset

    d = cfg.data
    root = Path(d.root)
    if not (root / "label" / split).is_dir():
        raise InputError(f"--data {root}: no label/{split} folder")

    def make(names):
        return TrajectoryDataset(root, split, map_patch=d.map_patch, map_extent=d.map_extent,
                                 use_map=d.use_map, max_agents=d.max_agents, scenes=names)

    ds = None
    if limit and scenes is None:  # a few windows: read only the first scenes (~20 windows each)
        from predictor.data import scene_files

        names = [f.stem for f in scene_files(root, split)]
        if limit // 8 + 1 < len(names):
            ds = make(names[: limit // 8 + 1])
            ds = ds if len(ds) >= limit else None
    if ds is None:
        ds = make(scenes)
    if limit and limit < len(ds):
        ds = Subset(ds, range(limit))
    return ds


def window_sizes(ds) -> list[int]:
    """Agents per window of a TrajectoryDataset (or a Subset of one)."""
    if isinstance(ds, Subset):
        inner = window_sizes(ds.dataset)
        return [inner[i] for i in ds.indices]
    cols = getattr(ds, "_cols", None)
    if cols is not None:
        return [len(c) for c in cols]
    return [len(ds[i]["agent_id"]) for i in range(len(ds))]


class BucketBatchSampler(Sampler):
    """Shuffled batches of windows with similar agent counts: padding agents is wasted attention.

    Per epoch: a permutation from (seed, epoch), this rank's equal share of it (DDP needs the
    same number of steps on every rank), sorted by size within chunks of ``chunk`` batches,
    cut into batches, and the batch order shuffled again.
    """

    def __init__(self, sizes: list[int], batch_size: int, seed: int, rank: int = 0, world: int = 1,
                 chunk: int = 50):
        self.sizes = torch.as_tensor(sizes)
        self.batch_size, self.seed, self.rank, self.world, self.chunk = batch_size, seed, rank, world, chunk
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def _share(self) -> int:
        return math.ceil(len(self.sizes) / self.world)

    def __len__(self) -> int:
        return math.ceil(self._share() / self.batch_size)

    def __iter__(self):
        g = torch.Generator().manual_seed(self.seed * 1_000_003 + self.epoch)
        n = len(self.sizes)
        perm = torch.randperm(n, generator=g)
        total = self._share() * self.world
        perm = torch.cat([perm, perm[: total - n]])[self.rank::self.world]  # equal shares
        batches = []
        span = self.chunk * self.batch_size
        for i in range(0, len(perm), span):
            part = perm[i:i + span]
            part = part[torch.argsort(self.sizes[part], stable=True)]
            batches += [part[j:j + self.batch_size].tolist() for j in range(0, len(part), self.batch_size)]
        for k in torch.randperm(len(batches), generator=g).tolist():
            yield batches[k]


def make_loader(ds, batch_size: int, sampler=None) -> DataLoader:
    """A DataLoader over ``ds``: batches from a :class:`BucketBatchSampler`, else in order."""
    from predictor.data import collate_windows

    if isinstance(sampler, BucketBatchSampler):
        return DataLoader(ds, batch_sampler=sampler, num_workers=0, collate_fn=collate_windows)
    return DataLoader(ds, batch_size=batch_size, shuffle=False, num_workers=0,
                      collate_fn=collate_windows, drop_last=False)


# --------------------------------------------------------------------------------- validation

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


# --------------------------------------------------------------------------- RNG, run folder

def seed_epoch(seed: int, epoch: int, rank: int) -> None:
    """Global RNG for one epoch: a pure function of (seed, epoch, rank), so resuming is exact."""
    torch.manual_seed(seed * 1_000_003 + epoch * 1_009 + rank)


def rng_state() -> dict:
    """The global RNG state (CPU, and CUDA when present) as stored in epoch checkpoints."""
    state = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


class RunLog:
    """CSV + TensorBoard logging of every loss term (rank 0 only)."""

    FIELDS = ("epoch", "step", "split", "time_s")

    def __init__(self, out: Path, resume_epoch: int, global_step: int):
        self.path = out / "log.csv"
        self.rows: list[dict] = []
        if resume_epoch and self.path.exists():  # drop rows of the partial epoch a kill left behind
            with self.path.open() as f:
                self.rows = [r for r in csv.DictReader(f) if int(r["epoch"]) <= resume_epoch]
        elif self.path.exists():
            self.path.unlink()
        self._write()
        from torch.utils.tensorboard import SummaryWriter

        self.tb = SummaryWriter(str(out / "tb"), purge_step=global_step if resume_epoch else None)

    def add(self, epoch: int, step: int, split: str, values: dict, t0: float) -> None:
        """One row: the numbers of ``values`` (bools and lists skipped), rounded to 5 decimals."""
        row = {"epoch": epoch, "step": step, "split": split, "time_s": round(time.time() - t0, 1)}
        for k, v in values.items():
            if isinstance(v, int | float) and not isinstance(v, bool):
                row[k] = round(float(v), 5)
                self.tb.add_scalar(f"{split}/{k}", float(v), step)
        self.rows.append(row)
        self._write()

    def _write(self) -> None:
        fields = list(self.FIELDS)
        for r in self.rows:
            fields += [k for k in r if k not in fields]

        def write(tmp: Path) -> None:
            with tmp.open("w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=fields)
                w.writeheader()
                w.writerows(self.rows)

        atomic.write_with(self.path, write)

    def close(self) -> None:
        self.tb.close()


def epoch_checkpoints(out: Path) -> list[Path]:
    """The ``ckpt/epoch_NNN.pt`` files of a run folder, oldest first."""
    return sorted((out / "ckpt").glob("epoch_*.pt"))


def prune_checkpoints(out: Path, keep: int) -> None:
    """Delete all but the newest ``keep`` epoch checkpoints (none when keep <= 0)."""
    for old in sorted((out / "ckpt").glob("epoch_*.pt"))[:-keep] if keep > 0 else []:
        old.unlink()
