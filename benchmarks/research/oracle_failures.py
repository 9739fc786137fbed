"""Why the oracle collided: rerun each at-fault ``oracle`` episode of a bench run and show its last plans.

    python -m benchmarks.research.oracle_failures results/calibration [--json out.json]

The oracle is given the simulator's own future, so what makes it collide is the planner. For every
at-fault oracle collision in ``DIR/episodes.jsonl`` the episode is rerun from the run's own spec
(:func:`benchmarks.engine.runs.specs` of its ``results.json`` config, on the seed the row used;
the closed loop is deterministic on one machine, and the rerun says whether the collision came
back) and the plans of its last ``WINDOW_S`` seconds are counted by status
(``ok`` or the fallback's cause: ``solver_failed``, ``slack_violation``, ``time_budget``, ...).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections import Counter
from pathlib import Path

from benchmarks.engine.episode import EpisodeSpec, drive, make_agent
from benchmarks.engine.mpc_agent import AgentCaches
from benchmarks.engine.runs import specs
from benchmarks.engine.store import read_jsonl
from common import atomic
from common.modes import Mode
from common.timegrid import SIM_DT

WINDOW_S = 1.5


def diagnose(row: dict, spec: EpisodeSpec, caches: AgentCaches) -> dict:
    """Rerun one episode row from its spec (on the seed it really used); the plan statuses of its last
    WINDOW_S s and whether it collided again."""
    spec = dataclasses.replace(spec, seed=row.get("seed_used", row["seed"]), record=None)
    agent = make_agent(spec, caches)
    plans: list[tuple[float, str]] = []

    def watch(step, obs, info, action, ag):
        if ag.plan_step == step:  # a new plan was made this step
            plans.append((step * SIM_DT, str(ag.plan.status)))

    log = drive(spec.scenario, spec.seed, spec.sim_options, agent, spec.max_steps, [watch])
    end = log.steps * SIM_DT
    last = Counter(status for t, status in plans if t >= end - WINDOW_S)
    return {"key": row["key"], "collision_kind": row.get("collision_kind"), "time_s": round(end, 1),
            "reproduced": bool(log.last.get("at_fault")), "last_plans": dict(last),
            "fallbacks_in_window": sum(n for s, n in last.items() if s != "ok")}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, help="a prefcvae bench output folder")
    p.add_argument("--json", type=Path, default=None, help="write the findings here")
    args = p.parse_args(argv)
    rows = [r for r in read_jsonl(args.run / "episodes.jsonl")
            if r.get("status") == "ok" and r["mode"] == Mode.ORACLE.value and r.get("at_fault")]
    config = json.loads((args.run / "results.json").read_text())["config"]
    by_key = {spec.key: spec for spec in specs(config, args.run)}  # what the run itself ran
    caches, found = AgentCaches(), []
    for row in rows:
        found.append(diagnose(row, by_key[row["key"]], caches))
        f = found[-1]
        print(f"{f['key']}: {f['collision_kind']} at {f['time_s']} s, reproduced {f['reproduced']}, "
              f"plans in the last {WINDOW_S:g} s {f['last_plans']}")
    with_fallback = sum(f["fallbacks_in_window"] > 0 for f in found)
    print(f"{len(found)} at-fault oracle collisions; {with_fallback} had a fallback plan in their last {WINDOW_S:g} s")
    if args.json:
        atomic.write_json(args.json, {"run": str(args.run), "window_s": WINDOW_S, "collisions": found,
                                      "with_fallback": with_fallback})
    return 0


if __name__ == "__main__":
    sys.exit(main())
