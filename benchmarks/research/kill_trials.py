"""Kill -9 at random points of ``prefcvae bench``, ``study`` and ``train``, resume, and check nothing is lost or duplicated.

    python -m benchmarks.research.kill_trials bench --trials 20 --out runs/kill-bench
    python -m benchmarks.research.kill_trials study --trials 10 --out runs/kill-study
    python -m benchmarks.research.kill_trials train --trials 20 --out runs/kill-train --data ../shared/data/nuscenes_pred

Each trial starts the command in a fresh folder, in its own process group, sends SIGKILL to the
whole group (main process and workers) after a random delay drawn from 5-95 % of the reference
run's duration, then resumes it to the end, and compares the result with an uninterrupted
reference run of the same command:

* bench and study: every episode key exactly once in ``episodes.jsonl``, no unreadable line,
  every outcome field equal to the reference (a study resumes by itself, in chunks);
* train: every epoch checkpoint and ``best.pt`` with weights bitwise equal to the reference.

It prints one line per trial and a summary, writes ``OUT/kill_trials.json``, exits 1 on a mismatch.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

from common import atomic

BENCH_ARGS = ["--scenarios", "highway,sumo-merge", "--modes", "controlled,cv", "--k", "3", "--episodes", "3",
              "--duration", "3", "--no-k-sweep", "--workers", "2", "--no-progress"]
OUTCOME = ("status", "collision", "collision_time_s", "steps", "progress_m", "mean_speed", "min_distance_m",
           "fallbacks", "plans")


STUDY_ARGS = ["--scenarios", "highway,sumo-merge", "--modes", "controlled,cv", "--pairs", "3", "--chunk", "1",
              "--duration", "3", "--workers", "2", "--no-progress"]


def _command(kind: str, out: Path, data: str | None) -> list[str]:
    if kind == "bench":
        return [sys.executable, "-m", "benchmarks.cli", "bench", *BENCH_ARGS, "--out", str(out), "--resume"]
    if kind == "study":
        return [sys.executable, "-m", "benchmarks.cli", "study", *STUDY_ARGS, "--out", str(out)]
    return [sys.executable, "-m", "benchmarks.cli", "train", "--data", data, "--preset", "mlp", "--epochs", "12",
            "--max-windows", "256", "--val-windows", "64", "--threads", "1", "--batch-size", "8", "--seed", "0",
            "--out", str(out)]


def _run(cmd: list[str], kill_after: float | None) -> tuple[bool, float]:
    """Run ``cmd``; SIGKILL its process group after ``kill_after`` s. (killed, seconds)."""
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        proc.wait(timeout=kill_after)
        return False, time.monotonic() - t0
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return True, time.monotonic() - t0


def _bench_rows(out: Path) -> tuple[dict, list[str]]:
    problems, rows = [], {}
    lines = (out / "episodes.jsonl").read_text().splitlines() if (out / "episodes.jsonl").exists() else []
    for n, line in enumerate(lines, 1):
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            problems.append(f"line {n} unreadable")
            continue
        if r["key"] in rows:
            problems.append(f"{r['key']} twice")
        rows[r["key"]] = r
    return rows, problems


def _compare_bench(ref: Path, out: Path) -> list[str]:
    want, _ = _bench_rows(ref)
    got, problems = _bench_rows(out)
    problems += [f"{k} missing" for k in want if k not in got] + [f"{k} extra" for k in got if k not in want]
    for k in set(want) & set(got):
        problems += [f"{k}.{f}: {got[k].get(f)} != {want[k].get(f)}" for f in OUTCOME if got[k].get(f) != want[k].get(f)]
    return problems


def _compare_train(ref: Path, out: Path) -> list[str]:
    import torch

    from predictor import checkpoint as ckpt

    problems = []
    names = sorted(p.relative_to(ref) for p in [*ref.glob("ckpt/*.pt"), ref / "best.pt"] if p.exists())
    for name in names:
        if not (out / name).exists():
            problems.append(f"{name} missing")
            continue
        a, b = ckpt.read_checkpoint(ref / name)["state_dict"], ckpt.read_checkpoint(out / name)["state_dict"]
        if a.keys() != b.keys() or any(not torch.equal(a[k], b[k]) for k in a):
            problems.append(f"{name}: weights differ")
    return problems


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("kind", choices=("bench", "study", "train"))
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--data", default=os.environ.get("PREFCVAE_DATA", "../shared/data/nuscenes_pred"))
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    rng = random.Random(args.seed)
    ref = args.out / "reference"
    episodes = args.kind in ("bench", "study")
    resume = [] if episodes else ["--resume"]  # bench always passes --resume; a study always resumes
    _, ref_s = _run(_command(args.kind, ref, args.data), None)  # also the duration to draw kills from
    compare = _compare_bench if episodes else _compare_train
    trials, problems = [], []
    for i in range(args.trials):
        out = args.out / f"trial_{i:02d}"
        delay = rng.uniform(0.05, 0.95) * ref_s
        killed, took = _run(_command(args.kind, out, args.data), delay)
        has_state = (out / "episodes.jsonl").exists() if episodes else any((out / "ckpt").glob("*.pt"))
        _run(_command(args.kind, out, args.data) + (resume if any((out / "ckpt").glob("*.pt")) else []), None)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            found = [f"trial {i}: {p}" for p in compare(ref, out)]
        problems += found
        trials.append({"trial": i, "kill_after_s": round(delay, 2), "killed": killed, "left_state": has_state,
                       "problems": len(found)})
        print(f"trial {i:2d}: {'killed' if killed else 'finished'} after {took:.1f} s"
              f"{', resumed from what it left' if killed and has_state else ''}; {len(found)} problem(s)", flush=True)
    summary = {"kind": args.kind, "trials": trials, "killed": sum(t["killed"] for t in trials),
               "reference_s": round(ref_s, 1), "problems": problems}
    atomic.write_json(args.out / "kill_trials.json", summary, indent=1)
    print(f"{args.kind}: {summary['killed']} of {args.trials} trials killed mid-run; "
          f"{len(problems)} problem(s) against the uninterrupted run" + (f": {problems[:5]}" if problems else ""))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
