"""A branched study's results from its rows: the primary comparisons, the secondary ones, safety at equal
caution, criticality bands, in-loop coverage, throughput, and the stopping rule.

Branch rows pair by (scenario, episode, event): a comparison of arm A with arm B takes the branches
where both rows are ``ok``; an errored row loses its pair, and the errored pairs are counted
(the study stops when they exceed ``stopping.max_error_share``). Binary endpoints are compared
with :func:`benchmarks.study.stats.stratified_paired_binary` (scenarios as strata: the pooled
difference, Newcombe's interval, the exact McNemar test), continuous ones with
:func:`benchmarks.study.stats.paired_continuous` (Wilcoxon signed-rank, bootstrap interval of the
mean difference). The primary p values are Holm-adjusted over the protocol's hypotheses.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
from scipy import stats as sps

from benchmarks.study import sequential, stats
from benchmarks.study.protocol import Protocol

POOLED = "pooled"


def _ok(rows: list[dict], phase: str = "main") -> list[dict]:
    return [r for r in rows if r.get("kind") == "branch" and r.get("phase", "main") == phase]


def _by_branch(rows: list[dict], arm: str, scenarios: list[str]) -> dict[tuple, dict]:
    return {(r["scenario"], r["episode"], r["event"]): r for r in rows
            if r.get("arm") == arm and r["scenario"] in scenarios and r.get("status") == "ok"}


def matched(rows: list[dict], a: str, b: str, scenarios: list[str]) -> list[tuple[dict, dict]]:
    """(row of A, row of B) for every branch both arms finished, in (scenario, episode, event) order."""
    ra, rb = _by_branch(rows, a, scenarios), _by_branch(rows, b, scenarios)
    return [(ra[key], rb[key]) for key in sorted(ra.keys() & rb.keys())]


def pairs(rows: list[dict], a: str, b: str, scenarios: list[str], endpoint: str) -> tuple[list, list]:
    """The endpoint's values of A and of B over their matched branches."""
    m = matched(rows, a, b, scenarios)
    return [x[endpoint] for x, _ in m], [y[endpoint] for _, y in m]


def _strata(rows, a, b, scenarios, endpoint):
    out = {}
    for s in scenarios:
        x, y = pairs(rows, a, b, [s], endpoint)
        if x:
            out[s] = ([bool(v) for v in x], [bool(v) for v in y])
    return out


def binary(rows, a, b, scenarios, endpoint) -> dict:
    """A vs B on a binary endpoint, pooled over the scenarios (strata) and per scenario."""
    strata = _strata(rows, a, b, scenarios, endpoint)
    if not strata:
        return {"n_pairs": 0, "difference": None, "ci_low": None, "ci_high": None, "p": None, "strata": []}
    return stats.stratified_paired_binary(strata)


def continuous(rows, a, b, scenarios, endpoint) -> dict:
    """A vs B on a continuous endpoint, pooled and per scenario."""
    x, y = pairs(rows, a, b, scenarios, endpoint)
    out = stats.paired_continuous(x, y)
    out["strata"] = [{"stratum": s, **stats.paired_continuous(*pairs(rows, a, b, [s], endpoint))} for s in scenarios]
    return out


def errored_pairs(rows: list[dict], proto: Protocol, scenarios: list[str]) -> dict:
    """Branches of the primary arms where some arm erred (its pair lost), and failed tasks."""
    arms = {h.a for h in proto.hypotheses} | {h.b for h in proto.hypotheses}
    branches: dict[tuple, set] = defaultdict(set)
    for r in rows:
        if r.get("kind") == "branch" and r.get("arm") in arms and r["scenario"] in scenarios:
            branches[(r["scenario"], r["episode"], r["event"])].add(r["status"])
    bad = sum(1 for st in branches.values() if st != {"ok"})
    failed_tasks = sum(1 for r in rows if r.get("kind") == "prefix" and r.get("status") != "ok")
    return {"branches": len(branches), "errored": bad, "share": bad / len(branches) if branches else 0.0,
            "failed_tasks": failed_tasks}


