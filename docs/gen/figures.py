"""Where the result figures appear on the site: one rule, read by the hook and by the generated sections.

The figures live under ``results/`` beside the results that made them. The site serves them under
``figures/``: the files of ``results/figures/`` as ``figures/<name>``, and every PNG of another result
folder with its folder (``results/<folder>/<name>.png`` as ``figures/<folder>/<name>.png``).
"""

from __future__ import annotations

from pathlib import Path

RESULTS = Path(__file__).resolve().parents[2] / "results"


def site_path(path: Path, results: Path = RESULTS) -> str:
    """The site path of a figure file under ``results`` (relative to the docs root)."""
    rel = Path(path).relative_to(results)
    if rel.parts[0] == "figures":
        rel = Path(*rel.parts[1:])
    return f"figures/{rel.as_posix()}"


def figure_uris(results: Path = RESULTS) -> dict[str, Path]:
    """Site path -> file, for every figure under ``results`` that the site serves."""
    out: dict[str, Path] = {}
    if (results / "figures").is_dir():
        out.update({site_path(p, results): p for p in sorted((results / "figures").iterdir()) if p.is_file()})
    for path in sorted(results.rglob("*.png")) if results.is_dir() else []:
        if path.relative_to(results).parts[0] != "figures" and path.is_file():
            out.setdefault(site_path(path, results), path)
    return out
