"""The paper's hyperparameter study: `python -m benchmarks.study.hyperparameters`.

Each cell (use rate nu, weight lambda, latent size nz, seed) trains a model with
``predictor.training`` (through its CLI, ``python -m predictor.cli.train``) and evaluates its
last-epoch checkpoint with ``predictor.evaluate`` (``prefcvae evaluate``), both in subprocesses.
The grids are the paper's (Sec. Hyperparameter Analysis):

* ``use_rate`` — nu in {0, .05, .1, .15, .2, .25, .5, 1}, lambda 16, nz 2 (Tables 1, 2, figure);
* ``weight``   — nu in {.05, .1, .15, .2, .25}, lambda in {8, 32}, nz 2 (Table 3);
* ``nz``       — nz in {8, 16, 32}, lambda in {16, 32}, nu 0.25 (Table 4);

each over seeds {0, 1, 2}. ``--study`` picks grids; ``--use-rates``, ``--weights``, ``--nz``
and ``--seeds`` replace that axis in every picked grid (a cell shared by grids runs once).

Cells live in ``OUT/cells/<name>/`` (``cell.json`` spec, ``run/`` training folder,
``train.log``, ``eval.log``, ``report.json``); a cell with a report is skipped on rerun, an
interrupted training resumes. ``--workers N`` runs cells in parallel processes;
``--ray-address ADDR`` sends them to a Ray cluster instead (``pip install 'prefcvae[ray]'``;
the workers need this code and the data at the same paths). Outputs in ``OUT/``:
``results.csv`` (one row per cell), ``tables.md`` / ``tables.csv`` (Tables 1-4: best of
seeds and mean +- std) and ``vr_vs_use_rate.png``.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from common.atomic import write_json
from common.errors import InputError

REPO = Path(__file__).resolve().parents[2]
DEFAULT_DATA = Path(os.environ.get("PREFCVAE_DATA", REPO.parent / "shared" / "data" / "nuscenes_pred"))

USE_RATES = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.5, 1.0)
WEIGHTS = (8.0, 16.0, 32.0)
LATENT_SIZES = (2, 8, 16, 32)
SEEDS = (0, 1, 2)
# study -> axis defaults (paper Sec. Hyperparameter Analysis)
STUDIES = {
    "use_rate": {"use_rate": USE_RATES, "weight": (16.0,), "nz": (2,)},
    "weight": {"use_rate": (0.05, 0.1, 0.15, 0.2, 0.25), "weight": (8.0, 32.0), "nz": (2,)},
    "nz": {"use_rate": (0.25,), "weight": (16.0, 32.0), "nz": (8, 16, 32)},
}
TRAIN_VAL_WINDOWS = 64  # the training's own per-epoch validation; the real one is the evaluation

# metric -> which seed is "best" (paper: tables show the best result of the three seeds)
LOWER_IS_BETTER = {"minADE_5", "minFDE_5", "vr_agent", "vr_minibatch", "vr_scene", "mode_dev"}
HIGHER_IS_BETTER = {"jsd", "loglik_mode", "vel_range", "monotonic"}


@dataclass(frozen=True)
class Cell:
    """One trained-and-evaluated configuration."""

    use_rate: float
    weight: float
    nz: int
    seed: int
    preset: str = "small"
    epochs: int | None = None
    max_windows: int | None = None
    eval_windows: int | None = None

    @property
    def name(self) -> str:
        return f"nu{self.use_rate:g}-lam{self.weight:g}-nz{self.nz}-seed{self.seed}"


# ------------------------------------------------------------------------------- the grid


def grid(studies, use_rates=None, weights=None, nz=None, seeds=None, **sizing) -> list[Cell]:
    """The cells of the picked studies, with any given axis replacing the study's values (deduplicated)."""
    cells: dict[str, Cell] = {}
    for study in studies:
        axes = STUDIES[study]
        for u, w, z, s in itertools.product(use_rates or axes["use_rate"], weights or axes["weight"],
                                            nz or axes["nz"], seeds or SEEDS):
            c = Cell(float(u), float(w), int(z), int(s), **sizing)
            cells.setdefault(c.name, c)
    return list(cells.values())


def in_study(cell: Cell, study: str, args) -> bool:
    """Whether a cell belongs to a study's grid (with the axes the command line replaced)."""
    axes = STUDIES[study]
    return (cell.use_rate in (args.use_rates or axes["use_rate"]) and cell.weight in (args.weights or axes["weight"])
            and cell.nz in (args.nz or axes["nz"]))


