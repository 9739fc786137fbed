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

Validation (every ``train.val_every`` epochs and after the last) is
``predictor.training.validate``: minADE_5 / minFDE_5 of 5 prior samples and a 9-level
traversal of the first semantic dim (``vel_min``, ``vel_max``, ``monotonic``, ``vr_agent``),
scored by ``predictor.evaluate``'s code.

Distributed: ``torchrun --nproc_per_node 2 -m predictor.train --data D --out R ...`` (gloo on
CPU, nccl on CUDA; each rank takes an equal share of the shuffled windows, batched by similar
agent counts); rank 0 logs, validates and writes checkpoints.
CUDA steps run under autocast (bfloat16) when ``train.amp``.

:func:`train` is the sequence of the steps below; the loss, the batches, validation and the
run log are in ``predictor.training``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import nn
from tqdm import tqdm

from common.cli import module_main
from common.errors import InputError
from predictor import checkpoint as ckpt
from predictor.config import Config, TrainConfig, config_from_dict, load_config, save_config
from predictor.scoring import Semantic
from predictor.training import (
    BucketBatchSampler,
    LossModule,
    RunLog,
    epoch_checkpoints,
    make_loader,
    open_dataset,
    prune_checkpoints,
    rng_state,
    seed_epoch,
    to_device,
    validate,
    window_sizes,
)

DESCRIPTION = "train a beta-AgentFormer (optionally with the PrefCVAE loss)"


@dataclass
class Process:
    """This process's part of the run: its device and DDP rank (rank 0 logs, validates and writes)."""

    device: str
    rank: int = 0
    world: int = 1
    dist: bool = False


@dataclass
class Progress:
    """Where the run stands: the last finished epoch, optimiser steps, best val minADE_5, last val metrics."""

    epoch: int = 0
    global_step: int = 0
    best: float = math.inf
    metrics: dict = field(default_factory=dict)


@dataclass
class Optimisation:
    """The model, its loss (DDP-wrapped when distributed), the optimiser and the learning-rate schedule."""

    model: nn.Module
    loss: nn.Module
    opt: torch.optim.Optimizer
    sched: torch.optim.lr_scheduler.LRScheduler


@dataclass
class Loaders:
    """The training batches (their sampler reshuffles per epoch) and, on rank 0, the validation batches."""

    sampler: BucketBatchSampler
    train: torch.utils.data.DataLoader
    val: torch.utils.data.DataLoader | None


@dataclass
class Run:
    """What the epochs of one process share."""

    cfg: Config
    out: Path
    proc: Process
    o: Optimisation
    loaders: Loaders
    progress: Progress
    log: RunLog | None  # rank 0 only
    t0: float  # wall-clock start, for the log's time_s


# ------------------------------------------------------------------------------ the steps

def start_process(t: TrainConfig) -> Process:
    """Check the device, join the DDP group when torchrun started several processes, set threads."""
    dist = int(os.environ.get("WORLD_SIZE", "1")) > 1
    proc = Process(t.device, dist=dist)
    if proc.device.startswith("cuda") and not torch.cuda.is_available():
        raise InputError(f"--device {proc.device}: CUDA is not available on this machine")
    if dist:
        import torch.distributed as tdist

        tdist.init_process_group("nccl" if proc.device.startswith("cuda") else "gloo")
        proc.rank, proc.world = tdist.get_rank(), tdist.get_world_size()
        if proc.device.startswith("cuda"):
            proc.device = f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}"
            torch.cuda.set_device(proc.device)
    if t.threads > 0:
        torch.set_num_threads(t.threads)
    torch.use_deterministic_algorithms(proc.device == "cpu", warn_only=True)
    return proc


def read_resume_state(out: Path) -> dict:
    """The newest intact epoch checkpoint of the run folder (``--resume``).

    A corrupt newest one (a disk error, a copy cut short) is skipped with a warning, and the
    run continues from the one before; InputError when there is none, or none intact.
    """
    found = epoch_checkpoints(out)
    if not found:
        raise InputError(f"--resume: no checkpoint in {out / 'ckpt'}")
    for path in reversed(found):
        try:
            return ckpt.read_checkpoint(path)
        except InputError as exc:
            warnings.warn(f"--resume: skipping {path.name}: {exc}", stacklevel=2)
    raise InputError(f"--resume: no intact checkpoint in {out / 'ckpt'} ({len(found)} corrupt)")


