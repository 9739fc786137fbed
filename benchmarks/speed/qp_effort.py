"""HPIPM's effort on the loop's own QPs: ``python -m benchmarks.speed.qp_effort [--every N] [--out FILE]``.

sqpmethod does not say how its QPs went. This replays the recorded problem set
(:mod:`benchmarks.speed.mpc_problems`, every ``--every``-th episode, in order, so the warm starts are
the planner's own) and solves the QP of every real-time iteration (the warm-started solve's one
SQP step: the Gauss-Newton Hessian, the gradient and the constraints' linearisation at its
initial guess) once more on its own, with the planner's HPIPM options (``planner.nlp.HPIPM``), to read HPIPM's
interior-point iterations and whether it converged. The JSON summary, per K and in all: QPs,
iterations median / p90 / p99 and the share that stopped at HPIPM's iteration limit unconverged.
``--planner-option KEY=VALUE`` replays a variant of the planner.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import casadi as ca
import numpy as np
from tqdm import tqdm

from benchmarks.speed import mpc_problems
from common import atomic
from common.cli import command_line
from common.errors import InputError

DEFAULT_OUT = Path("runs") / "qp_effort.json"


class QPCounter:
    """Wraps a planner's solver runner: every real-time solve's QP is solved once more by HPIPM alone."""

    def __init__(self, planner) -> None:
        from planner.nlp import _qp_options

        self.planner, s = planner, planner.solvers
        self.hess, self.jac = s.cold.get_function("nlp_hess_l"), s.cold.get_function("nlp_jac_fg")
        self.lbg, self.ubg, self.warm = s.lbg, s.ubg, s.warm
        self.options, self.qp = _qp_options(planner.cfg, s.layout), None
        self.records: list[tuple[int, bool]] = []  # (iterations, converged) per QP
        solve_once = planner.nlp.solve_once

        def counted(solver, lane, x0, lam, p, lbx, ubx, *rest, **kw):
            if solver is self.warm:
                self.count(x0, p, lbx, ubx)
            return solve_once(solver, lane, x0, lam, p, lbx, ubx, *rest, **kw)
        planner.nlp.solve_once = counted

    def count(self, x: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray) -> None:
        h = self.hess(x, p, 1.0, np.zeros(len(self.lbg)))
        _, grad, g, a = self.jac(x, p)
        if self.qp is None:
            self.qp = ca.conic("qp_effort", "hpipm", {"h": h.sparsity(), "a": a.sparsity()}, self.options)
        g = np.asarray(g).ravel()
        self.qp(h=h, g=grad, a=a, lba=self.lbg - g, uba=self.ubg - g, lbx=lbx - x, ubx=ubx - x)
        stats = self.qp.stats()
        self.records.append((int(stats["iter_count"]), bool(stats["success"])))


def summarize(records: list[tuple[int, bool]], limit: int) -> dict:
    """QPs, iterations median / p90 / p99 and the share stopped at ``limit`` unconverged."""
    its = np.array([r[0] for r in records], dtype=float)
    stuck = sum(1 for it, ok in records if it >= limit and not ok)
    return {"qps": len(records), "iterations": {q: float(np.percentile(its, p)) for q, p in
                                                (("median", 50), ("p90", 90), ("p99", 99))},
            "at_limit_share": round(stuck / max(len(records), 1), 4)}


def main(argv: list[str] | None = None) -> int:
    from benchmarks.engine.runs import parse_planner_flags
    from planner import MPCPlanner, make_config
    from planner.nlp import HPIPM

    parser = argparse.ArgumentParser(prog="python -m benchmarks.speed.qp_effort", description=__doc__.splitlines()[0])
    parser.add_argument("--problems", type=Path, default=mpc_problems.DEFAULT_PATH,
                        help="the recorded problem set (python -m benchmarks.speed.mpc_problems; default: %(default)s)")
    parser.add_argument("--every", type=int, default=2, help="replay every n-th recorded episode (default 2)")
    parser.add_argument("--planner-option", action="append", default=[], metavar="KEY=VALUE",
                        help="a PlannerConfig field (repeatable)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="the JSON to write (default: %(default)s)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        if args.every < 1:
            raise InputError(f"--every: must be >= 1, got {args.every}")
        if not args.problems.is_file():
            raise InputError(f"--problems: {args.problems} not found (python -m benchmarks.speed.mpc_problems records it)")
        options = parse_planner_flags(args.planner_option)
        episodes = mpc_problems.load(args.problems)[::args.every]
        # HPIPM's QPs: sqpmethod's (qpsol 'riccati', the default, counts its own in SQP.stats()["qp_iter"])
        options = {"qpsol": "hpipm", **options}
        counters = {k: QPCounter(MPCPlanner(make_config(samples=k, **options))) for k in sorted({e.k for e in episodes})}
    except (InputError, ValueError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for ep in tqdm(episodes, desc="episodes", disable=args.no_progress):
        mpc_problems.replay(counters[ep.k].planner, ep)
    limit = HPIPM["iter_max"]
    everything = [r for c in counters.values() for r in c.records]
    summary = {"command": command_line("python -m benchmarks.speed.qp_effort", argv),
               "planner_options": options, "iteration_limit": limit, "all": summarize(everything, limit),
               "by_k": {str(k): summarize(c.records, limit) for k, c in counters.items()}}
    atomic.write_json(args.out, summary)
    a = summary["all"]
    print(f"{a['qps']} QPs: HPIPM iterations median {a['iterations']['median']:.0f}, p90 {a['iterations']['p90']:.0f}; "
          f"at the limit unconverged {100 * a['at_limit_share']:.1f} % -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
