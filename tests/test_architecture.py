"""The layering of the packages, checked on the source: arrows point one way, no import circles,
and each prediction mode is spelled only where it is defined.

    common  <-  predictor, planner, sim  <-  benchmarks

``common`` imports no project package; ``predictor``, ``planner`` and ``sim`` import only
``common`` (and themselves); ``benchmarks`` may import anything. Every import counts,
including those inside functions.
"""

from __future__ import annotations

import ast
import tokenize
from pathlib import Path

import pytest

from common.modes import NAMES, Mode

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("common", "predictor", "planner", "sim", "benchmarks")
ALLOWED = {
    "common": {"common"},
    "predictor": {"common", "predictor"},
    "planner": {"common", "planner"},
    "sim": {"common", "sim"},
    "benchmarks": set(PACKAGES),
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _sources() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py")}


def _imports(name: str, path: Path, modules: set[str]) -> set[str]:
    """Project modules that ``name`` imports (``from pkg import mod`` resolves to the module if there is one)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod for a in node.names]
        for t in targets:
            while t and t not in modules:  # a name inside a module: the module itself
                t = t.rpartition(".")[0]
            if t and t != name:
                out.add(t)
    return out


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    src = _sources()
    return {m: _imports(m, p, set(src)) for m, p in src.items()}


def test_packages_import_only_what_lies_below_them(graph):
    bad = [f"{m} imports {t}" for m, deps in graph.items() for t in sorted(deps)
           if t.split(".")[0] not in ALLOWED[m.split(".")[0]]]
    assert not bad, "\n".join(bad)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circle(graph):
    # a package's __init__ importing its own submodules is not a circle of the layering
    inner = {m: {t for t in deps if not (m.count(".") == 0 and t.startswith(m + "."))} for m, deps in graph.items()}
    assert _cycles(inner) == []


def test_the_cycle_finder_finds_a_circle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


# "mode" is also a field name ("mode": ...) and a Beta fit's mode, so the check covers the other names
SPELLED = set(NAMES) - {Mode.MODE.value}


def test_mode_names_are_spelled_only_in_their_definition():
    found = []
    for name, path in _sources().items():
        if name == "common.modes":
            continue
        with tokenize.open(path) as fh:
            for tok in tokenize.generate_tokens(fh.readline):
                if tok.type == tokenize.STRING:
                    try:
                        value = ast.literal_eval(tok.string)
                    except (ValueError, SyntaxError):
                        continue
                    if value in SPELLED:
                        found.append(f"{path.relative_to(REPO)}:{tok.start[0]}: {tok.string}")
    assert not found, "\n".join(found)