def progress_of(state: dict | None) -> Progress:
    """The progress a resumed checkpoint records (a fresh one without)."""
    if state is None:
        return Progress()
    return Progress(int(state["epoch"]), int(state["global_step"]), float(state.get("best", math.inf)),
                    dict(state.get("metrics", {})))


def build_optimisation(cfg: Config, proc: Process, state: dict | None) -> Optimisation:
    """A model seeded by ``train.seed``, Adam and StepLR; resumed from ``state`` or initialised from ``train.init``."""
    t = cfg.train
    torch.manual_seed(t.seed)
    mcfg = {k: v for k, v in cfg.model.items() if k != "arch"}
    model = ckpt.build(cfg.model["arch"], **mcfg).to(proc.device)
    opt = torch.optim.Adam(model.parameters(), lr=t.lr, weight_decay=t.weight_decay)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=t.lr_step, gamma=t.lr_gamma)
    if state is not None:
        model.load_state_dict(state["state_dict"])
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
    elif t.init:  # fine-tuning: the weights of another run, a fresh optimiser
        model.load_state_dict(ckpt.load_checkpoint(t.init, arch=cfg.model["arch"])[0].state_dict())
    loss = LossModule(model, cfg)
    if proc.dist:
        loss = nn.parallel.DistributedDataParallel(loss, find_unused_parameters=True)
    return Optimisation(model, loss, opt, sched)


def build_loaders(cfg: Config, proc: Process) -> Loaders:
    """This rank's shuffled training batches; on rank 0 fixed validation batches of similar sizes."""
    t = cfg.train
    train_ds = open_dataset(cfg, cfg.data.train_split, t.max_windows, cfg.data.train_scenes)
    sampler = BucketBatchSampler(window_sizes(train_ds), t.batch_size, t.seed, proc.rank, proc.world)
    loaders = Loaders(sampler, make_loader(train_ds, t.batch_size, sampler), None)
    if proc.rank == 0:  # fixed batches of similar sizes: fast, and the same every epoch
        val_ds = open_dataset(cfg, cfg.data.val_split, t.val_windows, cfg.data.val_scenes)
        val_bs = max(t.batch_size, 16)
        loaders.val = make_loader(val_ds, val_bs, BucketBatchSampler(window_sizes(val_ds), val_bs, 0, chunk=1 << 30))
    return loaders


def train_epoch(run: Run, epoch: int, on_step=None) -> dict:
    """One pass over this rank's batches (RNG re-seeded from the epoch), then a scheduler step.

    Returns the epoch's mean of every loss term; a step whose loss is not finite is skipped.
    """
    t, proc, o, loaders, progress, log = run.cfg.train, run.proc, run.o, run.loaders, run.progress, run.log
    seed_epoch(t.seed, epoch, proc.rank)
    loaders.sampler.set_epoch(epoch)
    o.model.train()
    amp = t.amp and proc.device.startswith("cuda")
    running: dict[str, float] = {}
    count = 0
    bar = tqdm(loaders.train, desc=f"epoch {epoch}/{t.epochs}", disable=proc.rank != 0, dynamic_ncols=True,
               mininterval=1.0 if sys.stderr.isatty() else 30.0)
    for batch in bar:
        batch = to_device(batch, proc.device)
        with torch.autocast("cuda", dtype=torch.bfloat16, enabled=amp):
            total, terms = o.loss(batch)
        o.opt.zero_grad(set_to_none=True)
        if not torch.isfinite(total):
            continue  # a degenerate batch (e.g. no agent with a future): skip, do not poison Adam
        total.backward()
        if t.grad_clip > 0:
            nn.utils.clip_grad_norm_(o.model.parameters(), t.grad_clip)
        o.opt.step()
        progress.global_step += 1
        count += 1
        values = {k: float(v.detach()) for k, v in terms.items()}
        for k, v in values.items():
            running[k] = running.get(k, 0.0) + v
        bar.set_postfix(loss=f"{running['total'] / count:.3f}", refresh=False)
        if log is not None and progress.global_step % t.log_every == 0:
            log.add(epoch, progress.global_step, "train_step", values, run.t0)
        if on_step is not None:
            on_step(epoch, progress.global_step)
    o.sched.step()
    return {k: v / max(count, 1) for k, v in running.items()}