def primary(proto: Protocol, plan: dict, rows: list[dict]) -> list[dict]:
    """One row per hypothesis (K): the pooled paired difference of the primary endpoint, its interval, p,
    the Holm-adjusted p, and where it stands against the group-sequential boundary."""
    scen, ep = plan["qualified"], proto.endpoints["primary"]
    looks = plan.get("looks") or []
    fractions = [lk / looks[-1] for lk in looks]
    out = []
    for h in proto.hypotheses:
        t = binary(rows, h.a, h.b, scen, ep)
        n = t["n_pairs"]
        z = sequential.mcnemar_z(t["only_a"], t["only_b"]) if n else None
        frac = min(n / looks[-1], 1.0) if looks else None
        look = sum(1 for lk in looks if n >= lk)  # the looks passed (1-based index of the latest)
        bound = sequential.boundary_at_look(look, fractions, float(proto.stopping["alpha"])) if look else None
        out.append({"hypothesis": h.name, "k": h.k, "a": h.a, "b": h.b, "n_pairs": n,
                    "controlled_rate": t.get("a_rate"), "random_rate": t.get("b_rate"),
                    "difference": t["difference"], "ci_low": t["ci_low"], "ci_high": t["ci_high"], "p": t["p"],
                    "only_controlled": t.get("only_a"), "only_random": t.get("only_b"), "z": z,
                    "information_fraction": frac, "look": look or None, "boundary_z": bound, "strata": t["strata"],
                    "stopped_because": None})
    for row, p in zip(out, stats.holm([r["p"] for r in out])):
        row["p_holm"] = p
    return out


def progress(proto: Protocol, plan: dict, rows: list[dict], points: int = 40) -> dict:
    """How each primary comparison's difference and interval moved as the main run grew: ``points``, at up
    to ``points`` episode counts, one row per count and hypothesis on the branches of the first that many
    episode seeds; with the stopping rule's ``ci_half_width`` and ``looks`` (in branches)."""
    scen, ep = plan["qualified"], proto.endpoints["primary"]
    main = _ok(rows)
    episodes = sorted({r["episode"] for r in main})
    result = {"ci_half_width": float(proto.stopping["ci_half_width"]), "looks": plan.get("looks") or [], "points": []}
    if not episodes or not scen:
        return result
    counts = sorted({int(c) for c in np.linspace(1, len(episodes), min(points, len(episodes))).round()})
    for h in proto.hypotheses:
        arms = [r for r in main if r.get("arm") in (h.a, h.b)]
        for c in counts:  # the primary's own comparison, on the first c episode seeds
            t = binary([r for r in arms if r["episode"] <= episodes[c - 1]], h.a, h.b, scen, ep)
            if t["n_pairs"]:
                result["points"].append({"hypothesis": h.name, "k": h.k, "episodes": c, "n_pairs": t["n_pairs"],
                                         "difference": t["difference"], "ci_low": t["ci_low"], "ci_high": t["ci_high"]})
    return result


# how the reasons of :func:`stopping` begin: a study stopped by its own rule (not paused by a budget or a cap)
RULE_REASONS = ("interval half-width", "group-sequential boundary", "last look reached", "errored pairs")


def stopped_by_rule(reason: str | None) -> bool:
    """Whether ``reason`` (a ``stopped_because``) is the stopping rule's own: the study is final."""
    return str(reason or "").startswith(RULE_REASONS)


def stopping(proto: Protocol, plan: dict, prim: list[dict], errors: dict) -> str | None:
    """Why the study stops now, or None: errored pairs over their share; every hypothesis either within
    the interval half-width or across its O'Brien-Fleming boundary at a look; the last look reached."""
    if errors["branches"] and errors["share"] > float(proto.stopping["max_error_share"]):
        return f"errored pairs {errors['errored']} of {errors['branches']} exceed {proto.stopping['max_error_share']:.1%}"
    if not prim or any(r["ci_low"] is None for r in prim):
        return None
    h = float(proto.stopping["ci_half_width"])
    looks = plan.get("looks") or []
    n = min(r["n_pairs"] for r in prim)
    at_look = any(n >= lk for lk in looks)
    narrow = [(r["ci_high"] - r["ci_low"]) / 2 <= h + 1e-12 for r in prim]
    crossed = [at_look and r["z"] is not None and r["boundary_z"] is not None and abs(r["z"]) >= r["boundary_z"]
               for r in prim]
    if all(narrow):
        return f"interval half-width <= {h:g} at every K"
    if all(a or b for a, b in zip(narrow, crossed)):
        return "group-sequential boundary crossed (O'Brien-Fleming)"
    if looks and n >= looks[-1]:
        return f"last look reached ({looks[-1]} branches)"
    return None


