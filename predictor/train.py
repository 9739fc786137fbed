"""`prefcvae train`: train a trajectory CVAE (beta-AgentFormer or the MLP reference) with PrefCVAE.

Loss per step (AgentFormer's nuScenes recipe without DLow, plus the paper's preference term):

* ``recon``   — squared error of the decode of one posterior sample, summed over the observed
  future frames (``fut_mask``) and x/y, averaged over agents;
* ``kl``      — KL(q(z|x,y) || p(z|x)) summed over latent dims, floored at ``kl_min_clip``;
* ``variety`` — best-of-K squared error of K prior samples (K = ``train.sample_k``);
* ``pref``    — ``predictor.prefcvae`` term, lambda * mean(b * L_pref), b ~ Bernoulli(nu).

All decodes of a step share one ``model.decode`` call (S = 1 + K + 2P samples).

Run folder ``--out RUN``: ``config.yaml`` (resolved), ``log.csv`` (every loss term, train and
val rows), ``tb/`` (TensorBoard), ``ckpt/epoch_NNN.pt`` (last ``keep_last`` kept, with
optimizer/scheduler/RNG state), ``best.pt`` (by val minADE_5, weights only). ``--resume``
continues from the newest epoch checkpoint (a killed run loses at most its partial epoch) and
gives the same weights as an uninterrupted run: the shuffle order and the global RNG are
re-seeded from (seed, epoch, rank) at every epoch start.

Distributed: ``torchrun --nproc_per_node 2 -m predictor.train --data D --out R ...`` (gloo on
CPU, nccl on CUDA; each rank takes an equal share of the shuffled windows, batched by similar
agent counts); rank 0 logs, validates and writes checkpoints.
CUDA steps run under autocast (bfloat16) when ``train.amp``.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from pathlib import Path

import torch
from torch import nn
from torch.utils.data import DataLoader, Sampler, Subset
from tqdm import tqdm

from common.errors import InputError
from predictor import checkpoint as ckpt
from predictor.config import Config, config_from_dict, load_config, save_config
from predictor.data.batch import eval_mask
from predictor.metrics import SEMANTIC_METRICS, violating_pairs
from predictor.model import beta as beta_latent
from predictor.prefcvae import preference_from_predictions, sample_pairs

TRAVERSAL = torch.linspace(0.1, 0.9, 9)
VAL_K = 5
VAL_SEED = 1234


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
            z_pair = sample_pairs((b_, n_), model.nz, p.dims, p.z_range, agents.device)  # [B, N, 2P, nz]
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


# --------------------------------------------------------------------------------- validation

@torch.inference_mode()
def fast_validation(model, loader, device: str, cfg: Config) -> dict:
    """minADE_5 / minFDE_5 (5 prior samples) and a 9-level traversal on the first semantic dim.

    Evaluated agents = ``eval_mask``; a fixed generator keeps the numbers comparable between
    epochs without touching the training RNG. The full evaluation is ``predictor.evaluate``.
    """
    model.eval()
    gen = torch.Generator(device=device).manual_seed(VAL_SEED)
    sd = cfg.pref.dims[0]
    metric = SEMANTIC_METRICS[sd.metric]
    ade_sum = fde_sum = 0.0
    n = 0
    vel_sum = torch.zeros(len(TRAVERSAL))
    violations = 0
    for batch in loader:
        batch = _to_device(batch, device)
        mask = eval_mask(batch)  # [B, N]
        if not mask.any():
            continue
        ctx = model.context(batch)
        ap, bp = (x.float() for x in model.prior(ctx))
        z = beta_latent.rsample(ap, bp, n=VAL_K, generator=gen)  # [B, N, 5, nz]
        z_lv = beta_latent.mode(ap, bp).unsqueeze(2).repeat(1, 1, len(TRAVERSAL), 1)  # [B, N, 9, nz]
        z_lv[..., sd.dim] = TRAVERSAL.to(device)
        pred = model.decode(ctx, torch.cat([z, z_lv], dim=2)).float()  # [B, N, 14, 12, 2]
        dist = (pred[:, :, :VAL_K] - batch["fut"].unsqueeze(2)).norm(dim=-1)  # [B, N, 5, 12]
        ade_sum += float(dist.mean(-1).min(-1).values[mask].sum())
        fde_sum += float(dist[..., -1].min(-1).values[mask].sum())
        s = len(TRAVERSAL)
        past = batch["past"].unsqueeze(2).expand(*mask.shape, s, *batch["past"].shape[2:])
        head = batch["heading"][..., -1].unsqueeze(2).expand(*mask.shape, s)
        vel = metric(past, pred[:, :, VAL_K:], head)[mask]  # [A, 9]
        vel_sum += vel.sum(0).cpu()
        violations += int((violating_pairs(vel.cpu().numpy()) > 0).sum())  # the paper's definition, one place
        n += int(mask.sum())
    model.train()
    if n == 0:
        return {"minADE_5": float("nan"), "minFDE_5": float("nan"), "n_agents": 0}
    vel_mean = (vel_sum / n).tolist()
    return {"minADE_5": ade_sum / n, "minFDE_5": fde_sum / n, "vr_agent": violations / n,
            "vel_min": vel_mean[0], "vel_max": vel_mean[-1],
            "monotonic": bool(all(b > a for a, b in zip(vel_mean, vel_mean[1:]))),
            "traversal": [round(v, 3) for v in vel_mean], "n_agents": n}


# ------------------------------------------------------------------------------ data, helpers

def _to_device(batch: dict, device: str) -> dict:
    return {k: (v.to(device, non_blocking=True) if torch.is_tensor(v) else v) for k, v in batch.items()}


def _dataset(cfg: Config, split: str, limit: int, scenes=None):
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


def _loader(ds, batch_size: int, sampler=None):
    from predictor.data import collate_windows

    if isinstance(sampler, BucketBatchSampler):
        return DataLoader(ds, batch_sampler=sampler, num_workers=0, collate_fn=collate_windows)
    return DataLoader(ds, batch_size=batch_size, shuffle=False, num_workers=0,
                      collate_fn=collate_windows, drop_last=False)


def _seed_epoch(seed: int, epoch: int, rank: int) -> None:
    """Global RNG for one epoch: a pure function of (seed, epoch, rank), so resuming is exact."""
    torch.manual_seed(seed * 1_000_003 + epoch * 1_009 + rank)


def _rng_state() -> dict:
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
        tmp = self.path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=fields)
            w.writeheader()
            w.writerows(self.rows)
        os.replace(tmp, self.path)

    def close(self) -> None:
        self.tb.close()


def _latest_epoch_ckpt(out: Path) -> Path | None:
    found = sorted((out / "ckpt").glob("epoch_*.pt"))
    return found[-1] if found else None


def _prune(out: Path, keep: int) -> None:
    for old in sorted((out / "ckpt").glob("epoch_*.pt"))[:-keep] if keep > 0 else []:
        old.unlink()


# -------------------------------------------------------------------------------- the loop

def train(cfg: Config, out: str | Path, resume: bool = False, on_step=None) -> dict:
    """Train per ``cfg`` into the run folder ``out``; returns the last validation metrics.

    ``on_step(epoch, step)`` is called after every optimiser step (progress hooks, tests).
    """
    out = Path(out)
    t = cfg.train
    dist = int(os.environ.get("WORLD_SIZE", "1")) > 1
    rank, world = 0, 1
    device = t.device
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise InputError(f"--device {device}: CUDA is not available on this machine")
    if dist:
        import torch.distributed as tdist

        backend = "nccl" if device.startswith("cuda") else "gloo"
        tdist.init_process_group(backend)
        rank, world = tdist.get_rank(), tdist.get_world_size()
        if device.startswith("cuda"):
            device = f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}"
            torch.cuda.set_device(device)
    if t.threads > 0:
        torch.set_num_threads(t.threads)
    torch.use_deterministic_algorithms(device == "cpu", warn_only=True)

    start_epoch, global_step, best = 0, 0, math.inf
    state = None
    if resume:
        latest = _latest_epoch_ckpt(out)
        if latest is None:
            raise InputError(f"--resume: no checkpoint in {out / 'ckpt'}")
        state = ckpt.read_checkpoint(latest)
        start_epoch, global_step = int(state["epoch"]), int(state["global_step"])
        best = float(state.get("best", math.inf))
    out.mkdir(parents=True, exist_ok=True)
    if rank == 0:
        save_config(cfg, out / "config.yaml")

    torch.manual_seed(t.seed)
    mcfg = {k: v for k, v in cfg.model.items() if k != "arch"}
    model = ckpt.build(cfg.model["arch"], **mcfg).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=t.lr, weight_decay=t.weight_decay)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=t.lr_step, gamma=t.lr_gamma)
    if state is not None:
        model.load_state_dict(state["state_dict"])
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
    elif t.init:  # fine-tuning: the weights of another run, a fresh optimiser
        model.load_state_dict(ckpt.load_checkpoint(t.init, arch=cfg.model["arch"])[0].state_dict())
    loss_mod = LossModule(model, cfg)
    if dist:
        loss_mod = nn.parallel.DistributedDataParallel(loss_mod, find_unused_parameters=True)

    train_ds = _dataset(cfg, cfg.data.train_split, t.max_windows, cfg.data.train_scenes)
    sampler = BucketBatchSampler(window_sizes(train_ds), t.batch_size, t.seed, rank, world)
    train_dl = _loader(train_ds, t.batch_size, sampler)
    val_ds = _dataset(cfg, cfg.data.val_split, t.val_windows, cfg.data.val_scenes) if rank == 0 else None
    val_dl = None
    if rank == 0:  # fixed batches of similar sizes: fast, and the same every epoch
        val_bs = max(t.batch_size, 16)
        val_dl = _loader(val_ds, val_bs, BucketBatchSampler(window_sizes(val_ds), val_bs, 0, chunk=1 << 30))
    log = RunLog(out, start_epoch, global_step) if rank == 0 else None
    amp = t.amp and device.startswith("cuda")
    t0 = time.time()
    metrics: dict = dict(state.get("metrics", {})) if state is not None else {}
    for epoch in range(start_epoch + 1, t.epochs + 1):
        _seed_epoch(t.seed, epoch, rank)
        sampler.set_epoch(epoch)
        model.train()
        running: dict[str, float] = {}
        count = 0
        bar = tqdm(train_dl, desc=f"epoch {epoch}/{t.epochs}", disable=rank != 0, dynamic_ncols=True,
                   mininterval=1.0 if sys.stderr.isatty() else 30.0)
        for batch in bar:
            batch = _to_device(batch, device)
            with torch.autocast("cuda", dtype=torch.bfloat16, enabled=amp):
                total, terms = loss_mod(batch)
            opt.zero_grad(set_to_none=True)
            if not torch.isfinite(total):
                continue  # a degenerate batch (e.g. no agent with a future): skip, do not poison Adam
            total.backward()
            if t.grad_clip > 0:
                nn.utils.clip_grad_norm_(model.parameters(), t.grad_clip)
            opt.step()
            global_step += 1
            count += 1
            values = {k: float(v.detach()) for k, v in terms.items()}
            for k, v in values.items():
                running[k] = running.get(k, 0.0) + v
            bar.set_postfix(loss=f"{running['total'] / count:.3f}", refresh=False)
            if log is not None and global_step % t.log_every == 0:
                log.add(epoch, global_step, "train_step", values, t0)
            if on_step is not None:
                on_step(epoch, global_step)
        sched.step()
        if rank == 0:
            epoch_terms = {k: v / max(count, 1) for k, v in running.items()}
            epoch_terms["lr"] = opt.param_groups[0]["lr"]
            log.add(epoch, global_step, "train", epoch_terms, t0)
            if epoch % t.val_every == 0 or epoch == t.epochs:
                metrics = fast_validation(model, val_dl, device, cfg)
                log.add(epoch, global_step, "val", metrics, t0)
                tqdm.write(f"epoch {epoch}: train {epoch_terms.get('total', float('nan')):.3f} "
                           f"val minADE_5 {metrics['minADE_5']:.3f} minFDE_5 {metrics['minFDE_5']:.3f} "
                           f"vr {metrics.get('vr_agent', float('nan')):.4f} traversal {metrics.get('traversal')}")
                if metrics["minADE_5"] < best:
                    best = metrics["minADE_5"]
                    ckpt.save_checkpoint(out / "best.pt", **ckpt.model_state(
                        model, cfg.to_dict(), epoch=epoch, metrics=metrics))
            ckpt.save_checkpoint(out / "ckpt" / f"epoch_{epoch:03d}.pt", **ckpt.model_state(
                model, cfg.to_dict(), epoch=epoch, global_step=global_step, best=best, metrics=metrics,
                optimizer=opt.state_dict(), scheduler=sched.state_dict(), rng=_rng_state()))
            _prune(out, t.keep_last)
        if dist:
            torch.distributed.barrier()
    if log is not None:
        log.close()
    if dist:
        torch.distributed.destroy_process_group()
    return metrics


# ---------------------------------------------------------------------------------------- CLI

def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="data root holding label/<split>/ and map_0.1/")
    p.add_argument("--out", required=True, help="run folder (created; with --resume: continued)")
    p.add_argument("--preset", default="small", help="small | paper | mlp (predictor/configs/<name>.yaml)")
    p.add_argument("--config", help="YAML file applied on top of the preset (same sections)")
    p.add_argument("--use-rate", type=float, help="PrefCVAE use rate nu (0 = base model)")
    p.add_argument("--pref-weight", type=float, help="PrefCVAE weight lambda")
    p.add_argument("--eta", type=float, help="sigmoid sharpness eta of the oracle preference")
    p.add_argument("--nz", type=int, help="latent size")
    p.add_argument("--epochs", type=int)
    p.add_argument("--batch-size", type=int, help="windows per step")
    p.add_argument("--lr", type=float)
    p.add_argument("--seed", type=int)
    p.add_argument("--device", help="cpu | cuda | cuda:N")
    p.add_argument("--threads", type=int, help="torch CPU threads (1 lets two trainings share 2 cores)")
    p.add_argument("--max-windows", type=int, help="train on the first N windows only (tests, smoke runs)")
    p.add_argument("--val-windows", type=int, help="validate on the first N val windows only")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its newest checkpoint")
    p.add_argument("--init", help="fine-tune: start from this checkpoint's weights (and its model config)")


def config_from_args(args) -> Config:
    """The resolved config: preset, --config file, flags (with --resume: the run's saved config + flags)."""
    overrides = {
        "model": {"nz": args.nz},
        "train": {"epochs": args.epochs, "batch_size": args.batch_size, "lr": args.lr, "seed": args.seed,
                  "device": args.device, "threads": args.threads, "max_windows": args.max_windows,
                  "val_windows": args.val_windows},
        "pref": {"use_rate": args.use_rate, "weight": args.pref_weight, "eta": args.eta},
        "data": {"root": str(args.data)},
    }
    if getattr(args, "init", None):
        overrides["train"]["init"] = str(args.init)
    saved = Path(args.out) / "config.yaml"
    if args.resume and saved.is_file():
        import yaml

        cfg = config_from_dict(yaml.safe_load(saved.read_text()), str(saved))
        return load_config(cfg.preset, saved, overrides)
    cfg = load_config(args.preset, args.config, overrides)
    if cfg.train.init:  # the architecture must be the checkpoint's, whatever the preset says
        init = ckpt.read_checkpoint(cfg.train.init)
        cfg.model = dict(init["model_cfg"], arch=init["arch"])
    return cfg


def run(args) -> int:
    cfg = config_from_args(args)
    train(cfg, args.out, resume=args.resume)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point for ``python -m predictor.train`` (what torchrun launches)."""
    from benchmarks.cli import main as cli_main

    return cli_main(["train", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