def validate_epoch(run: Run, epoch: int, train_total: float) -> None:
    """Validate, log the row and a summary line, and write ``best.pt`` when val minADE_5 improved."""
    sd, progress = run.cfg.pref.dims[0], run.progress
    metrics = validate(run.o.model, run.loaders.val, run.proc.device, Semantic(sd.dim, sd.metric))
    progress.metrics = metrics
    run.log.add(epoch, progress.global_step, "val", metrics, run.t0)
    tqdm.write(f"epoch {epoch}: train {train_total:.3f} "
               f"val minADE_5 {metrics['minADE_5']:.3f} minFDE_5 {metrics['minFDE_5']:.3f} "
               f"vr {metrics.get('vr_agent', float('nan')):.4f} traversal {metrics.get('traversal')}")
    if metrics["minADE_5"] < progress.best:
        progress.best = metrics["minADE_5"]
        ckpt.save_checkpoint(run.out / "best.pt", **ckpt.model_state(
            run.o.model, run.cfg.to_dict(), epoch=epoch, metrics=metrics))


def save_epoch(run: Run, epoch: int) -> None:
    """The epoch checkpoint (with optimiser, scheduler and RNG state), then prune the old ones."""
    o, progress = run.o, run.progress
    ckpt.save_checkpoint(run.out / "ckpt" / f"epoch_{epoch:03d}.pt", **ckpt.model_state(
        o.model, run.cfg.to_dict(), epoch=epoch, global_step=progress.global_step, best=progress.best,
        metrics=progress.metrics, optimizer=o.opt.state_dict(), scheduler=o.sched.state_dict(), rng=rng_state()))
    prune_checkpoints(run.out, run.cfg.train.keep_last)


def end_epoch(run: Run, epoch: int, epoch_terms: dict) -> None:
    """Rank 0 after an epoch: its training row, validation when due, the epoch checkpoint."""
    t = run.cfg.train
    lr = run.o.opt.param_groups[0]["lr"]
    run.log.add(epoch, run.progress.global_step, "train", {**epoch_terms, "lr": lr}, run.t0)
    if epoch % t.val_every == 0 or epoch == t.epochs:
        validate_epoch(run, epoch, epoch_terms.get("total", float("nan")))
    save_epoch(run, epoch)


def finish(run: Run) -> None:
    """Close the log and leave the DDP group."""
    if run.log is not None:
        run.log.close()
    if run.proc.dist:
        torch.distributed.destroy_process_group()


# -------------------------------------------------------------------------------- the loop

def train(cfg: Config, out: str | Path, resume: bool = False, on_step=None) -> dict:
    """Train per ``cfg`` into the run folder ``out``; returns the last validation metrics.

    ``on_step(epoch, step)`` is called after every optimiser step (progress hooks, tests).
    """
    out = Path(out)
    proc = start_process(cfg.train)
    state = read_resume_state(out) if resume else None
    progress = progress_of(state)
    out.mkdir(parents=True, exist_ok=True)
    if proc.rank == 0:
        save_config(cfg, out / "config.yaml")
    o = build_optimisation(cfg, proc, state)
    loaders = build_loaders(cfg, proc)
    log = RunLog(out, progress.epoch, progress.global_step) if proc.rank == 0 else None
    run = Run(cfg, out, proc, o, loaders, progress, log, time.time())
    for epoch in range(progress.epoch + 1, cfg.train.epochs + 1):
        epoch_terms = train_epoch(run, epoch, on_step)
        if proc.rank == 0:
            end_epoch(run, epoch, epoch_terms)
        if proc.dist:
            torch.distributed.barrier()
    finish(run)
    return progress.metrics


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
    """Entry point for ``python -m predictor.train`` (what torchrun launches): the options of `prefcvae train`."""
    return module_main("prefcvae train", add_arguments, run, DESCRIPTION, argv)


if __name__ == "__main__":
    sys.exit(main())
