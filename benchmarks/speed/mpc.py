"""MPC solve times: ``python -m benchmarks.speed mpc [--json FILE] [--tables recorded,scenes]``.

Two tables, each with its baselines measured in the same run:

* **recorded** (the one that counts): the closed loop's own planning problems
  (:mod:`benchmarks.speed.mpc_problems`, recorded first when ``--problems`` is missing), every
  episode replayed in order through one planner so that its warm starts are its own, the
  whole ``plan()`` call timed (wall ms, Python included). Rows per planner variant, K and
  scenario group (default, hard, all): median, p95, cold start (the first plan of each
  episode), the fallback rate by cause, the rates of ``soft`` plans and stops, the SQP iterations
  per plan (mean, p95: the same on every machine) and the calls' CPU time (median, p95: the process's,
  which a loaded machine inflates less than wall time). Variants: the planner
  as configured by default, the same uncompiled (``jit=False``), the same with CasADi's exact
  Lagrangian Hessian instead of the Gauss-Newton one (``hessian="exact"``, in sqpmethod with HPIPM), the
  defaults of earlier planner revisions and other options (``--variants``: which of them), and with
  ``--baseline-rev REV[,REV2]`` the planner of each git revision (``today's planner``: a temporary
  worktree, run in a subprocess). The naive Opti formulation is timed on
  ``--naive-problems`` of the recorded K = 5 problems (its obstacles padded to M = 8).
* **scenes**: seeded random highway scenes (3 lanes, cars ahead and behind at 15-30 m/s,
  K samples spread in speed and some drifting sideways; in the ego's lane no car so close
  ahead or fast behind that a collision is unavoidable without a lane change), each driven
  for ``--steps`` consecutive plans (the first cold), per solver and M obstacles x K
  samples; one lane, so that a row is one NLP solve, unless ``--lane-change``. The
  baseline is a straightforward Opti formulation solved with IPOPT: no expand, no warm
  start, one constraint per (sample, disc, step).

Scene rows: solver, M, K, H, median_ms, p95_ms (wall, every plan), cold_median_ms (the first
plan of each scene), cpu_median_ms, cpu_p95_ms (process time: on a shared machine wall
time is inflated by the load), baseline_median_ms, baseline_cpu_median_ms, speedup,
cpu_speedup, failures (plans that fell back), plans.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import casadi as ca
import numpy as np
from tqdm import tqdm

import sim
from benchmarks.speed import mpc_problems
from common.errors import InputError
from planner import EgoState, MPCPlanner, Obstacles, PlannerConfig, Reference
from planner.obstacles import ego_discs, ellipse_axes, resample
from planner.testing import straight_road

LANE_W = 4.0
STEPS_PER_SCENE = 50


def add_arguments(p: argparse.ArgumentParser) -> None:
    """CLI options of the MPC speed benchmark."""
    p.add_argument("--tables", default="recorded,scenes",
                   help="which tables: recorded, scenes (the random scenes; comma-separated)")
    p.add_argument("--problems", type=Path, default=mpc_problems.DEFAULT_PATH,
                   help="the recorded problem set (recorded with the defaults of benchmarks.speed.mpc_problems when missing)")
    p.add_argument("--baseline-rev", default=None,
                   help="git revision(s), comma-separated, whose planner is timed on the recorded set too "
                        "(today's planner)")
    p.add_argument("--variants", default="all",
                   help="recorded table: the planner variants to time, comma-separated (planner, hpipm, ...; "
                        "see RECORDED_VARIANTS), or all")
    p.add_argument("--naive-problems", type=int, default=20, help="recorded K = 5 problems for the naive baseline")
    p.add_argument("--repeats", type=int, default=6, help="scenes per (solver, M, K) cell")
    p.add_argument("--solvers", default="sqp,ipopt,fatrop", help="comma-separated solvers to time")
    p.add_argument("--ms", default="4,8", help="obstacle counts M")
    p.add_argument("--ks", default="1,5,9", help="samples per obstacle K")
    p.add_argument("--baseline-repeats", type=int, default=3, help="scenes for the naive baseline per cell")
    p.add_argument("--baseline-cells", default="all",
                   help="MxK cells that also time the (slow) baseline, e.g. '4x1,8x5'; 'all' = every cell")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=STEPS_PER_SCENE, help="consecutive plans per scene")
    p.add_argument("--lane-change", action="store_true",
                   help="plan for the adjacent lanes too, as in the closed loop (a row is then several NLPs)")
    p.add_argument("--uncompiled", action="store_true",
                   help="scenes table: the uncompiled NLP functions (PlannerConfig.jit=False)")


def random_scene(rng: np.random.Generator, m: int, k: int):
    """Ego state, Reference and a function t -> Obstacles (K samples, 12 steps at 2 Hz)."""
    lanes = straight_road(3, LANE_W, 900.0)
    ego_lane = int(rng.integers(0, 3))
    ego = np.array([0.0, LANE_W * ego_lane, 0.0, rng.uniform(20.0, 28.0)])
    cars = []
    while len(cars) < m:
        lane, x, v = int(rng.integers(0, 3)), rng.uniform(-40.0, 110.0), rng.uniform(15.0, 30.0)
        if any(c[0] == lane and abs(c[1] - x) < 12.0 for c in cars):
            continue
        # realistic in the ego's lane: a car ahead at least ~1.5 s away, a car behind not closing in on the ego
        # (even its fastest sample), so that a collision is avoidable without a lane change
        if lane == ego_lane and (-15.0 < x < max(15.0, 1.5 * ego[3]) or x < 0 and v > 0.85 * ego[3]):
            continue
        cars.append((lane, x, v, rng.uniform(-1.0, 1.0)))
    spread = np.linspace(-1.0, 1.0, k) if k > 1 else np.zeros(1)

    def obstacles(t0: float) -> Obstacles:
        t = t0 + 0.5 * np.arange(1, 13)
        centers = np.zeros((m, k, 12, 2))
        for i, (lane, x, v, drift) in enumerate(cars):
            for j, f in enumerate(spread):
                centers[i, j, :, 0] = x + v * (1.0 + 0.15 * f) * t
                lat = np.clip(drift * f * 1.0 * t, -LANE_W, LANE_W)  # some samples change lane
                centers[i, j, :, 1] = LANE_W * lane + lat
        return Obstacles(centers, np.tile([5.0, 2.0], (m, 1)), None, 0.5)

    ref = Reference(lanes, np.full(3, LANE_W), ego_lane, 27.0, 30.0, np.ones(3, np.int8))
    return ego, ref, obstacles


def naive_baseline(m: int, k: int, cfg: PlannerConfig):
    """A straightforward Opti problem (no expand, no warm start); returns
    solve(ego, lateral y to hold, speed, obstacles) -> (wall, CPU) ms."""
    n, dt = cfg.horizon, cfg.dt
    opti = ca.Opti()
    X, U, S = opti.variable(4, n + 1), opti.variable(2, n), opti.variable(n)
    x0, yref, vref = opti.parameter(4), opti.parameter(), opti.parameter()
    ob = [opti.parameter(2, n) for _ in range(m * k)]
    offsets, radius = ego_discs(cfg.ego_length, cfg.ego_width, cfg.ego_discs)
    a_ax, b_ax = ellipse_axes(np.array([[5.0, 2.0]]), radius, cfg.margin)[0]
    opti.subject_to(X[:, 0] == x0)
    cost = 0
    for i in range(n):
        beta = ca.atan(0.5 * ca.tan(U[1, i]))
        xd = ca.vertcat(X[3, i] * ca.cos(X[2, i] + beta), X[3, i] * ca.sin(X[2, i] + beta),
                        X[3, i] * ca.sin(beta) / (0.5 * cfg.wheelbase), U[0, i])
        opti.subject_to(X[:, i + 1] == X[:, i] + dt * xd)
        cost += (cfg.w_lateral * (X[1, i + 1] - yref) ** 2 + cfg.w_speed * (X[3, i + 1] - vref) ** 2
                 + cfg.w_accel * U[0, i] ** 2 + cfg.w_steer * U[1, i] ** 2 + cfg.w_slack_sq * S[i] ** 2)
        if i > 0:
            cost += cfg.w_jerk * ((U[0, i] - U[0, i - 1]) / dt) ** 2
        for o in ob:
            for off in offsets:
                px = X[0, i + 1] + off * ca.cos(X[2, i + 1]) - o[0, i]
                py = X[1, i + 1] + off * ca.sin(X[2, i + 1]) - o[1, i]
                opti.subject_to((px / a_ax) ** 2 + (py / b_ax) ** 2 - 1 + S[i] >= 0)
    opti.subject_to(opti.bounded(cfg.accel_bounds[0], U[0, :], cfg.accel_bounds[1]))
    opti.subject_to(opti.bounded(-cfg.steer_bound, U[1, :], cfg.steer_bound))
    opti.subject_to(opti.bounded(0, X[3, 1:], 30.0))
    opti.subject_to(S >= 0)
    opti.minimize(cost)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "max_iter": 200})

    def solve(ego: np.ndarray, lateral: float, speed: float, obs: Obstacles) -> tuple[float, float]:
        grid = resample(obs.centers, obs.dt, dt, n)  # [M, K, N, 2]
        opti.set_value(x0, ego)
        opti.set_value(yref, lateral)
        opti.set_value(vref, speed)
        for j, o in enumerate(ob):
            opti.set_value(o, grid[j // k, j % k].T)
        t, c = time.perf_counter(), time.process_time()
        try:
            opti.solve()
        except RuntimeError:
            pass  # a failed solve still counts its time
        return 1e3 * (time.perf_counter() - t), 1e3 * (time.process_time() - c)

    return solve


def time_cell(solver: str, m: int, k: int, repeats: int, seed: int, steps: int = STEPS_PER_SCENE,
              lane_change: bool = False, jit: bool = True) -> tuple[list[float], list[float], int]:
    """Wall and CPU ms of every plan call (scene-major, `steps` per scene) and the number of fallbacks."""
    cfg = PlannerConfig(solver=solver, max_obstacles=m, samples=k, lane_change=lane_change, time_budget_ms=None,
                        jit=jit)
    planner = MPCPlanner(cfg)
    rng = np.random.default_rng(seed)
    wall, cpu, failures = [], [], 0
    for _ in range(repeats):
        ego, ref, obstacles = random_scene(rng, m, k)
        planner.reset()
        for step in range(steps):
            c0 = time.process_time()
            plan = planner.plan(EgoState(*ego), ref, obstacles(step * cfg.dt))
            cpu.append(1e3 * (time.process_time() - c0))
            wall.append(plan.solve_ms)
            failures += int(plan.fallback)
            ego = plan.states[1]
    return wall, cpu, failures


RECORDED_KEYS = ["variant", "K", "group", "plans", "median_ms", "p95_ms", "cold_median_ms", "fallback_rate",
                 "fallback_causes", "soft_rate", "iterations_mean", "iterations_p95", "cpu_median_ms", "cpu_p95_ms",
                 "baseline_median_ms"]


def replay_records(episodes: list[mpc_problems.Episode], **options) -> list[list]:
    """[scenario, mode, K, index, ms, status, fallback, SQP iterations, CPU ms] of every plan, each episode
    replayed in order (the iterations of all the call's solves and the process's CPU time of the call:
    :class:`benchmarks.speed.loop_effort.CountingPlanner`)."""
    from benchmarks.speed.loop_effort import CountingPlanner
    from planner import make_config

    planners: dict[int, CountingPlanner] = {}
    out = []
    for ep in tqdm(episodes, desc=f"recorded {options or 'defaults'}", leave=False):
        if ep.k not in planners:
            planners[ep.k] = CountingPlanner(MPCPlanner(make_config(samples=ep.k, **options)))
        counting = planners[ep.k]
        counting.calls = []
        for i, (plan, call) in enumerate(zip(mpc_problems.replay(counting, ep), counting.calls)):
            out.append([ep.scenario, ep.mode, ep.k, i, float(plan.solve_ms), plan.status, bool(plan.fallback),
                        call["iterations"], call["cpu_ms"]])
    return out


_REV_SCRIPT = """
import importlib.util, json, sys
spec = importlib.util.spec_from_file_location("recorded_problems", sys.argv[1])
mod = sys.modules["recorded_problems"] = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mod)
from planner import MPCPlanner, PlannerConfig
planners, out = {}, []
for ep in mod.load(sys.argv[2]):
    planners.setdefault(ep.k, MPCPlanner(PlannerConfig(samples=ep.k, time_budget_ms=None)))
    for i, plan in enumerate(mod.replay(planners[ep.k], ep)):
        out.append([ep.scenario, ep.mode, ep.k, i, float(plan.solve_ms), plan.status, bool(plan.fallback)])
