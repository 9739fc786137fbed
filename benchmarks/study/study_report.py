"""``results.md`` of a branched study: the answer first, then the tables behind it, from its results object."""

from __future__ import annotations

from benchmarks.study.analysis import stopped_by_rule
from benchmarks.study.numbers import num, p_value


def answer(results: dict) -> str:
    """One or two sentences: direction, size, interval and p of the primary comparisons, and at equal caution."""
    parts = []
    for r in results["primary"]:
        if r["difference"] is None:
            continue
        verdict = ("fewer" if r["ci_high"] < 0 else "more" if r["ci_low"] > 0 else "no clearly different number of")
        if verdict != "no clearly different number of" and not stopped_by_rule(results["stopped_because"]):
            verdict = f"nominally {verdict} (an interim interval, not a finding)"
        parts.append(f"at K = {r['k']} controlled futures gave {verdict} at-fault collisions than random ones: "
                     f"{r['controlled_rate']:.1%} vs {r['random_rate']:.1%}, difference {r['difference']:+.3f} "
                     f"[{r['ci_low']:+.3f}, {r['ci_high']:+.3f}], Holm p {p_value(r['p_holm'])} ({r['n_pairs']} paired branches)")
    if not parts:
        return "No paired branches yet."
    text = "; ".join(parts) + "."
    sm = [m for m in results["speed_matched"] if m.get("difference") is not None]
    if sm:
        text += " At the same caution (random interpolated at controlled's mean speed): " + "; ".join(
            f"K = {m['k']} {m['difference']:+.3f} [{m['ci_low']:+.3f}, {m['ci_high']:+.3f}] at "
            f"{m['controlled_speed']:.1f} m/s" for m in sm) + "."
    stop = results["stopped_because"]
    text += f" {'Stopped: ' + stop if stop else 'Interim: the stopping rule is not reached yet'}."
    return text


def markdown(results: dict) -> str:
    plan = results["plan"]
    lines = [f"# Study `{results['study']}`", "", results.get("question", ""), "",
             f"Protocol `{results['protocol']}` (sha256 `{results['protocol_sha256'][:16]}`).", "",
             "**Answer.** " + answer(results), "",
             f"Scenarios (qualified by the pilot): {', '.join(plan['qualified']) or 'none'}; "
             f"{results['branches']} main branches; the stopping rule's branch count {plan.get('target_branches')}, "
             f"looks at {plan.get('looks')}; errored pairs {results['errors']['errored']} "
             f"({results['errors']['share']:.2%}).", "",
             "## Primary: at-fault collision per branch, controlled minus random", "",
             "| K | pairs | controlled | random | difference [95 % CI] | p (McNemar) | p (Holm) | z | boundary |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in results["primary"]:
        lines.append(f"| {r['k']} | {r['n_pairs']} | {num(r['controlled_rate'])} | {num(r['random_rate'])} | "
                     f"{num(r['difference'], sign=True)} [{num(r['ci_low'], sign=True)}, {num(r['ci_high'], sign=True)}] | "
                     f"{p_value(r['p'])} | {p_value(r.get('p_holm'))} | {num(r['z'], 2)} | {num(r['boundary_z'], 2)} |")
    lines += ["", "## Safety at equal caution", "",
              "| K | branches | controlled speed (m/s) | controlled rate | random rate at that speed | difference [95 % CI] | bracketed |",
              "|---|---|---|---|---|---|---|"]
    for m in results["speed_matched"]:
        lines.append(f"| {m['k']} | {m['n_branches']} | {num(m.get('controlled_speed'), 2)} | {num(m.get('controlled_rate'))} | "
                     f"{num(m.get('random_rate_at_controlled_speed'))} | {num(m.get('difference'), sign=True)} "
                     f"[{num(m.get('ci_low'), sign=True)}, {num(m.get('ci_high'), sign=True)}] | {m.get('bracketed', '–')} |")
    lines += ["", "## Paired comparisons (A minus B): safety next to cost", "",
              "| comparison | at fault [95 % CI] | TIT s^2 [95 % CI], p | mean speed m/s | progress m |",
              "|---|---|---|---|---|"]
    for name, c in results["paired"].items():
        b, t = c["at_fault"], c["tit_s2"]
        sp, pr = c.get("mean_speed", {}), c.get("progress_m", {})
        lines.append(f"| {name} ({c['a']} - {c['b']}) | {num(b['difference'], sign=True)} [{num(b['ci_low'], sign=True)}, "
                     f"{num(b['ci_high'], sign=True)}] | {num(t['difference'], sign=True)} [{num(t['ci_low'], sign=True)}, "
                     f"{num(t['ci_high'], sign=True)}], {p_value(t['p'])} | {num(sp.get('difference'), 2, True)} | "
                     f"{num(pr.get('difference'), 1, True)} |")
    lines += ["", "## Arms", "", "| arm | branches | at-fault rate [95 % CI] | mean speed | TIT mean | in-loop minADE m |",
              "|---|---|---|---|---|---|"]
    cov = results["coverage"]["arms"]
    for arm, a in results["arms"].items():
        lines.append(f"| {arm} | {a['branches']} | {num(a['at_fault_rate'])} [{num(a['ci_low'])}, {num(a['ci_high'])}] | "
                     f"{num(a['mean_speed_mean'], 2)} | {num(a['tit_s2_mean'])} | {num(cov.get(arm, {}).get('mean_min_ade_m'), 2)} |")
    lines += ["", "## By criticality at the fork (m/s^2 the ego needs)", "", "| band | arm | branches | at-fault rate | TIT mean |",
              "|---|---|---|---|---|"]
    lines += [f"| {r['band']} | {r['arm']} | {r['branches']} | {num(r['at_fault_rate'])} | {num(r['tit_s2_mean'])} |"
              for r in results["by_criticality"]]
    lines += ["", "## Does in-loop coverage predict safety? (branch-wise Spearman, A - B)", "",
              "| hypothesis | pairs | minADE difference m | rho with at-fault difference | rho with TIT difference |",
              "|---|---|---|---|---|"]
    lines += [f"| {r['hypothesis']} | {r['n_pairs']} | {num(r.get('ade_difference_mean'), 2, True)} | "
              f"{num(r.get('spearman_at_fault'), 2)} | {num(r.get('spearman_tit_s2'), 2)} |" for r in results["coverage"]["links"]]
    tp = results["throughput"]
    lines += ["", "## Throughput", "",
              f"{tp['branches']} branches in {tp['tasks']} episode seeds, {tp['core_hours']} core-hours: "
              f"{tp['branches_per_core_hour']} branches per core-hour; time in the simulator {num(tp['share_simulator'], 2)}, "
              f"the predictor {num(tp['share_predictor'], 2)}, the planner {num(tp['share_planner'], 2)}, "
              f"other {num(tp['share_other'], 2)} (all phases).", ""]
    if tp.get("share_by_arm"):
        lines += ["Each arm's share of the arms' time: " + ", ".join(
            f"{a} {num(v, 2)}" for a, v in tp["share_by_arm"].items()) +
            f"; the reference prefix takes {num(tp.get('share_prefix'), 2)} of the tasks' time.", ""]
    if tp.get("to_last_look_branches"):
        lines += [f"To the last look: {tp['to_last_look_branches']} main branches, about "
                  f"{num(tp.get('to_last_look_core_hours'), 1)} core-hours at this rate.", ""]
    return "\n".join(lines)