# ------------------------------------------------------------------------------- one cell


def _spec(cell: Cell, data: str, split: str) -> dict:
    return {**asdict(cell), "data": str(Path(data).resolve()), "split": split}


def _run_logged(cmd: list[str], log: Path, threads: int) -> None:
    """Run a command with its output in ``log``; InputError naming the log when it fails."""
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "PYTHONPATH": str(REPO)}
    with open(log, "w") as fh:
        rc = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=REPO).returncode
    if rc != 0:
        tail = log.read_text().strip().splitlines()[-1:] or [""]
        raise InputError(f"{log}: exit {rc}: {tail[0][:200]}")


def run_cell(cell: Cell, folder: str, data: str, split: str, threads: int = 1) -> dict:
    """Train (or resume) and evaluate one cell in ``folder``; returns its report."""
    folder = Path(folder)
    run = folder / "run"
    folder.mkdir(parents=True, exist_ok=True)
    train = [sys.executable, "-m", "predictor.cli.train", "--data", str(data), "--out", str(run),
             "--preset", cell.preset, "--use-rate", str(cell.use_rate), "--pref-weight", str(cell.weight),
             "--nz", str(cell.nz), "--seed", str(cell.seed), "--threads", str(threads),
             "--val-windows", str(TRAIN_VAL_WINDOWS)]
    if cell.epochs:
        train += ["--epochs", str(cell.epochs)]
    if cell.max_windows:
        train += ["--max-windows", str(cell.max_windows)]
    if any((run / "ckpt").glob("epoch_*.pt")):
        train.append("--resume")
    _run_logged(train, folder / "train.log", threads)
    last = sorted((run / "ckpt").glob("epoch_*.pt"))
    if not last:
        raise InputError(f"{run}: training wrote no checkpoint")
    report = folder / "report.tmp.json"
    evaluate = [sys.executable, "-m", "benchmarks.cli", "evaluate", "--checkpoint", str(last[-1]),
                "--data", str(data), "--split", split, "--out", str(report), "--quiet"]
    if cell.eval_windows:
        evaluate += ["--max-windows", str(cell.eval_windows)]
    _run_logged(evaluate, folder / "eval.log", threads)
    out = json.loads(report.read_text())
    report.unlink()
    return out


def _check_spec(folder: Path, spec: dict) -> None:
    """A cell folder may only be reused for the same spec (else finished work would be mixed up)."""
    path = folder / "cell.json"
    if path.is_file():
        old = json.loads(path.read_text())
        if old != spec:
            diff = sorted(k for k in spec if old.get(k) != spec[k])
            raise InputError(f"{path}: made with other settings ({', '.join(diff)}); use another --out")
    else:
        write_json(path, spec, indent=2)


# ------------------------------------------------------------------------------- running


def _ray_runner(address: str, threads: int):
    """A function that runs a cell on the Ray cluster at ``address`` (Ray imported only here)."""
    try:
        import ray
    except ImportError:
        raise InputError("--ray-address: Ray is not installed (pip install 'prefcvae[ray]')") from None
    ray.init(address=address, ignore_reinit_error=True)
    remote = ray.remote(num_cpus=threads)(run_cell)
    return lambda *a: ray.get(remote.remote(*a))


