"""Inference latency and training throughput of beta-AgentFormer (small preset).

``python -m benchmarks.speed predictor [--agents 4 8 16] [--k 5 9] [--repeats R] [--json FILE]``.

- inference: one window of A agents, ``context`` + ``prior`` + ``decode`` of K prior samples,
  with the KV-cached decoder (the default) and, as the baseline, the uncached decoder that
  re-runs the growing sequence every step; both in the same run, repeats interleaved, so
  that machine load hits both alike. Rows: ``what="inference"``, ``agents``, ``k``,
  ``median_ms``, ``p95_ms``, ``baseline_median_ms``, ``baseline_p95_ms``, ``speedup``.
  ``cpu_median_ms`` / ``baseline_cpu_median_ms`` are the process CPU times of the same calls
  (closer to an idle machine's latency when the machine is shared) and ``load_avg_1m`` the load.
- training: forward + backward + Adam step on batches of 32 windows of A agents, decoding
  S = 1 posterior + 5 variety + 2 preference samples in one call (what ``predictor.training``
  does). Rows: ``what="train"``, ``agents``, ``k`` (= S), ``windows_per_s``, ``median_ms``
  (per batch), ``baseline_windows_per_s`` (uncached decoder).

Inputs are synthetic windows (``predictor.testing.example_batch``) with map patches, so the
benchmark needs no data. Threads default to 1 (as a bench worker and a training run use them).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

from predictor.model import beta, build_model
from predictor.model.agentformer import PAPER, SMALL
from predictor.testing import example_batch

PRESETS = {"small": SMALL, "paper": PAPER}
TRAIN_SAMPLES = 1 + 5 + 2  # posterior + variety (K = 5) + one preference pair


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", choices=sorted(PRESETS), default="small")
    p.add_argument("--agents", type=int, nargs="+", default=[4, 8, 16])
    p.add_argument("--k", type=int, nargs="+", default=[5, 9])
    p.add_argument("--repeats", type=int, default=50, help="timed inference calls per setting")
    p.add_argument("--train-agents", type=int, nargs="*", default=[4],
                   help="agents per window of the training batches")
    p.add_argument("--train-repeats", type=int, default=3, help="timed training steps per setting")
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--threads", type=int, default=1)


def _p95(xs: list[float]) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, round(0.95 * (len(xs) - 1)))]


def _infer_once(model, batch, k: int, cached: bool, gen: torch.Generator) -> tuple[float, float]:
    """(wall, CPU) seconds for context + prior + decode of k samples of one window."""
    t0, c0 = time.perf_counter(), time.process_time()
    ctx = model.context(batch)
    alpha, beta_ = model.prior(ctx)
    z = beta.rsample(alpha, beta_, n=k, generator=gen)
    model.decode(ctx, z, use_cache=cached)
    return time.perf_counter() - t0, time.process_time() - c0


def inference_rows(model, agents: int, ks: list[int], repeats: int, patch: int) -> list[dict]:
    batch = example_batch((agents,), seed=agents, patch=patch)
    rows = []
    with torch.inference_mode():
        for k in ks:
            gen = torch.Generator().manual_seed(0)
            fast, slow, fast_cpu, slow_cpu = [], [], [], []
            for r in range(repeats + 3):  # interleaved; the first 3 warm up
                (f, fc), (s, sc) = _infer_once(model, batch, k, True, gen), _infer_once(model, batch, k, False, gen)
                if r >= 3:
                    fast.append(f * 1e3)
                    slow.append(s * 1e3)
                    fast_cpu.append(fc * 1e3)
                    slow_cpu.append(sc * 1e3)
            med, base = statistics.median(fast), statistics.median(slow)
            rows.append({"what": "inference", "agents": agents, "k": k,
                         "median_ms": round(med, 2), "p95_ms": round(_p95(fast), 2),
                         "baseline_median_ms": round(base, 2), "baseline_p95_ms": round(_p95(slow), 2),
                         "speedup": round(base / med, 2),
                         "cpu_median_ms": round(statistics.median(fast_cpu), 2),
                         "baseline_cpu_median_ms": round(statistics.median(slow_cpu), 2),
                         "load_avg_1m": round(os.getloadavg()[0], 1)})
    return rows


def _train_step(model, opt, batch, cached: bool) -> float:
    """Seconds for one forward + backward + optimizer step with an ELBO-like loss."""
    t0 = time.perf_counter()
    ctx = model.context(batch)
    ap, bp = model.prior(ctx)
    aq, bq = model.posterior(ctx, batch["fut"], batch["fut_mask"])
    z = torch.cat([beta.rsample(aq, bq, n=1), beta.rsample(ap, bp, n=TRAIN_SAMPLES - 1)], dim=2)
    pred = model.decode(ctx, z, use_cache=cached)  # [B, N, S, 12, 2]
    mask = batch["agent_mask"]
    err = (pred - batch["fut"][:, :, None]).square().sum(-1).mean(-1)  # [B, N, S]
    loss = (err[..., 0] + err[..., 1:6].min(-1).values)[mask].mean()
    travelled = (pred[:, :, 6:, -1] - pred[:, :, 6:, 0]).norm(dim=-1)  # stands in for the preference term
    loss = loss + beta.kl_clipped(aq, bq, ap, bp, 2.0)[mask].mean() + 0.01 * travelled[mask].mean()
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    return time.perf_counter() - t0


def train_rows(cfg: dict, agents: int, batch_size: int, repeats: int, patch: int) -> list[dict]:
    batch = example_batch((agents,) * batch_size, seed=1, patch=patch)
    torch.manual_seed(0)
    model = build_model("beta_agentformer", **cfg).train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    fast, slow = [], []
    for r in range(repeats + 1):  # interleaved; the first one warms up
        f, s = _train_step(model, opt, batch, True), _train_step(model, opt, batch, False)
        if r:
            fast.append(f)
            slow.append(s)
    med, base = statistics.median(fast), statistics.median(slow)
    return [{"what": "train", "agents": agents, "k": TRAIN_SAMPLES, "batch_size": batch_size,
             "windows_per_s": round(batch_size / med, 1), "median_ms": round(med * 1e3, 1),
             "baseline_windows_per_s": round(batch_size / base, 1)}]


def _print(rows: list[dict]) -> None:
    for row in rows:
        if row["what"] == "inference":
            print(f"inference  agents={row['agents']:>2}  K={row['k']}  median {row['median_ms']:7.2f} ms"
                  f"  p95 {row['p95_ms']:7.2f} ms   uncached baseline {row['baseline_median_ms']:7.2f} ms"
                  f"  (x{row['speedup']})   CPU time {row['cpu_median_ms']:.2f} vs {row['baseline_cpu_median_ms']:.2f} ms"
                  f"   load {row['load_avg_1m']}")
        else:
            print(f"train      agents={row['agents']:>2}  S={row['k']}  {row['windows_per_s']:7.1f} windows/s"
                  f"  ({row['median_ms']:.0f} ms per batch of {row['batch_size']})"
                  f"   uncached baseline {row['baseline_windows_per_s']:.1f} windows/s")


def run(args) -> list[dict]:
    torch.set_num_threads(args.threads)
    cfg = dict(PRESETS[args.preset], dropout=0.0)  # inference ignores dropout; training runs without it
    patch = cfg["map_patch"]
    torch.manual_seed(0)
    model = build_model("beta_agentformer", **cfg).eval()
    torch.nn.init.normal_(model.decoder.head.weight, std=0.05)  # a trained head is not zero
    rows = []
    for agents in args.agents:
        rows += inference_rows(model, agents, args.k, args.repeats, patch)
    for agents in args.train_agents:
        rows += train_rows(cfg, agents, args.batch_size, args.train_repeats, patch)
    for row in rows:
        row.update(preset=args.preset, threads=args.threads)
    _print(rows)
    return rows

