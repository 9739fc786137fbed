"""`prefcvae study`: its statistics against textbook cases, and a tiny protocol run end to end: its plan,
results, report and figures, the branch rows' safety measures, resume (nothing run twice, a task cut short run
again), a failed task kept and counted, and the refusal of another protocol's folder."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest

from benchmarks import cli
from benchmarks.engine.store import read_jsonl
from benchmarks.study.compare import differences
from benchmarks.study.figures import MIN_PAIRS
from benchmarks.study.runner import STORE
from benchmarks.study.stats import (
    mcnemar_detectable,
    mcnemar_pairs_needed,
    mcnemar_power_exact,
    paired_difference_interval,
    wilson_interval,
)


def test_pairs_needed_textbook_case():
    # Connor (1987) as worked in Chow, Shao & Wang, Sample Size Calculations in Clinical Research (McNemar's
    # test): p10 = 0.5, p01 = 0.2, alpha 0.05 two-sided, 80 % power -> n = 59
    # by hand: psi = 0.7, delta = 0.3: (1.95996 * 0.83666 + 0.84162 * 0.78102)^2 / 0.09 = 58.6 -> 59
    assert mcnemar_pairs_needed(0.7, 0.3) == 59
    assert mcnemar_pairs_needed(0.7, -0.3) == 59  # two-sided: the sign does not matter
    # more power, a smaller alpha or a smaller effect all need more pairs
    assert mcnemar_pairs_needed(0.7, 0.3, power=0.9) > 59
    assert mcnemar_pairs_needed(0.7, 0.3, alpha=0.01) > 59
    assert mcnemar_pairs_needed(0.7, 0.2) > 59
    with pytest.raises(ValueError):
        mcnemar_pairs_needed(0.1, 0.2)  # a difference larger than the discordance is impossible


def test_connor_sample_size_gives_the_exact_tests_power():
    # the exact McNemar test (what the report uses) at Connor's n: close to the 80 % asked (it is a
    # little conservative), and the power grows with n
    for p10, p01 in ((0.5, 0.2), (0.105, 0.045)):
        n = mcnemar_pairs_needed(p10 + p01, p10 - p01)
        assert 0.74 <= mcnemar_power_exact(n, p10, p01) <= 0.86
        assert mcnemar_power_exact(2 * n, p10, p01) > 0.95
        assert mcnemar_power_exact(n // 4, p10, p01) < 0.5
    assert mcnemar_power_exact(50, 0.1, 0.1) <= 0.05  # no effect: the rejection rate is at most alpha


def test_detectable_difference_inverts_the_sample_size():
    for psi, delta in ((0.7, 0.3), (0.15, 0.05), (0.05, 0.03)):
        n = mcnemar_pairs_needed(psi, delta)
        mde = mcnemar_detectable(n, psi)
        assert mde <= delta + 1e-9 and mcnemar_pairs_needed(psi, mde) <= n
        assert mcnemar_pairs_needed(psi, 0.97 * mde) > n  # and it is the smallest
    # few discordant pairs: a larger difference brings its own discordance (every discordant pair one way)
    for n, psi in ((30, 4 / 30), (300, 0.0)):
        mde = mcnemar_detectable(n, psi)
        assert mde > psi and mcnemar_pairs_needed(mde, mde) <= n < mcnemar_pairs_needed(0.97 * mde, 0.97 * mde)
    # e.g. 30 pairs with 4 discordant: no difference larger than ~0.24 goes unseen at 80 % power
    assert 0.2 < mcnemar_detectable(30, 4 / 30) < 0.3
    assert math.isnan(mcnemar_detectable(3, 0.01))  # 3 pairs detect nothing


def test_paired_difference_interval_covers_at_its_level():
    # Newcombe's method 10 is built to hold about 95 % coverage: check it by simulation
    rng = np.random.default_rng(0)
    n, p = 60, {"both": 0.05, "only_a": 0.04, "only_b": 0.10}
    truth = p["only_a"] - p["only_b"]
    hits = 0
    reps = 1500
    for _ in range(reps):
        cell = rng.choice(4, size=n, p=[p["both"], p["only_a"], p["only_b"], 1 - sum(p.values())])
        both, only_a, only_b = (int((cell == i).sum()) for i in range(3))
        lo, hi = paired_difference_interval(only_a, only_b, n, both)
        assert lo <= (only_a - only_b) / n <= hi
        hits += lo <= truth <= hi
    assert 0.92 <= hits / reps <= 0.985


def test_paired_difference_interval_edges():
    # without a discordant pair the interval straddles 0 and narrows with n
    lo, hi = paired_difference_interval(0, 0, 20)
    lo2, hi2 = paired_difference_interval(0, 0, 200)
    assert lo < 0 < hi and hi2 - lo2 < hi - lo
    # perfectly correlated pairs (no discordance, events under both) are tighter than independent marginals
    lo3, hi3 = paired_difference_interval(0, 0, 40, both=10)
    w_lo, w_hi = wilson_interval(10, 40)
    assert hi3 - lo3 < 2 * (w_hi - w_lo)
    assert paired_difference_interval(10, 0, 10) == pytest.approx((paired_difference_interval(10, 0, 10)[0], 1.0))
    with pytest.raises(ValueError):
        paired_difference_interval(5, 6, 10, both=2)


# a tiny branched study: one hard scenario, short branches, cheap arms (its pilot seed forks an event at once)
TINY = """\
[study]
name = "tiny"
question = "Does a tiny branched study run, resume and report?"
[design]
lead_s = 1.5
horizon_s = 2.5
prefix_s = 7.0
reference = { mode = "cv", k = 1 }
checkpoint = "sim-prefcvae.pt"
seed = 0
pilot_seed = 3
[[arms]]
name = "controlled-k2"
mode = "controlled"
k = 2
[[arms]]
name = "random-k2"
mode = "random"
k = 2
[[arms]]
name = "random-k2-slow"
mode = "random"
k = 2
speed_factor = 0.85
[[arms]]
name = "cv"
mode = "cv"
k = 1
[[hypotheses]]
name = "controlled-vs-random-k2"
k = 2
a = "controlled-k2"
b = "random-k2"
[endpoints]
primary = "at_fault"
key_secondary = "tit_s2"
cost = ["mean_speed"]
[[speed_matched]]
k = 2
controlled = "controlled-k2"
random = ["random-k2", "random-k2-slow"]
[scenarios]
candidates = ["braking"]
random_arm = "random-k2"
oracle_arm = "cv"
random_min_rate = 0.0
oracle_max_rate = 1.01
pilot_episodes = 1
pilot_arms = ["controlled-k2", "random-k2", "cv"]
[stopping]
ci_half_width = 0.01
looks = 4
alpha = 0.05
max_error_share = 0.5
chunk_episodes = 1
[criticality]
bands = [0.5, 2.0, 4.0]
"""
SMOKE = ["--max-branches", "2", "--workers", "1", "--no-progress"]
BRANCH_FIELDS = ("min_ttc_s", "tet_s", "tit_s2", "max_drac_mps2", "min_gap_m", "impact_speed_mps",
                 "in_loop_min_ade_m", "criticality", "at_fault", "collision")


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    proto = root / "tiny.toml"
    proto.write_text(TINY)
    out = root / "out"
    assert cli.main(["study", "--protocol", str(proto), "--out", str(out), *SMOKE]) == 0
    return proto, out


def _main_branches(rows: list[dict], arm: str) -> dict:
    return {(r["scenario"], r["episode"], r["event"]): r for r in rows
            if r.get("kind") == "branch" and r["phase"] == "main" and r["arm"] == arm}


def test_a_protocol_runs_end_to_end(tiny_study):
    proto, out = tiny_study
    sha = hashlib.sha256(proto.read_bytes()).hexdigest()
    plan = json.loads((out / "plan.json").read_text())
    assert plan["protocol_sha256"] == sha and plan["qualified"] == ["braking"]
    assert plan["candidates"]["braking"]["branches"] >= 1
    res = json.loads((out / "results.json").read_text())
    assert res["protocol_sha256"] == sha and res["plan"] == plan and res["stopped_because"] == "--max-branches 2"
    rows = read_jsonl(out / STORE)
    c, r = _main_branches(rows, "controlled-k2"), _main_branches(rows, "random-k2")
    assert c.keys() == r.keys() and len(c) == res["branches"] >= 2

    (prim,) = res["primary"]  # one row per K
    assert {"k", "n_pairs", "controlled_rate", "random_rate", "difference", "ci_low", "ci_high", "p",
            "stopped_because"} <= set(prim)
    assert prim["k"] == 2 and prim["n_pairs"] == len(c) and prim["stopped_because"] == "--max-branches 2"
    assert prim["controlled_rate"] == pytest.approx(np.mean([x["at_fault"] for x in c.values()]))
    assert prim["random_rate"] == pytest.approx(np.mean([x["at_fault"] for x in r.values()]))
    assert prim["difference"] == pytest.approx(prim["controlled_rate"] - prim["random_rate"])
    assert -1 <= prim["ci_low"] <= prim["difference"] <= prim["ci_high"] <= 1 and 0 <= prim["p"] <= 1

    (sm,) = res["speed_matched"]
    assert {"k", "controlled_speed", "random_rate_at_controlled_speed", "difference", "ci_low", "ci_high"} <= set(sm)
    assert sm["k"] == 2 and sm["controlled_speed"] == pytest.approx(np.mean([x["mean_speed"] for x in c.values()]))
    assert 0 <= sm["random_rate_at_controlled_speed"] <= 1 and sm["ci_low"] <= sm["difference"] <= sm["ci_high"]
    slow = _main_branches(rows, "random-k2-slow")
    cells = [(len(arm), np.mean([b["mean_speed"] for b in arm.values()]), np.mean([b["at_fault"] for b in arm.values()]))
             for arm in (r, slow)]  # random's cells: their branches, speeds and at-fault rates
    assert [[x["n"], x["mean_speed"], x["rate"]] for x in sm["cells"]] == pytest.approx(np.array(cells))

    md = (out / "results.md").read_text()
    assert md.startswith("# Study `tiny`") and "**Answer.** at K = 2 controlled futures" in md and sha[:16] in md
    # every figure with data, and no other
    expected = {"forest.png", "safety_vs_speed.png"}
    if any(b["band"] != "unknown" for b in res["by_criticality"]):
        expected.add("at_fault_by_criticality.png")
    if any(a["mean_min_ade_m"] is not None for a in res["coverage"]["arms"].values()):
        expected.add("coverage_vs_safety.png")
    prog = res["progress"]  # the primary comparison as the run grew: its last point is the whole run
    assert prog["looks"] == res["plan"]["looks"] and prog["ci_half_width"] == 0.01
    last = max(prog["points"], key=lambda x: x["episodes"])
    assert (last["n_pairs"], last["difference"], last["ci_low"]) == (prim["n_pairs"], prim["difference"], prim["ci_low"])
    assert [x["n_pairs"] for x in prog["points"]] == sorted(x["n_pairs"] for x in prog["points"])
    if any(x["n_pairs"] >= MIN_PAIRS for x in prog["points"]):
        expected.add("progress.png")
    assert "at_fault_by_criticality.png" in expected  # every branch forked at an event: its criticality is known
    assert {p.name for p in out.glob("*.png")} == expected
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in out.glob("*.png"))


def test_branch_rows_carry_the_safety_measures_and_pair_on_one_moment(tiny_study):
    _, out = tiny_study
    rows = [x for x in read_jsonl(out / STORE) if x.get("kind") == "branch"]
    assert rows and all(x["status"] == "ok" for x in rows)
    for x in rows:
        missing = [f for f in BRANCH_FIELDS if f not in x]
        assert not missing, (x["key"], missing)
        assert x["tet_s"] >= 0 and x["tit_s2"] >= 0 and x["min_gap_m"] is not None
        assert x["min_ttc_s"] is None or x["min_ttc_s"] >= 0
        assert x["max_drac_mps2"] is None or x["max_drac_mps2"] >= 0
        assert (x["impact_speed_mps"] is None) == (not x["collision"])  # null without a collision
        assert (x["in_loop_min_ade_m"] is None) == (x["in_loop_predictions"] == 0)
        assert isinstance(x["criticality"], float) and isinstance(x["at_fault"], bool)
    # the arms of one branch faced the identical moment: one fork, one event vehicle, one criticality
    moments: dict[tuple, set] = {}
    arms: dict[tuple, set] = {}
    for x in rows:
        key = (x["phase"], x["scenario"], x["episode"], x["event"])
        moments.setdefault(key, set()).add((x["fork_time_s"], x["event_time_s"], x["event_vehicle"], x["criticality"]))
        arms.setdefault(key, set()).add(x["arm"])
    assert all(len(m) == 1 for m in moments.values())
    all_arms = {"controlled-k2", "random-k2", "random-k2-slow", "cv"}
    assert all(a == (all_arms - {"random-k2-slow"} if k[0] == "pilot" else all_arms) for k, a in arms.items())


def _untimed(results: dict) -> dict:
    tp = results["throughput"]
    return {**results, "throughput": {k: v for k, v in tp.items() if k in ("branches", "tasks")}}


def test_the_same_command_resumes_and_a_task_cut_short_runs_again(tiny_study, capsys):
    proto, out = tiny_study
    args = ["study", "--protocol", str(proto), "--out", str(out), *SMOKE]
    store = out / STORE
    lines, plan = store.read_text().splitlines(), (out / "plan.json").read_text()
    before = json.loads((out / "results.json").read_text())
    capsys.readouterr()
    assert cli.main(args) == 0
    err = capsys.readouterr().err
    assert "pilot:" not in err  # the plan stands: no second pilot
    assert "main branches;" not in err  # nor are the finished chunks analysed again one by one
    assert store.read_text().splitlines() == lines  # no task was run again
    assert (out / "plan.json").read_text() == plan
    assert _untimed(json.loads((out / "results.json").read_text())) == _untimed(before)

    # the last episode seed cut short (a kill before its own row, written last): it alone runs again, the same
    last = json.loads(lines[-1])
    assert last["kind"] == "prefix" and last["phase"] == "main" and json.loads(lines[-2])["task"] == last["task"]
    store.write_text("\n".join(lines[:-1]) + "\n")
    assert cli.main(args) == 0
    assert capsys.readouterr().err.count("main branches;") == 1  # its chunk alone
    again = read_jsonl(store)
    assert [x["key"] for x in again] == [json.loads(x)["key"] for x in lines]
    assert again[:-5] == [json.loads(x) for x in lines[:-5]]  # the finished seeds' rows untouched
    assert differences([json.loads(x) for x in lines], again) == []  # the rerun seed's outcomes the same
    assert _untimed(json.loads((out / "results.json").read_text())) == _untimed(before)


def _pilot_row(scenario: str, arm: str, episode: int, at_fault: bool, status: str = "ok") -> dict:
    return {"key": f"pilot|{scenario}|{arm}|e{episode}|v0", "task": f"pilot|{scenario}|prefix|e{episode}",
            "kind": "branch", "phase": "pilot", "status": status, "scenario": scenario, "arm": arm,
            "episode": episode, "event": 0, "at_fault": at_fault}


def test_the_pilot_qualifies_scenarios_by_the_protocols_rule_and_sizes_the_run(tmp_path):
    from benchmarks.study import protocol, runner
    from benchmarks.study.sequential import pairs_for_half_width

    path = tmp_path / "p.toml"
    path.write_text(TINY.replace('candidates = ["braking"]', 'candidates = ["braking", "cut-in", "sumo-braking"]')
                    .replace("random_min_rate = 0.0", "random_min_rate = 0.2")
                    .replace("oracle_max_rate = 1.01", "oracle_max_rate = 0.1").replace("ci_half_width = 0.01",
                                                                                         "ci_half_width = 0.05"))
    proto = protocol.load(path, check_model=False)
    n = 10
    rows = []
    for e in range(n):  # braking: random at fault in 4 of 10, controlled in 1 (the same branch), the oracle never
        rows += [_pilot_row("braking", "random-k2", e, e < 4), _pilot_row("braking", "controlled-k2", e, e == 0),
                 _pilot_row("braking", "cv", e, False)]
        # cut-in: random rarely at fault (1 in 10, under the 20 % the rule asks)
        rows += [_pilot_row("cut-in", "random-k2", e, e == 0), _pilot_row("cut-in", "controlled-k2", e, False),
                 _pilot_row("cut-in", "cv", e, False)]
        # sumo-braking: random often at fault, but every oracle branch erred: it cannot qualify
        rows += [_pilot_row("sumo-braking", "random-k2", e, True), _pilot_row("sumo-braking", "controlled-k2", e, True),
                 _pilot_row("sumo-braking", "cv", e, False, status="error")]
    plan = runner.make_plan(proto, rows)
    assert plan["qualified"] == ["braking"] and plan["protocol_sha256"] == proto.sha256
    assert plan["candidates"]["braking"] == {"branches": n, "random_rate": 0.4, "oracle_rate": 0.0, "qualified": True}
    assert plan["candidates"]["cut-in"]["random_rate"] == 0.1 and not plan["candidates"]["cut-in"]["qualified"]
    assert plan["candidates"]["sumo-braking"]["oracle_rate"] is None
    assert not plan["candidates"]["sumo-braking"]["qualified"]
    (sizing,) = plan["sizing"]  # from the qualified scenario's pairs only: 0 only-controlled, 3 only-random, 1 both
    want = pairs_for_half_width(0.0, 0.3, 0.05, both=0.1)["pairs"]
    assert sizing["pilot_pairs"] == n and sizing["branches_needed"] == plan["target_branches"] == want
    assert plan["looks"] == [math.ceil(want * j / 4) for j in (1, 2, 3, 4)]


def test_a_task_that_fails_stays_in_the_store_and_is_counted(tmp_path, monkeypatch):
    # a fault injected into one real task (the main run's first seed raises, on both attempts): its error row
    # survives the later chunks, and the results count it
    from benchmarks.engine import workers

    real = workers.RUNNERS["branches"]

    def first_seed_fails(task: dict, caches=None):
        if task["phase"] == "main" and task["episode"] == 0:
            raise RuntimeError("injected failure")
        return real(task, caches)

    monkeypatch.setitem(workers.RUNNERS, "branches", first_seed_fails)
    proto, out = tmp_path / "tiny.toml", tmp_path / "out"
    proto.write_text(TINY)
    assert cli.main(["study", "--protocol", str(proto), "--out", str(out), "--max-branches", "1", "--workers", "0",
                     "--no-progress"]) == 0
    rows = read_jsonl(out / STORE)
    (err,) = [r for r in rows if r["status"] != "ok"]
    assert err["key"] == "main|braking|prefix|e0" and "injected failure" in err["error"] and err["attempts"] == 2
    assert any(r["phase"] == "main" and r["episode"] == 1 and r["kind"] == "branch" for r in rows)
    assert json.loads((out / "results.json").read_text())["errors"]["failed_tasks"] == 1


def test_a_folder_of_another_protocol_is_refused(tiny_study, tmp_path, capsys):
    proto, out = tiny_study
    other = tmp_path / "other.toml"
    other.write_text(TINY.replace("horizon_s = 2.5", "horizon_s = 3.0"))
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    assert cli.main(["study", "--protocol", str(other), "--out", str(out), *SMOKE]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(out) in err and "another protocol" in err, err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # nothing touched


def _rows(at_fault_c: list[bool], at_fault_r: list[bool]) -> list[dict]:
    rows = []
    for mode, flags in (("controlled", at_fault_c), ("random", at_fault_r)):
        for e, f in enumerate(flags):
            rows.append({"key": f"cut-in|{mode}|k5|e{e}", "status": "ok", "scenario": "cut-in", "mode": mode, "k": 5,
                         "episode": e, "at_fault": f, "collision": f})
    return rows


def test_a_rerun_that_flips_episodes_is_checked_for_its_conclusion():
    from benchmarks.study.compare import conclusions

    n = 40
    base = _rows([False] * n, [True] * 12 + [False] * (n - 12))  # random collides 12 times more: significant
    flipped = _rows([True] + [False] * (n - 1), [True] * 11 + [False] * (n - 11))  # two episodes flip
    (c,) = conclusions(base, flipped)
    assert c["pairs"] == n and c["first"][3] < 0.05 and c["second"][3] < 0.05 and c["same_conclusion"]
    tie = _rows([False] * n, [True] * 2 + [False] * (n - 2))  # ten flips turn it into a tie
    (c,) = conclusions(base, tie)
    assert not c["same_conclusion"]
    from benchmarks.study.compare import rerun_check

    check = rerun_check(base, flipped)
    assert (check["episodes"], check["episodes_changed"], check["at_fault_flipped"], check["conclusions_changed"]) == (
        2 * n, 2, 2, 0)
    assert sorted(check["flipped"]) == ["cut-in|controlled|k5|e0", "cut-in|random|k5|e11"]
    assert rerun_check(base, tie)["conclusions_changed"] == 1


def test_holm_adjustment_textbook_case():
    from benchmarks.study.stats import holm

    # sorted 0.005, 0.01, 0.03, 0.04 -> x4, x3, x2, x1 = 0.02, 0.03, 0.06, 0.04 -> running max 0.02, 0.03, 0.06, 0.06
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.5, None, 0.9]) == [1.0, None, 1.0]  # None is not in the family (m = 2): 0.5 x 2, then the max
    assert holm([0.3, None]) == [0.3, None]  # a family of one: unadjusted


def test_comparisons_pool_the_scenarios_pair_by_pair():
    from benchmarks.study.report import POOLED, comparison_rows, group

    a = _rows([True, False, False], [False, False, True])
    b = [{**r, "scenario": "braking", "key": r["key"].replace("cut-in", "braking")}
         for r in _rows([False, False, False], [True, True, False])]
    rows = comparison_rows(group(a + b))
    pooled = next(r for r in rows if r["scenario"] == POOLED and r["a"] == "controlled")
    # 6 pairs: the braking episodes pair with braking, never with cut-in's same index
    assert (pooled["pairs"], pooled["a_at_fault"], pooled["b_at_fault"], pooled["only_a"], pooled["only_b"]) == (
        6, 1, 3, 1, 3)
    assert rows[-1]["scenario"] == POOLED and all(r["p_holm"] >= r["mcnemar_p"] for r in rows)


def test_throughput_splits_the_time_by_part_and_by_arm():
    from benchmarks.study.analysis import throughput

    def branch(arm, event, wall, sim, pred, plan):
        return {"kind": "branch", "status": "ok", "phase": "main", "scenario": "braking", "episode": 0,
                "event": event, "arm": arm, "wall_s": wall, "sim_s": sim, "predict_s": pred, "plan_s": plan}

    rows = [branch("oracle", 0, 6.0, 1.0, 4.5, 0.3), branch("random-k3", 0, 2.0, 1.0, 0.5, 0.3),
            branch("oracle", 1, 6.0, 1.0, 4.5, 0.3), branch("random-k3", 1, 2.0, 1.0, 0.5, 0.3),
            {"kind": "prefix", "status": "ok", "wall_s": 20.0}]  # 16 s in the arms, 4 s driving the prefix
    tp = throughput(rows)
    assert tp["branches"] == 2 and tp["tasks"] == 1
    assert tp["branches_per_core_hour"] == pytest.approx(2 / (20 / 3600), rel=1e-3)
    assert (tp["share_simulator"], tp["share_predictor"], tp["share_planner"]) == (0.25, 0.625, 0.075)
    assert tp["share_other"] == pytest.approx(0.05)
    assert list(tp["share_by_arm"].items()) == [("oracle", 0.75), ("random-k3", 0.25)]  # the costliest first
    assert tp["share_prefix"] == 0.2
    assert "to_last_look_branches" not in tp  # no plan, no looks
    left = throughput(rows, {"looks": [10, 20]}, main_branches=2)
    assert left["to_last_look_branches"] == 18
    assert left["to_last_look_core_hours"] == pytest.approx(18 / tp["branches_per_core_hour"], abs=0.05)


def test_the_progress_figure_draws_both_k_from_the_first_pairs_it_trusts(tmp_path):
    from benchmarks.study.figures import _progress

    points = [{"k": k, "episodes": e, "n_pairs": 10 * e, "difference": -0.02, "ci_low": -0.02 - 1 / e,
               "ci_high": -0.02 + 1 / e} for k in (3, 5) for e in range(1, 60)]
    path = _progress({"progress": {"ci_half_width": 0.01, "looks": [300, 600], "points": points}}, tmp_path)
    assert path == tmp_path / "progress.png" and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    few = [p for p in points if p["n_pairs"] < MIN_PAIRS]
    assert _progress({"progress": {"ci_half_width": 0.01, "looks": [], "points": few}}, tmp_path / "none") is None