def speed_matched(proto: Protocol, plan: dict, rows: list[dict]) -> list[dict]:
    """Random's at-fault rate (and TIT) at controlled's mean speed, interpolated between random's speed
    factors on the same branches, with a paired bootstrap interval."""
    out = []
    for m in proto.speed_matched:
        arms = [m.controlled, *m.random]
        by = [_by_branch(rows, a, plan["qualified"]) for a in arms]
        keys = sorted(set.intersection(*(set(b) for b in by)))
        row = {"k": m.k, "controlled_arm": m.controlled, "random_arms": list(m.random), "n_branches": len(keys)}
        if len(keys) >= 2:
            for ep, name in (("at_fault", "rate"), ("tit_s2", "tit")):
                cells = [[(b[key]["mean_speed"], float(b[key][ep] or 0.0)) for key in keys] for b in by]
                r = stats.rate_at_speed(cells[1:], reference=cells[0], paired=True)
                row.update({f"random_{name}_at_controlled_speed": r["rate"], f"{name}_difference": r["difference"],
                            f"{name}_ci_low": r["difference_ci_low"], f"{name}_ci_high": r["difference_ci_high"]})
                if ep == "at_fault":  # the cells' rates are at-fault rates (not the TIT pass's means)
                    row.update(bracketed=r["bracketed"], cells=r["cells"])
                    row["controlled_speed"] = r["reference_speed"]
                    row["controlled_rate"] = r["reference_value"]
            row.update(difference=row["rate_difference"], ci_low=row["rate_ci_low"], ci_high=row["rate_ci_high"],
                       random_rate_at_controlled_speed=row["random_rate_at_controlled_speed"])
        else:
            row.update(controlled_speed=None, random_rate_at_controlled_speed=None, difference=None, ci_low=None,
                       ci_high=None)
        out.append(row)
    return out


def _band(x: float | None, edges: list[float]) -> str:
    if x is None:
        return "unknown"
    i = int(np.searchsorted(edges, x, side="right"))
    lo = "0" if i == 0 else f"{edges[i - 1]:g}"
    return f"{lo}-{edges[i]:g}" if i < len(edges) else f">={edges[-1]:g}"


