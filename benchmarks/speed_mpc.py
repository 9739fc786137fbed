"""MPC solve times: ``python -m benchmarks.speed mpc [--json FILE] [--repeats N]``.

For each solver and M obstacles x K samples (H = 20 steps of 0.2 s), seeded random
highway scenes (3 lanes, cars ahead and behind at 15-30 m/s, K samples spread in speed
and some drifting sideways; in the ego's lane no car so close ahead or fast behind that
a collision is unavoidable without a lane change) are each driven for ``--steps``
consecutive plans (default 50: one 10 s episode of ``prefcvae bench`` at its 5 Hz planning
rate; the first plan of a scene starts cold, the others warm-start from the previous one as
in the loop; one lane, so that a row is one NLP solve, unless ``--lane-change``). The
baseline, measured in the same run on the same scenes, is a straightforward Opti
formulation solved with IPOPT: no expand, no warm start, one constraint per (sample, disc,
step).

Rows: solver, M, K, H, median_ms, p95_ms (wall, every plan), cold_median_ms (the first
plan of each scene), cpu_median_ms, cpu_p95_ms (process time: on a shared machine wall
time is inflated by the load), baseline_median_ms, baseline_cpu_median_ms, speedup,
cpu_speedup, failures (plans that fell back), plans.
"""

from __future__ import annotations

import argparse
import time

import casadi as ca
import numpy as np
from tqdm import tqdm

from planner import EgoState, MPCPlanner, Obstacles, PlannerConfig, Reference
from planner.obstacles import ego_discs, ellipse_axes, resample
from planner.testing import straight_road

LANE_W = 4.0
STEPS_PER_SCENE = 50


def add_arguments(p: argparse.ArgumentParser) -> None:
    """CLI options of the MPC speed benchmark."""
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
    p.add_argument("--jit", action="store_true", help="compile the NLP with gcc (PlannerConfig.jit)")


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
    """A straightforward Opti problem (no expand, no warm start); returns solve(ego, ref, obs) -> (wall, CPU) ms."""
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

    def solve(ego: np.ndarray, ref: Reference, obs: Obstacles) -> tuple[float, float]:
        grid = resample(obs.centers, obs.dt, dt, n)  # [M, K, N, 2]
        opti.set_value(x0, ego)
        opti.set_value(yref, LANE_W * ref.ego_lane)
        opti.set_value(vref, ref.desired_speed)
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
              lane_change: bool = False, jit: bool = False) -> tuple[list[float], list[float], int]:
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


def run(args: argparse.Namespace) -> list[dict]:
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
            times.append(solve(ego, ref, obstacles(0.0)))
        baseline[m, k] = float(np.median([t[0] for t in times])), float(np.median([t[1] for t in times]))
    rows = []
    for solver in solvers:
        for m, k in tqdm(cells, desc=f"mpc {solver}"):
            wall, cpu, failures = time_cell(solver, m, k, args.repeats, args.seed, args.steps, args.lane_change,
                                            args.jit)
            med = float(np.median(wall))
            base = baseline.get((m, k))
            rows.append({"solver": solver, "M": m, "K": k, "H": PlannerConfig.horizon,
                         "median_ms": round(med, 2), "p95_ms": round(float(np.percentile(wall, 95)), 2),
                         "cold_median_ms": round(float(np.median(wall[::args.steps])), 2),
                         "cpu_median_ms": round(float(np.median(cpu)), 2),
                         "cpu_p95_ms": round(float(np.percentile(cpu, 95)), 2),
                         "baseline_median_ms": None if base is None else round(base[0], 2),
                         "baseline_cpu_median_ms": None if base is None else round(base[1], 2),
                         "speedup": None if base is None else round(base[0] / med, 2),
                         "cpu_speedup": None if base is None else round(base[1] / float(np.median(cpu)), 2),
                         "failures": failures, "plans": len(wall), "lane_change": args.lane_change})
    print(markdown(rows))
    return rows


def markdown(rows: list[dict]) -> str:
    """The rows as a Markdown table (for the README)."""
    keys = ["solver", "M", "K", "H", "median_ms", "p95_ms", "cold_median_ms", "cpu_median_ms", "cpu_p95_ms", "baseline_median_ms",
            "baseline_cpu_median_ms", "speedup", "cpu_speedup", "failures", "plans"]
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(str(r[key]) for key in keys) + " |" for r in rows]
    return "\n".join(lines)
