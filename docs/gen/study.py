"""The results page's study sections, from the files a run left under ``results/`` (read at build time).

* ``study_markdown``: the primary study (``results/study-primary/results.json``): its answer as
  :func:`benchmarks.study.study_report.answer` words it, what the pilot fixed, the primary table with its
  strata, safety at equal caution, the secondary cells, the arms, throughput and the figures;
* ``discordance_markdown``: whole episodes against event branches
  (``results/discordance/discordance.json``), with the command that made it.

A file that is not there yet gives "not yet run" and the command that makes it. A figure is linked only
when its file exists (``gen.figures`` serves it), so the strict build passes before a run has written it.
Links are relative to a page one folder below the docs root (``docs/results/``).
"""

from __future__ import annotations

import json
from pathlib import Path

from benchmarks.study.numbers import num
from benchmarks.study.numbers import p_value as _p
from benchmarks.study.numbers import pct as _pct
from benchmarks.study.numbers import pts as _pts
from benchmarks.study.stats import wilson_interval

from .figures import RESULTS, site_path

STUDY = "study-primary"
STUDY_COMMAND = f"prefcvae study --protocol benchmarks/protocols/primary.toml --out results/{STUDY}"
DISCORDANCE = "discordance"
DISCORDANCE_ARGS = {"scenario": "braking", "k": 3, "episodes": 40, "duration": 20, "seed": 0}
STUDY_FIGURES = (
    ("forest.png", "paired differences, controlled minus random (and the secondary cells), per scenario and "
                   "pooled, for at-fault collisions and TIT, with 95 % intervals"),
    ("at_fault_by_criticality.png", "each arm's at-fault rate per criticality band at the fork"),
    ("coverage_vs_safety.png", "each arm's in-loop minADE of the event vehicle against its at-fault rate"),
    ("safety_vs_speed.png", "each arm's at-fault rate against its mean speed: random at two speed factors "
                            "traces its frontier, the oracle is the ideal corner"),
    ("progress.png", "each primary difference and its 95 % interval as the main run grew, and the interval's "
                     "half-width against the stopping rule's target, with the looks"),
)


