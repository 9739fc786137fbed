"""The metrics table: every function of the metric registry with the row fields it writes.

The registry is ``benchmarks.metrics.METRICS`` (functions of one recorded run). Each function's
fields are read from its source: the string keys of the dicts it returns, following a dict it
unpacks (``{**out, ...}``) to the function that made it (``out = ssm.ssm_metrics(...)``).
"""

from __future__ import annotations

import ast
import inspect
import textwrap


def _resolve(expr: ast.AST, fn):
    try:
        return eval(compile(ast.Expression(expr), "<metric>", "eval"), fn.__globals__)  # a dotted name
    except Exception:
        return None


def returned_keys(fn, depth: int = 3) -> list[str]:
    """String keys of the dicts ``fn`` returns (in order, without repeats)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    assigned = {t.id: node.value for node in ast.walk(tree) if isinstance(node, ast.Assign)
                for t in node.targets if isinstance(t, ast.Name)}
    keys: list[str] = []

    def from_value(value: ast.AST, level: int) -> None:
        if isinstance(value, ast.Dict):
            for k, v in zip(value.keys, value.values):
                if k is None:
                    from_value(assigned.get(v.id, v) if isinstance(v, ast.Name) else v, level)
                elif isinstance(k, ast.Constant) and isinstance(k.value, str):
                    keys.append(k.value)
        elif isinstance(value, ast.Call) and level > 0:
            target = _resolve(value.func, fn)
            if callable(target) and not isinstance(target, type):
                keys.extend(returned_keys(target, level - 1))

    for node in ast.walk(tree):
        if isinstance(node, ast.Return) and node.value is not None:
            from_value(node.value, depth)
    return list(dict.fromkeys(keys))


def _summary(fn) -> str:
    doc = inspect.getdoc(fn) or ""
    from .griffe_rst import ROLE

    first = ROLE.sub(lambda m: f"`{m.group(1)}`", doc.split("\n\n")[0].replace("\n", " "))
    return first.replace("``", "`").replace("|", "\\|")


def entries() -> list[tuple[str, object, list[str]]]:
    """(name, function, episode fields) of every registered metric, in row order: from the registry's
    declarations where a metric declares its ``fields``, else read from the function's source."""
    from benchmarks.metrics import METRICS

    out = []
    for metric in METRICS:
        fn = getattr(metric, "fn", metric)
        fields = list(getattr(metric, "fields", None) or returned_keys(fn))
        out.append((getattr(metric, "name", fn.__name__), fn, fields))
    return out


def markdown() -> str:
    """One row per registered metric, in row order."""
    lines = ["| metric | what it measures | row fields |", "|---|---|---|"]
    for name, fn, fields in entries():
        text = ", ".join(f"`{k}`" for k in fields) or "–"
        lines.append(f"| `{name}` | {_summary(fn)} | {text} |")
    return "\n".join(lines) + "\n"