def by_criticality(proto: Protocol, plan: dict, rows: list[dict]) -> list[dict]:
    """Per criticality band (m/s^2 needed at the fork) and arm: branches, at-fault rate, mean TIT."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        if r.get("status") == "ok" and r["scenario"] in plan["qualified"]:
            groups[(_band(r.get("criticality"), proto.criticality_bands), r["arm"])].append(r)
    out = []
    for (band, arm), rs in sorted(groups.items()):
        f = sum(bool(r["at_fault"]) for r in rs)
        lo, hi = stats.wilson_interval(f, len(rs))
        out.append({"band": band, "arm": arm, "branches": len(rs), "at_fault_rate": f / len(rs),
                    "ci_low": lo, "ci_high": hi, "tit_s2_mean": float(np.mean([r["tit_s2"] or 0.0 for r in rs]))})
    return out


def coverage(proto: Protocol, plan: dict, rows: list[dict]) -> dict:
    """In-loop coverage: per arm the mean in-loop minADE of the event vehicle; per hypothesis whether the
    branch-wise coverage difference predicts the safety difference (Spearman of the ADE difference with
    the at-fault and TIT differences)."""
    arms = {}
    for arm in proto.arm_names:
        v = [r["in_loop_min_ade_m"] for r in rows if r.get("arm") == arm and r.get("status") == "ok"
             and r["scenario"] in plan["qualified"] and r.get("in_loop_min_ade_m") is not None]
        arms[arm] = {"branches": len(v), "mean_min_ade_m": float(np.mean(v)) if v else None}
    links = []
    for h in proto.hypotheses:
        m = [(x, y) for x, y in matched(rows, h.a, h.b, plan["qualified"])
             if x.get("in_loop_min_ade_m") is not None and y.get("in_loop_min_ade_m") is not None]
        row = {"hypothesis": h.name, "k": h.k, "n_pairs": len(m)}
        if len(m) >= 3:
            d_ade = [x["in_loop_min_ade_m"] - y["in_loop_min_ade_m"] for x, y in m]
            for ep in ("at_fault", "tit_s2"):
                d = [float(x[ep] or 0) - float(y[ep] or 0) for x, y in m]
                rho = sps.spearmanr(d_ade, d) if np.std(d) > 0 and np.std(d_ade) > 0 else None
                row[f"spearman_{ep}"] = None if rho is None else float(rho.statistic)
                row[f"spearman_{ep}_p"] = None if rho is None else float(rho.pvalue)
            row["ade_difference_mean"] = float(np.mean(d_ade))
        links.append(row)
    return {"arms": arms, "links": links}


def throughput(rows: list[dict], study_plan: dict | None = None, main_branches: int = 0) -> dict:
    """Branches per core-hour, the share of the arms' time in the simulator, the predictor and the planner,
    each arm's share of the arms' time, and the reference prefix's share of the tasks' time; with the
    ``study_plan``, the main branches still to run to its last look and the core-hours they take at this rate."""
    br = [r for r in rows if r.get("kind") == "branch" and r.get("status") == "ok"]
    tasks = [r for r in rows if r.get("kind") == "prefix" and r.get("status") == "ok"]
    branches = {(r.get("phase"), r["scenario"], r["episode"], r["event"]) for r in br}
    wall = sum(r.get("wall_s") or 0.0 for r in tasks)
    sim_s = sum(r.get("sim_s") or 0.0 for r in br)
    pred = sum(r["predict_s"] if "predict_s" in r else sum(r.get("predict_ms") or []) / 1e3 for r in br)
    plan = sum(r["plan_s"] if "plan_s" in r else sum(r.get("solve_ms") or []) / 1e3 for r in br)
    by_arm: dict[str, float] = defaultdict(float)
    for r in br:
        by_arm[r.get("arm")] += r.get("wall_s") or 0.0
    arms_s = sum(by_arm.values())
    rate = len(branches) / (wall / 3600) if wall else None

    def share(x: float) -> float | None:
        return round(x / arms_s, 3) if arms_s else None
    return {"branches": len(branches), "tasks": len(tasks), "core_hours": round(wall / 3600, 3),
            "branches_per_core_hour": round(rate, 1) if rate else None,
            "share_simulator": share(sim_s), "share_predictor": share(pred), "share_planner": share(plan),
            "share_other": share(arms_s - sim_s - pred - plan) if arms_s else None,
            "share_by_arm": {a: share(t) for a, t in sorted(by_arm.items(), key=lambda x: -x[1])},
            "share_prefix": round(1.0 - arms_s / wall, 3) if wall else None,
            **_to_last_look(study_plan, main_branches, rate)}


def _to_last_look(plan: dict | None, main_branches: int, per_core_hour: float | None) -> dict:
    looks = (plan or {}).get("looks") or []
    if not looks:
        return {}
    left = max(looks[-1] - main_branches, 0)
    return {"to_last_look_branches": left,
            "to_last_look_core_hours": round(left / per_core_hour, 1) if per_core_hour else None}


def verdict(proto: Protocol, plan: dict, rows: list[dict], reason: str | None = None) -> dict:
    """The stopping rule on these rows: ``branches`` (main), ``errors``, ``primary`` and ``stopped_because``
    (``reason`` when given, else the rule's own: None while the study goes on)."""
    scen = plan["qualified"]
    errors = errored_pairs([r for r in rows if r.get("phase", "main") == "main"], proto, scen)  # tasks' own rows too
    prim = primary(proto, plan, _ok(rows)) if scen else []
    stop = reason or stopping(proto, plan, prim, errors)
    for r in prim:
        r["stopped_because"] = stop
    return {"branches": errors["branches"], "errors": errors, "primary": prim, "stopped_because": stop}


def analyse(proto: Protocol, plan: dict, rows: list[dict], reason: str | None) -> dict:
    main = _ok(rows)
    scen = plan["qualified"]
    v = verdict(proto, plan, rows, reason)
    errors, prim, stop = v["errors"], v["primary"], v["stopped_because"]
    eps = proto.endpoints
    paired = {}
    for h in [*proto.hypotheses, *proto.secondary]:
        paired[h.name] = {"a": h.a, "b": h.b, eps["primary"]: binary(main, h.a, h.b, scen, eps["primary"]),
                          **{e: continuous(main, h.a, h.b, scen, e)
                             for e in [eps["key_secondary"], *eps.get("cost", []), *eps.get("surrogate", [])]}}
    arms = {}
    for arm in proto.arm_names:
        rs = [r for r in main if r.get("arm") == arm and r.get("status") == "ok" and r["scenario"] in scen]
        f = sum(bool(r["at_fault"]) for r in rs)
        lo, hi = stats.wilson_interval(f, len(rs)) if rs else (None, None)
        arms[arm] = {"mode": proto.arm(arm)["mode"], "branches": len(rs), "at_fault": f, "at_fault_rate": f / len(rs) if rs else None,
                     "ci_low": lo, "ci_high": hi,
                     **{f"{e}_mean": float(np.mean([r[e] for r in rs if r.get(e) is not None]))
                        if any(r.get(e) is not None for r in rs) else None
                        for e in ("mean_speed", "progress_m", "tit_s2", "max_drac_mps2", "min_gap_m")}}
    return {"protocol": str(proto.path), "protocol_sha256": proto.sha256, "study": proto.name,
            "question": proto.question, "plan": plan, "branches": errors["branches"], "errors": errors,
            "stopped_because": stop, "primary": prim, "speed_matched": speed_matched(proto, plan, main),
            "paired": paired, "arms": arms, "by_criticality": by_criticality(proto, plan, main),
            "coverage": coverage(proto, plan, main), "progress": progress(proto, plan, rows),
            "throughput": throughput(rows, plan, errors["branches"])}
