"""The product speaks of itself only: no development history in the tracked text or the file names.

Every text file that git tracks (or would track: new files not ignored) is searched for the words of a
development diary (``WORDS``: the word for a working sitting, the phrase for the computer a run happened on,
tracker numbers and the tracker's possessive), and for commit hashes used as names (7 to 40 hex digits that
begin a commit of this repository). Files under ``results/`` may name commits: the manifest's commit column and
the runs' own provenance (``config.versions.git_commit``, ``--baseline-rev`` commands) are records, not prose.
pytest's fixture scope of the same name as a working sitting is its API, and is not counted. The words are
spelled apart here so that this file passes its own test.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SITTING, MACHINE, TRACKER = "ses" + "sion", "this" + " machine", "iss" + "ue"
WORDS = {
    "a sitting": re.compile(rf"\b{SITTING}s?\b", re.I),
    "the computer it ran on": re.compile(MACHINE.replace(" ", r"\s+"), re.I),
    "a tracker number": re.compile(rf"\b{TRACKER}s?[ _#-]?\d+", re.I),
    "the tracker's possessive": re.compile(rf"\bthe (?:\w+ )?{TRACKER}'s\b", re.I),
}
API = re.compile(rf"""scope=["']{SITTING}["']""")  # pytest.fixture(scope=...)
HEX = re.compile(r"\b[0-9a-f]{7,40}\b")
RECORDS = ("results/",)  # may name commits (see the module docstring)
NAME_TAGS = re.compile(  # a sitting, a tracker number, a revision tag (rev6, revision-2) or a sitting tag (s21)
    rf"{SITTING}|{TRACKER}[-_ ]?\d|(?:^|[-_/.])rev(?:ision)?[-_]?\d|(?:^|[-_/.])s\d\d(?:$|[-_/.])", re.I)


def _git(*args: str) -> list[str]:
    try:
        out = subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [line for line in out.split("\0" if "-z" in args else "\n") if line]


def _files() -> list[str]:
    return _git("ls-files", "--cached", "--others", "--exclude-standard", "-z")


def _commit_prefixes() -> set[str]:
    """Every 7- to 40-digit prefix of every commit of the repository (all that a clone holds)."""
    return {c[:n] for c in _git("rev-list", "--all") for n in range(7, 41)}


def _text(path: Path) -> str | None:
    """A file's text; None for a binary file, a link, or a run's output still growing past 5 MB."""
    if path.is_symlink() or not path.is_file() or path.stat().st_size > 5e6:
        return None
    data = path.read_bytes()
    if b"\0" in data[:8192]:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def test_no_development_history_in_tracked_text():
    prefixes = _commit_prefixes()
    found = []
    for name in _files():
        text = _text(REPO / name)
        if text is None:
            continue
        records = name.startswith(RECORDS)
        for number, line in enumerate(text.splitlines(), 1):
            clean = API.sub("", line)
            hits = [what for what, pattern in WORDS.items() if pattern.search(clean)]
            if not records:
                hits += [f"commit {h}" for h in HEX.findall(line) if h in prefixes]
            found += [f"{name}:{number}: {what}: {line.strip()[:120]}" for what in hits]
    assert not found, f"{len(found)} line(s) speak of the project's history:\n" + "\n".join(found[:80])


def test_no_file_name_holds_a_history_tag():
    tagged = [name for name in _files() if NAME_TAGS.search(name)]
    assert not tagged, f"file names with a sitting, issue or revision tag: {tagged}"


@pytest.mark.parametrize("line, caught", [
    (f"3 min on {SITTING} 21's machine", True),
    (f"What it finds, on {MACHINE.title().replace(' ', '  ')}", True),
    (f"links to docs/benchmarks/{TRACKER}15-command", True),
    (f"the planner {TRACKER}'s targets", True),
    (f'@pytest.fixture(scope="{SITTING}")', False),
    ("subprocess.Popen(cmd, start_new_" + SITTING + "=True)", False),
    (f"a known {TRACKER} with wide lanes; t{TRACKER} 15", False),
])
def test_the_words_are_caught_and_the_api_is_not(line, caught):
    clean = API.sub("", line)
    assert any(p.search(clean) for p in WORDS.values()) == caught


def test_a_commit_of_this_repository_is_caught_and_other_hex_is_not():
    head = _git("rev-parse", "HEAD")[0]
    prefixes = _commit_prefixes()
    assert head[:7] in prefixes and head in prefixes
    assert [h for h in HEX.findall(f"the planner of {head[:7]}, colour #ffaa00, 0xdeadbeefcafe") if h in prefixes] \
        == [head[:7]]
    assert NAME_TAGS.search(f"docs/benchmarks/{TRACKER}15-command/results.json")
    assert NAME_TAGS.search("docs/benchmarks/rescue-skip-ab/rev6_seed3_results.json")
    assert NAME_TAGS.search("docs/benchmarks/mpc_speed_s20_run1.json")
    assert not NAME_TAGS.search("results/planner/recorded-problems-run1.json")