def _load(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except json.JSONDecodeError as e:  # a run rewrites its files atomically; a torn file is a real error
        raise ValueError(f"{path}: not JSON ({e.msg}, line {e.lineno})") from None


def _ci(row: dict, fmt=_pts, prefix: str = "") -> str:
    d = row.get(f"{prefix}difference")
    if d is None:
        return "–"
    return f"{fmt(d)} [{fmt(row.get(f'{prefix}ci_low'))}, {fmt(row.get(f'{prefix}ci_high'))}]"


def _figure(results: Path, folder: str, name: str, alt: str) -> str | None:
    path = results / folder / name
    return f"![{alt}](../{site_path(path, results)})" if path.is_file() else None


def _not_yet(what: str, command: str) -> str:
    return f"**Not yet run.** {what} appears here once its file is written: `{command}`.\n"


# ------------------------------------------------------------------------------------------------ the study


def _primary(rows: list[dict]) -> list[str]:
    out = ["| K | pairs | controlled | random | controlled − random, points [95 % CI] | p exact McNemar / Holm | "
           "z / boundary at the look |", "|---:|---:|---:|---:|---|---:|---:|"]
    for r in rows:
        out.append(f"| {r['k']} | {r.get('n_pairs', 0):,} | {_pct(r.get('controlled_rate'))} | "
                   f"{_pct(r.get('random_rate'))} | {_ci(r)} | {_p(r.get('p'))} / {_p(r.get('p_holm'))} | "
                   f"{num(r.get('z'), 2)} / {num(r.get('boundary_z'), 2)} |")
    reasons = sorted({str(r["stopped_because"]) for r in rows if r.get("stopped_because")})
    out += ["", f"Stopped because: {'; '.join(reasons)}." if reasons else "The stopping rule has not ended it yet."]
    strata = [(r["k"], s) for r in rows for s in r.get("strata") or []]
    if strata:
        out += ["", "Per scenario (the strata of the pooled difference):", "",
                "| K | scenario | weight | pairs | controlled | random | difference, points [95 % CI] | p |",
                "|---:|---|---:|---:|---:|---:|---|---:|"]
        out += [f"| {k} | `{s['stratum']}` | {num(s.get('weight'), 2)} | {s.get('n_pairs', 0):,} | "
                f"{_pct(s.get('a_rate'))} | {_pct(s.get('b_rate'))} | {_ci(s)} | {_p(s.get('p'))} |"
                for k, s in strata]
    return out


def _speed_matched(rows: list[dict]) -> list[str]:
    out = ["| K | branches | controlled's mean speed (m/s) | controlled | random at that speed | "
           "difference, points [95 % CI] | TIT difference, s² [95 % CI] | bracketed |",
           "|---:|---:|---:|---:|---:|---|---|---|"]
    for m in rows:
        bracketed = {True: "yes", False: "no: extrapolated"}.get(m.get("bracketed"), "–")
        out.append(f"| {m['k']} | {m.get('n_branches', 0):,} | {num(m.get('controlled_speed'), 1)} | "
                   f"{_pct(m.get('controlled_rate'))} | {_pct(m.get('random_rate_at_controlled_speed'))} | "
                   f"{_ci(m)} | {_ci(m, lambda x: num(x, 3, True), 'tit_')} | {bracketed} |")
    return out


def _paired(paired: dict) -> list[str]:
    out = ["| comparison (A − B) | pairs | at fault, points [95 % CI] | TIT, s² [95 % CI] | p (Wilcoxon) | "
           "mean speed, m/s | progress, m |", "|---|---:|---|---|---:|---:|---:|"]
    for name, c in paired.items():
        b, t = c.get("at_fault", {}), c.get("tit_s2", {})
        out.append(f"| {name} (`{c['a']}` − `{c['b']}`) | {b.get('n_pairs', 0):,} | {_ci(b)} | "
                   f"{_ci(t, lambda x: num(x, 3, True))} | {_p(t.get('p'))} | "
                   f"{num(c.get('mean_speed', {}).get('difference'), 2, True)} | "
                   f"{num(c.get('progress_m', {}).get('difference'), 1, True)} |")
    return out


def _arms(arms: dict, coverage: dict) -> list[str]:
    out = ["| arm | mode | branches | at fault [95 % CI] | mean speed, m/s | TIT mean, s² | in-loop minADE, m |",
           "|---|---|---:|---|---:|---:|---:|"]
    for name, a in arms.items():
        rate = f"{_pct(a.get('at_fault_rate'))} [{_pct(a.get('ci_low'))}, {_pct(a.get('ci_high'))}]"
        out.append(f"| `{name}` | {a.get('mode', '–')} | {a.get('branches', 0):,} | {rate} | "
                   f"{num(a.get('mean_speed_mean'), 2)} | {num(a.get('tit_s2_mean'), 3)} | "
                   f"{num(coverage.get(name, {}).get('mean_min_ade_m'), 2)} |")
    return out


def study_markdown(results_dir: Path = RESULTS) -> str:
    """The primary study's section of the results page (see the module docstring)."""
    from benchmarks.study.study_report import answer

    results = _load(results_dir / STUDY / "results.json")
    if results is None:
        return _not_yet("The primary study", STUDY_COMMAND)
    plan, errors = results.get("plan") or {}, results.get("errors") or {}
    sha = results.get("protocol_sha256") or ""
    text = answer(results)
    out = [f"**Answer.** {text[:1].upper()}{text[1:]}", "",
           f"Protocol `{results.get('protocol')}` (SHA-256 `{sha[:16]}…`). The pilot qualified "
           f"{', '.join(f'`{s}`' for s in plan.get('qualified') or []) or 'no scenario'} and sized the main run "
           f"at {plan.get('target_branches') or '–'} branches, with looks at {plan.get('looks') or '–'}. "
           f"{results.get('branches', 0):,} main branches so far; errored pairs {errors.get('errored', 0)} "
           f"({_pct(errors.get('share'))}). `{STUDY_COMMAND}` resumes it.", ""]
    cands = plan.get("candidates") or {}
    if cands:
        out += ["The pilot's qualification of the candidates (the protocol's rule on its random and oracle arms):",
                "",
                "| candidate | pilot branches | random | oracle | qualified |", "|---|---:|---:|---:|---|"]
        out += [f"| `{s}` | {c.get('branches', 0)} | {_pct(c.get('random_rate'))} | {_pct(c.get('oracle_rate'))} | "
                f"{'yes' if c.get('qualified') else 'no'} |" for s, c in cands.items()]
        out.append("")
    out += ["#### Primary: at-fault collision per branch", "", *_primary(results.get("primary") or []), ""]
    out += ["#### Safety at equal caution", "",
            "Controlled against random interpolated at controlled's mean speed, from random's cells at two "
            "speed factors on the same branches (paired bootstrap interval):", "",
            *_speed_matched(results.get("speed_matched") or []), ""]
    if results.get("paired"):
        out += ["#### Every paired comparison, safety next to its cost", "", *_paired(results["paired"]), ""]
    if results.get("arms"):
        out += ["#### The arms", "", *_arms(results["arms"], (results.get("coverage") or {}).get("arms") or {}), ""]
    tp = results.get("throughput") or {}
    if tp.get("branches"):
        said = [f"Throughput: {tp['branches']:,} branches in {tp.get('core_hours')} core-hours, "
                f"{tp.get('branches_per_core_hour')} branches per core-hour; of the arms' time, the simulator "
                f"{_pct(tp.get('share_simulator'))}, the predictor {_pct(tp.get('share_predictor'))}, the planner "
                f"{_pct(tp.get('share_planner'))}, the rest {_pct(tp.get('share_other'))} (pilot included)."]
        costliest = next(iter((tp.get("share_by_arm") or {}).items()), None)
        if costliest:
            said.append(f"The costliest arm is `{costliest[0]}`, with {_pct(costliest[1])} of the arms' time.")
        if tp.get("to_last_look_branches"):
            said.append(f"To the stopping rule's last look: {tp['to_last_look_branches']:,} main branches, about "
                        f"{tp.get('to_last_look_core_hours')} core-hours at this rate.")
        out += [" ".join(said), ""]
    figures = [f for f in (_figure(results_dir, STUDY, n, alt) for n, alt in STUDY_FIGURES) if f]
    out += [x for f in figures for x in (f, "")]
    return "\n".join(out).rstrip() + "\n"


# ------------------------------------------------------------------------------------------ the discordance


def discordance_command(r: dict | None = None) -> str:
    """The command that made (or makes) ``results/discordance/``, from the file's own settings."""
    a = dict(DISCORDANCE_ARGS)
    if r is not None:
        a.update(scenario=r["scenario"], k=r["k"], episodes=r["episodes"], duration=r["duration_s"], seed=r["seed"])
    seed = f" --seed {a['seed']}" if a["seed"] else ""
    return (f"python -m benchmarks.research.discordance --scenario {a['scenario']} --k {a['k']} "
            f"--episodes {a['episodes']} --duration {a['duration']:g}{seed} --out results/{DISCORDANCE}")


def discordance_markdown(results_dir: Path = RESULTS) -> str:
    """Discordant controlled–random pairs in whole episodes, in branches and in branches on another CPU path."""
    r = _load(results_dir / DISCORDANCE / "discordance.json")
    if r is None:
        return _not_yet("The discordance measurement", discordance_command())
    env = " ".join(f"{k}={v}" for k, v in (r.get("other_cpu_path") or {}).items())

    def row(name: str, s: dict) -> str:
        lo, hi = wilson_interval(s["discordant"], s["pairs"]) if s["pairs"] else (None, None)
        return f"| {name} | {s['pairs']} | {s['discordant']} | {_pct(s['share'])} [{_pct(lo)}, {_pct(hi)}] |"

    flip = r["branch_outcomes_flipped"]
    out = [f"`{discordance_command(r)}`: `controlled` against `random` at K = {r['k']} on `{r['scenario']}`, "
           f"{r['episodes']} episode seeds of {r['duration_s']:g} s.", "",
           "| design | pairs | discordant pairs | share [95 % Wilson interval] |", "|---|---:|---:|---:|",
           row(f"whole episodes ({r['duration_s']:g} s)", r["whole_episodes"]),
           row("event branches", r["branches_default"]),
           row(f"event branches, `{env}`", r["branches_other_cpu_path"]), "",
           f"Branch outcomes (one arm, one branch) that differ between the two CPU code paths: {flip['flipped']} of "
           f"{flip['outcomes']} ({_pct(flip['share'])}). That share is rounding, not the prediction mode: the part of "
           "a design's discordance that no sampler can be credited with.", ""]
    fig = _figure(results_dir, DISCORDANCE, "discordance.png", "share of discordant controlled-random pairs: whole "
                  "episodes, event branches, and event branches on another CPU code path")
    return "\n".join(out + ([fig, ""] if fig else [])).rstrip() + "\n"
