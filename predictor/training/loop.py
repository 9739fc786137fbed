"""The training loop: :func:`train` is the sequence of the steps below (see ``predictor.training``)."""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import nn
from tqdm import tqdm

from common.errors import InputError
from predictor import checkpoint as ckpt
from predictor.config import Config, TrainConfig, save_config
from predictor.scoring import Semantic
from predictor.training.batches import BucketBatchSampler, make_loader, open_dataset, to_device, window_sizes
from predictor.training.loss import LossModule
from predictor.training.run_folder import (
    RunLog,
    first_missing,
    prune_checkpoints,
    read_resume_state,
    remove_failed,
    rng_state,
    seed_epoch,
)
from predictor.training.validation import validate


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
        raise InputError(f"--device {proc.device}: CUDA is not available")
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




def train(cfg: Config, out: str | Path, resume: bool = False, on_step=None) -> dict:
    """Train per ``cfg`` into the run folder ``out``; returns the last validation metrics.

    ``on_step(epoch, step)`` is called after every optimiser step (progress hooks, tests). The
    model, an ``init`` checkpoint and the data are read before ``out`` is made; a run that fails
    before its first epoch checkpoint removes the folders it made (a folder that was there stays).
    """
    out = Path(out)
    created = first_missing(out)  # before any rank can make it: DDP's start is a rendezvous
    proc = start_process(cfg.train)
    state = read_resume_state(out) if resume else None
    progress = progress_of(state)
    o = build_optimisation(cfg, proc, state)
    loaders = build_loaders(cfg, proc)
    log = None
    try:
        out.mkdir(parents=True, exist_ok=True)
        if proc.rank == 0:
            save_config(cfg, out / "config.yaml")
            log = RunLog(out, progress.epoch, progress.global_step)
        run = Run(cfg, out, proc, o, loaders, progress, log, time.time())
        for epoch in range(progress.epoch + 1, cfg.train.epochs + 1):
            epoch_terms = train_epoch(run, epoch, on_step)
            if proc.rank == 0:
                end_epoch(run, epoch, epoch_terms)
            if proc.dist:
                torch.distributed.barrier()
    except BaseException:
        if log is not None:
            log.close()
        if proc.rank == 0:
            remove_failed(out, created)
        raise
    finish(run)
    return progress.metrics
