"""Run a protocol's event-branched study: pilot, qualification and sizing, then the main run in chunks.

Everything lives in ``OUT``:

* ``branches.jsonl``: the episode store (:mod:`benchmarks.engine.store`): every branch row and
  every task's own row, appended as each episode seed finishes; a resumed study skips the
  finished tasks (same key, same fingerprint) and runs again any task cut short (kill -9 loses
  at most the seeds in flight);
* ``plan.json``: what the pilot fixed, once, before the main run: the qualified scenarios (the
  protocol's rule on the pilot's branches), the branch count that the stopping rule implies and
  its looks; it is never rewritten, and a folder holding another protocol's plan is refused;
* ``results.json`` / ``results.md`` and the figures (:mod:`benchmarks.study.analysis`,
  :mod:`benchmarks.study.figures`), rewritten after a chunk as often as they cost at most a tenth
  of the run's time (:data:`REPORT_SHARE`), and when the run stops; ``--report-only`` rewrites
  them from the store at any time.

The pilot runs ``scenarios.pilot_episodes`` episode seeds of every candidate scenario (its own
seeds: its branches are not in the main analysis). The main run takes ``stopping.chunk_episodes``
seeds of every qualified scenario per chunk, and after each chunk checks the stopping rule
(:func:`benchmarks.study.analysis.stopping`).
"""

from __future__ import annotations

import gzip
import json
import math
import sys
import time
from pathlib import Path

from benchmarks.engine.branches import BranchTask
from benchmarks.engine.episode import episode_seed
from benchmarks.engine.runs import CHECKPOINT_DIR, branch_hash, task_solvers
from benchmarks.engine.store import open_store, read_jsonl, task_of
from benchmarks.engine.workers import run_all
from benchmarks.study import analysis, figures, sequential, study_report
from benchmarks.study.protocol import Protocol
from benchmarks.study.stats import paired_binary
from common import atomic
from common.errors import InputError


def tasks(proto: Protocol, phase: str, scenarios: list[str], episodes: range) -> list[BranchTask]:
    """The branch tasks of these episode indices of these scenarios (episode-major: pairs stay balanced);
    the pilot's drive only the arms its rule reads (``scenarios.pilot_arms``)."""
    d = proto.design
    base = d["pilot_seed"] if phase == "pilot" else d["seed"]

    def resolved(arm: dict) -> dict:
        out = {k: arm[k] for k in ("name", "mode", "k")}
        out["speed_factor"] = float(arm.get("speed_factor", 1.0))
        from common.modes import Mode

        out["checkpoint"] = (str(CHECKPOINT_DIR / arm.get("checkpoint", d["checkpoint"]))
                             if Mode(arm["mode"]).needs_model else None)
        return out

    pilot = set(proto.scenarios.get("pilot_arms") or proto.arm_names)
    arms = [resolved(a) for a in proto.arms if phase != "pilot" or a["name"] in pilot]
    ref = resolved({"name": "reference", **d["reference"]})
    return [BranchTask(scenario=s, episode=e, seed=episode_seed(base, f"{phase}:{s}", e), arms=arms, reference=ref,
                       lead_s=float(d["lead_s"]), horizon_s=float(d["horizon_s"]), prefix_s=float(d["prefix_s"]),
                       phase=phase)
            for e in episodes for s in scenarios]


def _branches(rows: list[dict], phase: str) -> list[dict]:
    return [r for r in rows if r.get("kind") == "branch" and r.get("phase", "main") == phase]


