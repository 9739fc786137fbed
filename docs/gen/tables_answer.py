"""The answer to the project's question, from the primary study's ``results.json``, and the results manifest.

``answer`` reads ``results/study-primary/results.json``: a ``primary`` row per K (``k``, ``n_pairs``,
``controlled_rate``, ``random_rate``, ``difference`` = controlled − random, ``ci_low``, ``ci_high``, ``p``,
``p_holm``, ``stopped_because``; rates and differences as fractions) and a ``speed_matched`` row per K (``k``,
``controlled_speed``, ``random_rate_at_controlled_speed``, ``difference``, ``ci_low``, ``ci_high``,
``bracketed``). It says what the file holds: the final answer once every K's ``stopped_because`` is one of
the stopping rule's reasons (``benchmarks.study.analysis.RULE_REASONS``), an interim
state otherwise (a study paused by its time budget or a ``--max-branches`` cap has not reached its rule), and
which command makes the file while there is none.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from benchmarks.study.analysis import stopped_by_rule
from benchmarks.study.numbers import p_value as _p
from benchmarks.study.numbers import pct as _pct
from benchmarks.study.numbers import pts as _pts

PRIMARY_COMMAND = "prefcvae study --protocol benchmarks/protocols/primary.toml --out results/study-primary"


def _interval(row: dict) -> str:
    if row.get("difference") is None:
        return "–"
    return f"{_pts(row['difference'])} [{_pts(row.get('ci_low'))}, {_pts(row.get('ci_high'))}]"


def _verdict(row: dict, final: bool = True) -> str:
    """What one K's interval shows, in words. Before the stopping rule ends the study an interval that
    leaves out 0 is only nominal: the study looks at its data after every chunk, and only its
    group-sequential boundary (``z`` against ``boundary_z`` at a look) holds the error rate."""
    lo, hi = row.get("ci_low"), row.get("ci_high")
    if lo is None or hi is None:
        return "no interval yet"
    if hi < 0 or lo > 0:
        words = f"{'fewer' if hi < 0 else 'more'} at-fault collisions with controlled futures"
        if final:
            return words
        z, bound = row.get("z"), row.get("boundary_z")
        against = (f": |z| {abs(z):.2f} against its boundary {bound:.2f} at this look" if z is not None and bound
                   else ", before the stopping rule's first look")
        return f"nominally {words}, which an interim interval does not establish{against}"
    return f"no difference shown; the interval rules out differences beyond {100 * max(-lo, hi):.1f} points"


def _final(row: dict) -> bool:
    """Whether the study stopped by its own rule (not paused by a budget, a cap or a report-only rewrite)."""
    return stopped_by_rule(row.get("stopped_because"))


def _stopped(row: dict) -> str:
    return str(row["stopped_because"]) if _final(row) else "not yet"


def _status(rows: list[dict]) -> str:
    pairs = " and ".join(f"{r.get('n_pairs', 0):,} pairs at K = {r['k']}" for r in rows)
    if all(_final(r) for r in rows):
        reasons = "; ".join(f"K = {r['k']}: {_stopped(r)}" for r in rows)
        return f"**Final**: the study reached its stopping rule ({reasons}), with {pairs}."
    paused = {str(r["stopped_because"]) for r in rows if r.get("stopped_because") and not _final(r)
              and not str(r["stopped_because"]).startswith("not stopped")}  # a report-only rewrite paused nothing
    why = f" (paused: {'; '.join(sorted(paused))})" if paused else ""
    return (f"**Interim**: {pairs} so far; the study has not reached its stopping rule{why}, so these "
            f"intervals will narrow. `{PRIMARY_COMMAND}` resumes it.")


def answer(results: dict | None) -> str:
    """The headline (one or two sentences per K), the interim or final status and a small table."""
    if results is None:
        return ("The primary study has not committed its results yet. "
                f"`{PRIMARY_COMMAND}` runs it (and resumes it where it stopped); then "
                "`python -m docs.gen.tables` writes its answer here.\n")
    rows = sorted(results.get("primary") or [], key=lambda r: r["k"])
    if not rows:
        return f"`results/study-primary/results.json` holds no primary comparison yet (`{PRIMARY_COMMAND}`).\n"
    matched = {r["k"]: r for r in results.get("speed_matched") or []}
    out = [_status(rows), ""]
    for r in rows:
        k = r["k"]
        line = (f"- **K = {k}**: planning against {k} controlled futures, the ego collided at fault in "
                f"{_pct(r.get('controlled_rate'))} of branches, against {_pct(r.get('random_rate'))} with {k} random "
                f"futures: {_interval(r)} points (95 % CI), {_p_is(r.get('p'))}{_holm(r)}, "
                f"{r.get('n_pairs', 0):,} pairs; {_verdict(r, _final(r))}.")
        m = matched.get(k)
        if m is not None and m.get("difference") is not None:
            extrapolated = ", extrapolated beyond random's speeds" if m.get("bracketed") is False else ""
            line += (f" At equal caution (random's rate at controlled's mean speed, "
                     f"{m['controlled_speed']:.1f} m/s{extrapolated}: "
                     f"{_pct(m.get('random_rate_at_controlled_speed'))}) the "
                     f"difference is {_interval(m)} points; {_verdict(m, _final(r))}.")
        out.append(line)
    out += ["", "| K | pairs | controlled | random | controlled − random, points [95 % CI] | p | p (Holm) | "
            "at equal caution, points [95 % CI] | stopped because |", "|---:|---:|---:|---:|---|---:|---:|---|---|"]
    for r in rows:
        m = matched.get(r["k"], {})
        out.append(f"| {r['k']} | {r.get('n_pairs', 0):,} | {_pct(r.get('controlled_rate'))} | "
                   f"{_pct(r.get('random_rate'))} | {_interval(r)} | {_p(r.get('p'))} | {_p(r.get('p_holm'))} | "
                   f"{_interval(m)} | {_stopped(r)} |")
    if results.get("protocol_sha256"):
        protocol = results.get("protocol") or "benchmarks/protocols/primary.toml"
        out += ["", f"Protocol `{protocol}`, SHA-256 `{results['protocol_sha256'][:16]}…`."]
    return "\n".join(out) + "\n"


def _holm(row: dict) -> str:
    """`` (Holm 0.824)``: the p value adjusted over the primary comparisons, where the file has it."""
    return "" if row.get("p_holm") is None else f" (Holm {_p(row['p_holm'])})"


def _p_is(p: float | None) -> str:
    """``p = 0.412`` or ``p < 0.001`` for a sentence."""
    text = _p(p)
    return "p –" if p is None else ("p " if text.startswith("<") else "p = ") + text


# ---------------------------------------------------------------------------------------------- the manifest


def committed_files(folder: Path) -> list[Path]:
    """The files under ``folder`` that git tracks (a run still writing there is not a result yet); every file
    under it outside a git checkout."""
    try:
        out = subprocess.run(["git", "ls-files", "--cached", "-z", "--", "."], cwd=folder, capture_output=True,
                             text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return sorted(p for p in folder.rglob("*") if p.is_file())
    return sorted(folder / name for name in out.split("\0") if name and (folder / name).is_file())


def _files(root: Path, entry: dict) -> list[Path]:
    """The committed files an entry covers: itself, or every file under its folder (``path`` ending in ``/``)."""
    path = root / entry["path"]
    if entry["path"].endswith("/"):
        return committed_files(path) if path.is_dir() else []
    return [path] if path in committed_files(path.parent) else []


def _recorded_commit(folder: Path) -> str | None:
    """The commit a run folder's ``results.json`` recorded (``config.versions.git_commit``), if any."""
    try:
        return json.loads((folder / "results.json").read_text())["config"]["versions"]["git_commit"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _size(n: int) -> str:
    return f"{n / 1e6:.2f} MB" if n >= 100_000 else f"{n / 1e3:.1f} kB"


def _manifest(manifest: dict, root: Path, commits: bool) -> str:
    head = ["result", "holds", "command"] + (["commit"] if commits else []) + ["planner revision", "predictor",
                                                                                 "measured on", "files (size)"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    total = count = 0
    for e in manifest["entries"]:
        files = _files(root, e)
        sizes = [(p.relative_to(root / e["path"]).as_posix() if e["path"].endswith("/") else p.name,
                  p.stat().st_size) for p in files]
        total += sum(n for _, n in sizes)
        count += len(sizes)
        listed = ", ".join(f"`{name}` ({_size(n)})" for name, n in sizes) or "not committed yet"
        cells = [f"`{e['path']}`", e["holds"], f"`{e['command']}`"]
        if commits:
            commit, source = e.get("commit") or _recorded_commit(root / e["path"]), e.get("commit_from", "recorded")
            cells.append(f"`{commit[:10]}` ({source})" if commit else "–")
        cells += [str(e.get("planner_revision") or "–"), e.get("predictor") or "–", e.get("hardware") or "–", listed]
        out.append("| " + " | ".join(cells) + " |")
    out += ["", f"{count} files, {_size(total)} in all."]
    return "\n".join(out) + "\n"


def manifest_table(manifest: dict, root: Path) -> str:
    """``results/MANIFEST.md``'s table: every result set with its command, commit, revisions and file sizes."""
    return _manifest(manifest, root, commits=True)


def files_table(manifest: dict, root: Path) -> str:
    """The same for the documentation's results page, without the commits (they are in the manifest)."""
    return _manifest(manifest, root, commits=False)
