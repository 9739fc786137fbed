"""The planner configuration reference: every ``PlannerConfig`` field with its type, default, unit and meaning.

The rows come from ``planner.config_reference()`` when the planner provides it (rows of group,
name, type, default, unit, meaning). Otherwise they are read from the dataclass itself:
``dataclasses.fields`` for names, types and defaults (nested dataclasses become groups), and the
comments beside and above each field in its source for the meaning (a leading unit such as
``m/s^2`` becomes the unit).
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import io
import re
import tokenize
from collections.abc import Mapping

COLUMNS = ("group", "name", "type", "default", "unit", "meaning")
OPTIONAL = ("allowed",)  # shown when the planner's rows carry it
_UNIT = re.compile(r"^(m/s\^[23]|m/s|rad/s|rad|ms|m|s)(?=[\s,;:.)]|$)")


def _field_comments(cls: type) -> dict[str, str]:
    """field name -> the comment lines above it (since the previous field) and the one beside it."""
    source = inspect.getsource(cls)
    comments: dict[int, str] = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = tok.string.lstrip("#").strip()
    body = ast.parse(source).body[0].body
    out, previous_end = {}, body[0].lineno - 1 if body else 0
    for node in body:
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            above = [comments[n] for n in range(previous_end + 1, node.lineno) if n in comments]
            beside = comments.get(node.end_lineno, "") if node.end_lineno in comments else ""
            out[node.target.id] = " ".join([*above, beside]).strip()
        previous_end = node.end_lineno
    return out


def _default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _type_name(t) -> str:
    return t if isinstance(t, str) else getattr(t, "__name__", str(t))


def _rows_from_fields(cls: type, group: str = "") -> list[dict]:
    comments = _field_comments(cls)
    rows = []
    for f in dataclasses.fields(cls):
        default = _default(f)
        if dataclasses.is_dataclass(default):
            rows += _rows_from_fields(type(default), f.name if not group else f"{group}.{f.name}")
            continue
        meaning = comments.get(f.name, "")
        unit = ""
        m = _UNIT.match(meaning)
        if m:
            unit = m.group(1)
        rows.append({"group": group or "planner", "name": f"{group}.{f.name}" if group else f.name,
                     "type": _type_name(f.type), "default": default, "unit": unit, "meaning": meaning})
    return rows


def _normalise(row) -> dict:
    if isinstance(row, Mapping):
        return {c: row.get(c, "") for c in COLUMNS + OPTIONAL}
    if all(hasattr(row, c) for c in COLUMNS):
        return {c: getattr(row, c, "") for c in COLUMNS + OPTIONAL}
    return dict(zip(COLUMNS + OPTIONAL, row))


def rows() -> list[dict]:
    """One dict per field: group, name, type, default, unit, meaning."""
    import planner

    reference = getattr(planner, "config_reference", None)
    if reference is not None:
        return [_normalise(r) for r in reference()]
    from planner.types import PlannerConfig

    return _rows_from_fields(PlannerConfig)


def source() -> str:
    """Where the rows came from, for the page."""
    import planner

    return "planner.config_reference()" if hasattr(planner, "config_reference") else "planner.types.PlannerConfig"


def _cell(value) -> str:
    text = str(value).replace("|", "\\|").replace("\n", " ")
    return text


def _code(value) -> str:
    text = repr(value) if not isinstance(value, str) or value == "" else f'"{value}"'
    if isinstance(value, str) and value == "":
        text = '""'
    return "`" + text.replace("|", "\\|") + "`"


def markdown() -> str:
    """One table per group, fields in the dataclass's order."""
    groups: dict[str, list[dict]] = {}
    table = rows()
    for row in table:
        groups.setdefault(str(row["group"]) or "planner", []).append(row)
    allowed = any(r.get("allowed") for r in table)
    parts = []
    for group, members in groups.items():
        if len(groups) > 1:
            parts.append(f"### {group}\n")
        parts.append("| field | type | default | unit | " + ("allowed | " if allowed else "") + "meaning |")
        parts.append("|---|---|---|---|" + ("---|" if allowed else "") + "---|")
        for r in members:
            extra = f"{_cell(r.get('allowed') or '–')} | " if allowed else ""
            parts.append(f"| `{r['name']}` | `{_cell(r['type'])}` | {_code(r['default'])} | {_cell(r['unit']) or '–'} "
                         f"| {extra}{_cell(r['meaning'])} |")
        parts.append("")
    return "\n".join(parts)