json.dump(out, open(sys.argv[3], "w"))
"""


def revision_records(rev: str, problems: Path) -> list[list]:
    """The same records from the planner of git revision ``rev`` (a temporary worktree, a subprocess)."""
    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        tree, out = Path(tmp) / "tree", Path(tmp) / "records.json"
        try:
            subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", str(tree), rev], check=True,
                           capture_output=True, text=True)
        except (OSError, subprocess.CalledProcessError) as exc:
            raise InputError(f"--baseline-rev: cannot check out {rev!r} ({getattr(exc, 'stderr', exc)})".strip()) from None
        try:
            print(f"timing the planner of {rev} on {problems} ...", file=sys.stderr, flush=True)
            subprocess.run([sys.executable, "-c", _REV_SCRIPT, str(Path(mpc_problems.__file__).resolve()),
                            str(problems.resolve()), str(out)], check=True, cwd=tree,
                           env={**os.environ, "PYTHONPATH": str(tree)})
            return json.loads(out.read_text())
        finally:
            subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(tree)], capture_output=True)


def summarize_records(variant: str, records: list[list], naive_ms: dict[int, float]) -> list[dict]:
    """Rows per K and scenario group (default, hard, all) of one variant's plan records."""
    groups: dict[tuple[int, str], list[list]] = defaultdict(list)
    for r in records:
        for group in ("hard" if r[0] in sim.HARD_SCENARIOS else "default", "all"):
            groups[r[2], group].append(r)
    rows = []
    for (k, group), rs in sorted(groups.items(), key=lambda kv: (kv[0][0], ("default", "hard", "all").index(kv[0][1]))):
        ms = [r[4] for r in rs]
        n = len(rs)
        causes: dict[str, int] = defaultdict(int)
        for r in rs:
            if r[6]:
                causes[r[5]] += 1
        rows.append({"table": "recorded", "variant": variant, "K": k, "group": group, "plans": n,
                     "median_ms": round(float(np.median(ms)), 2), "p95_ms": round(float(np.percentile(ms, 95)), 2),
                     "cold_median_ms": round(float(np.median([r[4] for r in rs if r[3] == 0])), 2),
                     "fallback_rate": round(sum(r[6] for r in rs) / n, 4),
                     "fallback_causes": {c: round(v / n, 4) for c, v in sorted(causes.items())},
                     "soft_rate": round(sum(r[5] == "soft" for r in rs) / n, 4),
                     "stop_rate": round(sum(r[5] == "stop" for r in rs) / n, 4),
                     **_effort(rs),
                     "baseline_median_ms": naive_ms.get(k) if group == "all" else None})
    return rows