def make_plan(proto: Protocol, pilot_rows: list[dict]) -> dict:
    """Qualify the candidates on the pilot's branches and size the main run from them (see the protocol)."""
    sc, stop = proto.scenarios, proto.stopping
    rows = _branches(pilot_rows, "pilot")
    per = {}
    for s in sc["candidates"]:
        rates = {}
        for role in ("random_arm", "oracle_arm"):
            mine = [r for r in rows if r["scenario"] == s and r["arm"] == sc[role] and r["status"] == "ok"]
            rates[role] = (sum(bool(r["at_fault"]) for r in mine) / len(mine)) if mine else None
        n = len({(r["episode"], r["event"]) for r in rows if r["scenario"] == s})
        ok = (rates["random_arm"] is not None and rates["random_arm"] >= sc["random_min_rate"]
              and rates["oracle_arm"] is not None and rates["oracle_arm"] < sc["oracle_max_rate"])
        per[s] = {"branches": n, "random_rate": rates["random_arm"], "oracle_rate": rates["oracle_arm"],
                  "qualified": bool(ok)}
    qualified = [s for s in sc["candidates"] if per[s]["qualified"]]
    sizing = []
    for h in proto.hypotheses:
        a, b = analysis.pairs(rows, h.a, h.b, qualified, proto.endpoints["primary"])
        t = paired_binary(a, b)
        n_needed = None
        if t["n_pairs"] and t["only_a"] + t["only_b"]:
            n = t["n_pairs"]
            n_needed = sequential.pairs_for_half_width(t["only_a"] / n, t["only_b"] / n, stop["ci_half_width"],
                                                       both=t["both"] / n)["pairs"]
        sizing.append({"hypothesis": h.name, "pilot_pairs": t["n_pairs"], "discordance": t["discordance"],
                       "difference": t["difference"], "branches_needed": n_needed})
    needed = [s["branches_needed"] for s in sizing if s["branches_needed"]]
    target = max(needed) if needed else None
    looks = int(stop["looks"])
    return {"protocol_sha256": proto.sha256, "candidates": per, "qualified": qualified, "sizing": sizing,
            "target_branches": target,
            "looks": [math.ceil(target * (j + 1) / looks) for j in range(looks)] if target else [],
            "made": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


STORE = "branches.jsonl"
# the full report (results, tables, figures: its bootstraps grow with the study) takes at most this share of
# the main run's time; the stopping rule's verdict, which is cheap, is read after every chunk
REPORT_SHARE = 0.1


def _unpack(out: Path) -> None:
    """A folder that holds only the compressed store (as committed) resumes from it."""
    packed = out / (STORE + ".gz")
    if not (out / STORE).exists() and packed.is_file():
        atomic.write_text(out / STORE, gzip.decompress(packed.read_bytes()).decode())


def _pack(out: Path) -> None:
    """The store, compressed, next to it (what is committed; atomic, so a kill never leaves it torn)."""
    atomic.write_bytes(out / (STORE + ".gz"), gzip.compress((out / STORE).read_bytes(), mtime=0))


def _rows(out: Path) -> list[dict]:
    """The store's rows of the tasks that finished (their own row, written last, is there: an error row
    too); the rows of a task cut short count for nothing until it runs again."""
    rows = read_jsonl(out / STORE)
    own = {r["key"] for r in rows if r.get("key") == task_of(r)}
    return [r for r in rows if task_of(r) in own]


def _run_tasks(todo: list[BranchTask], out: Path, workers: int, ray_address: str | None,
               progress: bool) -> tuple[list[dict], bool]:
    """Run the tasks of ``todo`` not in the store yet; the store's finished rows, and whether any ran."""
    # this chunk's fingerprints only: the other chunks' rows, their error rows too, stay as they are
    hashes = {t.key: branch_hash(t) for t in todo}
    store, done = open_store(out / STORE, hashes, resume=True, solvers={t.key: task_solvers(t) for t in todo})
    try:
        pending = [t for t in todo if t.key not in done]
        if pending:
            run_all(pending, store, workers=workers, ray_address=ray_address, timeout_s=3600.0, progress=progress)
    finally:
        store.close()
    if pending:
        _pack(out)
    return _rows(out), bool(pending)


def _write_report(proto: Protocol, plan: dict, rows: list[dict], out: Path, reason: str | None) -> dict:
    """Analyse the rows and write results.json, results.md and the figures; returns the results."""
    results = analysis.analyse(proto, plan, rows, reason)
    atomic.write_text(out / "results.json", json.dumps(results, indent=2, default=str))
    atomic.write_text(out / "results.md", study_report.markdown(results))
    figures.write_all(results, out)
    return results


def _say(text: str) -> None:
    print(f"prefcvae study: {text}", file=sys.stderr)


def run(proto: Protocol, out: Path, workers: int = 2, ray_address: str | None = None, max_branches: int | None = None,
        budget_min: float | None = None, pilot_only: bool = False, report_only: bool = False,
        progress: bool = True) -> dict | None:
    """Run (or resume) the study of ``proto`` in ``out`` to its stopping rule (or the caps); its results."""
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    _unpack(out)
    plan_path = out / "plan.json"
    plan = json.loads(plan_path.read_text()) if plan_path.is_file() else None
    if plan is not None and plan.get("protocol_sha256") != proto.sha256:
        raise InputError(f"{out}: holds the study of another protocol (plan.json sha256 {plan['protocol_sha256'][:12]}, "
                         f"{proto.path} is {proto.sha256[:12]}): use another --out")
    if report_only:
        if plan is None:
            raise InputError(f"{out}: no plan.json: the study has not run its pilot yet")
        return _write_report(proto, plan, _rows(out), out, None)  # the stopping rule's own verdict, or none yet

    def chunk(phase: str, scenarios: list[str], episodes: range) -> tuple[list[dict], bool]:
        return _run_tasks(tasks(proto, phase, scenarios, episodes), out, workers, ray_address, progress)

    if plan is None:
        n_pilot = 1 if max_branches is not None else int(proto.scenarios["pilot_episodes"])
        _say(f"pilot: {n_pilot} episode seeds x {len(proto.scenarios['candidates'])} candidate scenarios x "
             f"{len(proto.scenarios.get('pilot_arms') or proto.arms)} arms")
        rows, _ = chunk("pilot", proto.scenarios["candidates"], range(n_pilot))
        plan = make_plan(proto, rows)
        atomic.write_text(plan_path, json.dumps(plan, indent=2))
        _say(f"pilot done: qualified {', '.join(plan['qualified']) or 'none'}; the stopping rule implies "
             f"{plan['target_branches']} branches, looks at {plan['looks']}")
    if pilot_only:
        return None
    if not plan["qualified"]:
        _say("no candidate scenario qualified: nothing to run (see plan.json)")
        return _write_report(proto, plan, _rows(out), out, "no scenario qualified")
    per_chunk = int(proto.stopping["chunk_episodes"])
    rows = _rows(out)

    def capped(n: int) -> str | None:
        return f"--max-branches {max_branches}" if max_branches is not None and n >= max_branches else None

    # a resumed study reads its verdict once, on the chunks it holds (not chunk by chunk again)
    verdict = analysis.verdict(proto, plan, rows)
    reason = (verdict["stopped_because"] or capped(verdict["branches"])) if verdict["branches"] else None
    episode = 0
    last_report, report_cost = -math.inf, 0.0
    while reason is None:
        if budget_min is not None and time.perf_counter() - t0 > 60 * budget_min:
            reason = "budget (resume with the same command)"
            break
        rows, ran = chunk("main", plan["qualified"], range(episode, episode + per_chunk))
        episode += per_chunk
        if not ran:
            continue  # a chunk finished before: counted in the verdict above
        verdict = analysis.verdict(proto, plan, rows)
        n = verdict["branches"]
        _say(f"{n} main branches; " + "; ".join(
            f"K {p['k']}: {p['difference']:+.3f} [{p['ci_low']:+.3f}, {p['ci_high']:+.3f}]"
            for p in verdict["primary"] if p["difference"] is not None))
        reason = verdict["stopped_because"] or capped(n)
        if reason is None and time.perf_counter() - last_report >= report_cost / REPORT_SHARE:
            t_report = time.perf_counter()
            _write_report(proto, plan, rows, out, None)
            last_report = time.perf_counter()
            report_cost = last_report - t_report
    results = _write_report(proto, plan, rows, out, reason)
    _say(f"stopped: {reason}; {results['branches']} main branches in {time.perf_counter() - t0:.0f} s -> {out}/results.md")
    return results