def run_cells(cells: list[Cell], out: Path, data: str, split: str, workers: int = 1,
              ray_address: str | None = None) -> tuple[dict[str, dict], dict[str, str]]:
    """Run every unfinished cell (in parallel); returns (reports by cell name, errors by cell name)."""
    reports, todo = {}, []
    for c in cells:
        folder = out / "cells" / c.name
        folder.mkdir(parents=True, exist_ok=True)
        _check_spec(folder, _spec(c, data, split))
        if (folder / "report.json").is_file():
            reports[c.name] = json.loads((folder / "report.json").read_text())
        else:
            todo.append(c)
    threads = max(1, (os.cpu_count() or 1) // max(1, workers))
    runner = _ray_runner(ray_address, threads) if ray_address else run_cell
    errors: dict[str, str] = {}
    if todo:
        print(f"controllability: {len(reports)} cells done, {len(todo)} to run ({workers} at a time)", file=sys.stderr)
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:  # each cell is its own subprocesses
        futures = {pool.submit(runner, c, str(out / "cells" / c.name), str(data), split, threads): c for c in todo}
        for fut in tqdm(as_completed(futures), total=len(futures), desc="cells", unit="cell", disable=not todo):
            c = futures[fut]
            try:
                reports[c.name] = fut.result()
                write_json(out / "cells" / c.name / "report.json", reports[c.name], indent=2)
            except Exception as exc:  # noqa: BLE001 - one failed cell must not stop the grid
                errors[c.name] = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                tqdm.write(f"cell {c.name} failed: {exc}")
    return reports, errors


# ------------------------------------------------------------------------------- tables

SCALARS = ("minADE_5", "minFDE_5", "vel_min", "vel_max", "monotonic", "vr_agent", "vr_minibatch", "vr_scene",
           "jsd", "loglik_mode", "mode_dev", "n_scenes", "n_windows", "n_agents")
TABLES = {  # name -> (study, title, metrics)
    "table1": ("use_rate", "Accuracy and semantic diversity vs use rate (paper Table 1)",
               ("minADE_5", "minFDE_5", "vel_min", "vel_max", "monotonic")),
    "table2": ("use_rate", "Posterior encoding vs use rate (paper Table 2)", ("jsd", "loglik_mode", "mode_dev")),
    "table3": ("weight", "Violation rates (%) vs weight at small use rates (paper Table 3)",
               ("vr_scene", "vr_minibatch", "vr_agent")),
    "table4": ("nz", "Accuracy, violation rate and diversity vs latent size (paper Table 4)",
               ("vr_scene", "vr_minibatch", "vr_agent", "vel_min", "vel_max", "minADE_5", "minFDE_5")),
}
LABELS = {"minADE_5": "minADE_5 (m)", "minFDE_5": "minFDE_5 (m)", "vel_min": "vel. min (m/s)",
          "vel_max": "vel. max (m/s)", "monotonic": "monotonic", "jsd": "avg. JSD", "loglik_mode": "log L_mode",
          "mode_dev": "avg. mode dev.", "vr_scene": "SW VR (%)", "vr_minibatch": "MBW VR (%)",
          "vr_agent": "AW VR (%)"}


def _key(c: Cell) -> tuple:
    return (c.use_rate, c.weight, c.nz)


def aggregate(cells: list[Cell], reports: dict[str, dict]) -> dict[tuple, dict]:
    """Per (nu, lambda, nz): every metric's best-of-seeds, mean and std (population) over finished seeds."""
    groups: dict[tuple, list[dict]] = {}
    for c in cells:
        if c.name in reports:
            groups.setdefault(_key(c), []).append(reports[c.name])
    out = {}
    for key, reps in groups.items():
        row: dict = {"n_seeds": len(reps)}
        for m in SCALARS:
            v = np.array([np.nan if r.get(m) is None else float(r[m]) for r in reps])  # None: not computable
            if np.isnan(v).all():
                row[m] = {"best": np.nan, "mean": np.nan, "std": np.nan}
                continue
            best = np.nanmax(v) if m in HIGHER_IS_BETTER else np.nanmin(v) if m in LOWER_IS_BETTER else np.nanmean(v)
            row[m] = {"best": float(best), "mean": float(np.nanmean(v)), "std": float(np.nanstd(v))}
        widest = max(reps, key=lambda r: r["vel_max"] - r["vel_min"])  # best diversity: the widest range
        row["vel_min"]["best"], row["vel_max"]["best"] = widest["vel_min"], widest["vel_max"]
        out[key] = row
    return out


def _fmt(metric: str, stat: dict, n: int) -> str:
    """'best (mean ± std)' in the paper's units: VR in percent, monotonic as Yes/No (k/n seeds)."""
    if metric == "monotonic":
        return f"{'Yes' if stat['best'] else 'No'} ({round(stat['mean'] * n)}/{n})"
    scale, digits = (100.0, 2) if metric.startswith("vr_") else (1.0, 4 if metric in ("jsd", "mode_dev") else 2)
    b, m, s = (scale * stat[k] for k in ("best", "mean", "std"))
    return f"{b:.{digits}f}" if n == 1 else f"{b:.{digits}f} ({m:.{digits}f} ± {s:.{digits}f})"


def _column_label(key: tuple, study: str) -> str:
    nu, lam, nz = key
    if study == "use_rate":
        return f"ν={nu:g}" + (" (base)" if nu == 0 else "")
    return f"nz={nz}, λ={lam:g}" if study == "nz" else f"λ={lam:g}"


def markdown_tables(agg: dict[tuple, dict], members: dict[str, set], header: str) -> str:
    """Tables 1-4 as Markdown (rows = metrics, columns = configs; Table 3: rows = use rates)."""
    lines = [f"# Controllability study\n\n{header}\n\nCells: best of seeds (mean ± std over seeds).\n"]
    for name, (study, title, metrics) in TABLES.items():
        keys = sorted(k for k in agg if k in members[study])
        lines.append(f"## {name}: {title}\n")
        if not keys:
            lines.append("_no finished cells for this study_\n")
            continue
        if study == "weight":
            lams = sorted({k[1] for k in keys})
            cols = [f"{LABELS[m]} λ={lam:g}" for m in metrics for lam in lams]
            lines += ["| use rate | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
            for nu in sorted({k[0] for k in keys}):
                cells = []
                for m in metrics:
                    for lam in lams:
                        k = next((k for k in keys if k[0] == nu and k[1] == lam), None)
                        cells.append(_fmt(m, agg[k][m], agg[k]["n_seeds"]) if k else "")
                lines.append(f"| {nu:g} | " + " | ".join(cells) + " |")
        else:
            lines += ["| | " + " | ".join(_column_label(k, study) for k in keys) + " |", "|---" * (len(keys) + 1) + "|"]
            for m in metrics:
                lines.append(f"| {LABELS[m]} | " + " | ".join(_fmt(m, agg[k][m], agg[k]["n_seeds"]) for k in keys) + " |")
            if study != "nz":
                lines.append("\n(λ = " + ", ".join(sorted({f"{k[1]:g}" for k in keys})) + "; nz = "
                             + ", ".join(sorted({str(k[2]) for k in keys})) + ")")
        lines.append("")
    return "\n".join(lines)


def _write_csv(path: Path, rows: list[dict]) -> None:
    """CSV with the union of the rows' keys as header, written atomically."""
    fields = list(dict.fromkeys(k for r in rows for k in r))
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)


def write_outputs(out: Path, cells: list[Cell], reports: dict[str, dict], members: dict[str, set], header: str):
    """results.csv, tables.csv, tables.md and the figure; returns the written paths."""
    results = [{**asdict(c), **{m: reports[c.name][m] for m in SCALARS}} for c in cells if c.name in reports]
    _write_csv(out / "results.csv", results)
    agg = aggregate(cells, reports)
    long_rows = []
    for name, (study, _, metrics) in TABLES.items():
        for k in sorted(k for k in agg if k in members[study]):
            for m in metrics:
                long_rows.append({"table": name, "use_rate": k[0], "weight": k[1], "nz": k[2],
                                  "n_seeds": agg[k]["n_seeds"], "metric": m, **agg[k][m]})
    _write_csv(out / "tables.csv", long_rows)
    md = out / "tables.md"
    tmp = md.with_name("tables.md.tmp")
    tmp.write_text(markdown_tables(agg, members, header) + "\n")
    os.replace(tmp, md)
    paths = [out / "results.csv", out / "tables.csv", md]
    fig = plot_vr_vs_use_rate(cells, reports, members["use_rate"], out / "vr_vs_use_rate.png")
    return paths + ([fig] if fig else [])


def plot_vr_vs_use_rate(cells: list[Cell], reports: dict[str, dict], member_keys: set, path: Path):
    """Violation rates and accuracy vs use rate (solid: mean ± std over seeds, dashed: best); None if empty."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    agg = {k: v for k, v in aggregate(cells, reports).items() if k in member_keys}
    if not agg:
        return None
    fig, (ax_vr, ax_acc) = plt.subplots(1, 2, figsize=(11, 4))
    groups = sorted({k[1:] for k in agg})
    for gi, (lam, nz) in enumerate(groups):
        keys = sorted(k for k in agg if k[1:] == (lam, nz))
        nu = np.array([k[0] for k in keys])
        tag = f" (λ={lam:g}, nz={nz})" if len(groups) > 1 else ""
        for ax, metrics, scale in ((ax_vr, ("vr_scene", "vr_minibatch", "vr_agent"), 100.0),
                                   (ax_acc, ("minADE_5", "minFDE_5"), 1.0)):
            for mi, m in enumerate(metrics):
                color = plt.cm.tab10((mi + 3 * gi) % 10)
                mean = scale * np.array([agg[k][m]["mean"] for k in keys])
                std = scale * np.array([agg[k][m]["std"] for k in keys])
                best = scale * np.array([agg[k][m]["best"] for k in keys])
                ax.plot(nu, mean, color=color, marker="o", label=LABELS[m].split(" (")[0] + tag)
                ax.fill_between(nu, mean - std, mean + std, color=color, alpha=0.2)
                ax.plot(nu, best, color=color, ls="--")
    ax_vr.set(xlabel="use rate ν", ylabel="violation rate (%)", title="violation rate (solid: mean, dashed: best)")
    ax_acc.set(xlabel="use rate ν", ylabel="error (m)", title="accuracy (solid: mean, dashed: best)")
    for ax in (ax_vr, ax_acc):
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)
    return path


# ------------------------------------------------------------------------------- CLI


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of the controllability study."""
    p.add_argument("--study", nargs="+", choices=[*STUDIES, "all"], default=["all"],
                   help="paper grids to run: use_rate (Tables 1, 2, figure), weight (Table 3), nz (Table 4)")
    p.add_argument("--use-rates", nargs="+", type=float, help=f"replace the use-rate axis (paper: {USE_RATES})")
    p.add_argument("--weights", nargs="+", type=float, help=f"replace the weight axis (paper: {WEIGHTS})")
    p.add_argument("--nz", nargs="+", type=int, help=f"replace the latent-size axis (paper: {LATENT_SIZES})")
    p.add_argument("--seeds", nargs="+", type=int, help=f"seeds (paper: {SEEDS})")
    p.add_argument("--preset", default="small", choices=["small", "mlp", "paper"], help="model preset (default small)")
    p.add_argument("--epochs", type=int, help="training epochs per cell (default: the preset's)")
    p.add_argument("--max-windows", type=int, help="train each cell on the first N training windows")
    p.add_argument("--eval-windows", type=int, help="evaluate on at most N windows spread over the split")
    p.add_argument("--data", default=str(DEFAULT_DATA), help=f"data root (default {DEFAULT_DATA})")
    p.add_argument("--split", default="val", help="evaluation split (default val)")
    p.add_argument("--out", default="runs/hyperparameters",
                   help="output folder (default runs/hyperparameters; cells are kept here)")
    p.add_argument("--workers", type=int, default=1, help="cells run in parallel (local processes)")
    p.add_argument("--ray-address", help="run the cells on this Ray cluster (e.g. auto, ray://host:10001)")


def run(args) -> int:
    """Run the grid (skipping finished cells), then write the tables and the figure."""
    studies = list(STUDIES) if "all" in args.study else list(dict.fromkeys(args.study))
    for flag, values in (("--use-rates", args.use_rates), ("--weights", args.weights)):
        if values and not all(v >= 0 for v in values):
            raise InputError(f"{flag}: values must be >= 0")
    if args.use_rates and not all(v <= 1 for v in args.use_rates):
        raise InputError("--use-rates: a use rate is a probability in [0, 1]")
    if args.workers < 1:
        raise InputError("--workers must be >= 1")
    if not (Path(args.data) / "label" / args.split).is_dir():
        raise InputError(f"--data {args.data}: no label/{args.split} folder")
    sizing = {"preset": args.preset, "epochs": args.epochs, "max_windows": args.max_windows,
              "eval_windows": args.eval_windows}
    cells = grid(studies, args.use_rates, args.weights, args.nz, args.seeds, **sizing)
    out = Path(args.out)
    t0 = time.time()
    reports, errors = run_cells(cells, out, args.data, args.split, args.workers, args.ray_address)
    members = {s: ({_key(c) for c in cells if in_study(c, s, args)} if s in studies else set()) for s in STUDIES}
    header = (f"Preset `{args.preset}`, epochs {args.epochs or 'preset default'}, training windows "
              f"{args.max_windows or 'all'}, evaluated on split `{args.split}` "
              f"({args.eval_windows or 'all'} windows) of `{args.data}`.")
    paths = write_outputs(out, cells, reports, members, header)
    print(f"controllability: {len(reports)}/{len(cells)} cells finished in {time.time() - t0:.0f} s; wrote "
          + ", ".join(str(p) for p in paths))
    for name, msg in errors.items():
        print(f"controllability: cell {name} failed: {msg}", file=sys.stderr)
    return 1 if errors else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.study.hyperparameters", description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except InputError as exc:
        print(f"controllability: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