def _effort(records: list[list]) -> dict:
    """The SQP iterations per plan (mean, p95) and the CPU ms (median, p95), where the records count them (not a
    --baseline-rev's)."""
    if any(len(r) < 9 for r in records):
        return {}
    its, cpu = [r[7] for r in records], [r[8] for r in records]
    return {"iterations_mean": round(float(np.mean(its)), 2), "iterations_p95": float(np.percentile(its, 95)),
            "cpu_median_ms": round(float(np.median(cpu)), 2), "cpu_p95_ms": round(float(np.percentile(cpu, 95)), 2)}


def naive_on_recorded(episodes: list[mpc_problems.Episode], n: int, m: int = 8, k: int = 5) -> float:
    """Median wall ms of the naive Opti baseline on ``n`` recorded K = ``k`` problems (obstacles padded to M = ``m``
    far away; it holds the current lateral position: a timing baseline, not a planner)."""
    problems = [pr for ep in episodes if ep.k == k for pr in ep.problems]
    if not problems or n < 1:
        return float("nan")
    solve = naive_baseline(m, k, PlannerConfig())
    times = []
    for pr in problems[:: max(len(problems) // n, 1)][:n]:
        ego, obs = pr.ego.as_array(), pr.obstacles
        c = np.asarray(obs.centers, float)[:m]
        pad = np.broadcast_to(ego[:2] + 1e3, (m - len(c), k, c.shape[2] if len(c) else 12, 2))
        c = np.concatenate([c, pad]) if len(c) else pad.copy()
        times.append(solve(ego, ego[1], pr.reference.desired_speed, Obstacles(c, np.tile([5.0, 2.0], (m, 1)), None,
                                                                              obs.dt))[0])
    return round(float(np.median(times)), 2)


# the recorded table's planner variants (--variants): the defaults, the defaults with one of their options
# switched off or set otherwise (the comparisons of docs/design-notes.md), and options not on by default
RECORDED_VARIANTS = {
    "planner": ("planner", {}),
    "uncompiled": ("planner, uncompiled", {"jit": False}),
    "exact-hessian": ("planner, exact Hessian", {"hessian": "exact", "qpsol": "hpipm"}),
    "standing-hits": ("planner, standing hits kept", {"ignore_standing_hits": False}),
    "retry1": ("planner, one retry iteration", {"sqp_retry_iter": 1}),
    "rescue4": ("planner, 4-iteration rescue", {"sqp_rescue_iter": 4}),
    "full-recheck": ("planner, lean recheck off", {"lean_recheck": False}),
    "no-early-stops": ("planner, no early stops", {"accept_early": False}),
    "road-slack-1e4": ("planner, corridor slack weight 1e4", {"w_road_slack_sq": None}),
    "slack-sq-300": ("planner, quadratic slack weight 300", {"w_slack_sq": 300.0}),
    "hpipm": ("planner, HPIPM in sqpmethod", {"qpsol": "hpipm"}),
    "no-blameless-stop": ("planner, no blameless stops", {"blameless_stop": False}),
}


def recorded_variants(spec: str) -> list[str]:
    """The names in ``--variants`` (comma-separated, or "all"); InputError naming an unknown one."""
    names = list(RECORDED_VARIANTS) if spec.strip() == "all" else [v.strip() for v in spec.split(",") if v.strip()]
    unknown = [v for v in names if v not in RECORDED_VARIANTS]
    if unknown or not names:
        raise InputError(f"--variants: unknown variant {unknown[0] if unknown else spec!r} "
                         f"(all, or some of {', '.join(RECORDED_VARIANTS)})")
    return names


def run_recorded(args: argparse.Namespace) -> list[dict]:
    """The recorded table: the variants asked for on the recorded problems, with the naive baseline."""
    variants = recorded_variants(args.variants)
    if not args.problems.is_file():
        print(f"{args.problems} not found: recording it (python -m benchmarks.speed.mpc_problems)", file=sys.stderr)
        mpc_problems.save(mpc_problems.record(), args.problems)
    episodes = mpc_problems.load(args.problems)
    naive = {5: naive_on_recorded(episodes, args.naive_problems)}
    rows = []
    for name in variants:
        label, options = RECORDED_VARIANTS[name]
        rows += summarize_records(label, replay_records(episodes, **options), naive)
    for rev in filter(None, (args.baseline_rev or "").split(",")):
        rows += summarize_records(f"planner of {rev}", revision_records(rev, args.problems), naive)
    print(markdown(rows, RECORDED_KEYS))
    return rows


def run(args: argparse.Namespace) -> list[dict]:
    """The tables asked for (``--tables``); print each as Markdown; return the rows."""
    tables = [t.strip() for t in args.tables.split(",") if t.strip()]
    bad = [t for t in tables if t not in ("recorded", "scenes")]
    if bad:
        raise InputError(f"--tables: unknown table {bad[0]!r} (recorded, scenes)")
    rows = run_recorded(args) if "recorded" in tables else []
    return rows + (run_scenes(args) if "scenes" in tables else [])


def run_scenes(args: argparse.Namespace) -> list[dict]:
    """Time every (solver, M, K) cell and its baseline; print a Markdown table; return the rows."""
    solvers = [s.strip() for s in args.solvers.split(",") if s.strip()]
    ms = [int(v) for v in args.ms.split(",")]
    ks = [int(v) for v in args.ks.split(",")]
    cells = [(m, k) for m in ms for k in ks]
    baseline: dict[tuple[int, int], tuple[float, float]] = {}  # (wall, CPU) median ms
    wanted = cells if args.baseline_cells == "all" else [
        tuple(int(v) for v in c.split("x")) for c in args.baseline_cells.split(",") if c.strip()]
    for m, k in tqdm(wanted, desc="naive baseline"):
        solve = naive_baseline(m, k, PlannerConfig())
        rng = np.random.default_rng(args.seed)
        times = []
        for _ in range(args.baseline_repeats):
            ego, ref, obstacles = random_scene(rng, m, k)
            times.append(solve(ego, LANE_W * ref.ego_lane, ref.desired_speed, obstacles(0.0)))
        baseline[m, k] = float(np.median([t[0] for t in times])), float(np.median([t[1] for t in times]))
    rows = []
    for solver in solvers:
        for m, k in tqdm(cells, desc=f"mpc {solver}"):
            wall, cpu, failures = time_cell(solver, m, k, args.repeats, args.seed, args.steps, args.lane_change,
                                            not args.uncompiled)
            med = float(np.median(wall))
            base = baseline.get((m, k))
            rows.append({"table": "scenes", "solver": solver, "M": m, "K": k, "H": PlannerConfig.horizon,
                         "median_ms": round(med, 2), "p95_ms": round(float(np.percentile(wall, 95)), 2),
                         "cold_median_ms": round(float(np.median(wall[::args.steps])), 2),
                         "cpu_median_ms": round(float(np.median(cpu)), 2),
                         "cpu_p95_ms": round(float(np.percentile(cpu, 95)), 2),
                         "baseline_median_ms": None if base is None else round(base[0], 2),
                         "baseline_cpu_median_ms": None if base is None else round(base[1], 2),
                         "speedup": None if base is None else round(base[0] / med, 2),
                         "cpu_speedup": None if base is None else round(base[1] / float(np.median(cpu)), 2),
                         "failures": failures, "plans": len(wall), "lane_change": args.lane_change})
    print(markdown(rows, SCENE_KEYS))
    return rows


SCENE_KEYS = ["solver", "M", "K", "H", "median_ms", "p95_ms", "cold_median_ms", "cpu_median_ms", "cpu_p95_ms",
               "baseline_median_ms", "baseline_cpu_median_ms", "speedup", "cpu_speedup", "failures", "plans"]


def markdown(rows: list[dict], keys: list[str]) -> str:
    """The rows as a Markdown table."""
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(str(r.get(key)) for key in keys) + " |" for r in rows]
    return "\n".join(lines)
