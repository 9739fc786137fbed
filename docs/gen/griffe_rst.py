"""A griffe extension that reads the project's reStructuredText-flavoured docstrings as Markdown.

mkdocstrings renders docstrings as Markdown. The docstrings here use a few reST habits, which
this turns into their Markdown equivalents before rendering:

* roles (``:class:`sim.base.DrivingEnv```, ``:func:``, ``:mod:``, ``:meth:`` ...) become code spans;
* simple tables (rows between ``=====  =====`` borders) become preformatted blocks, so their
  columns stay aligned (Markdown would read a border as a heading underline);
* a paragraph ending in ``::`` ends in ``:`` (its indented block is already a Markdown code block).
"""

from __future__ import annotations

import re

try:
    import griffe
except ImportError:  # the docs extra is not installed: to_markdown still works
    griffe = None

ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|attr|data|obj|exc|const):`~?([^`]+)`")
BORDER = re.compile(r"^\s*=+(\s+=+)+\s*$")


def _tables(lines: list[str]) -> list[str]:
    out: list[str] = []
    i = 0
    while i < len(lines):
        if BORDER.match(lines[i]):
            j = i + 1
            last = i
            while j < len(lines) and lines[j].strip():
                if BORDER.match(lines[j]):
                    last = j
                j += 1
            if last > i:
                out += ["```text", *lines[i:last + 1], "```"]
                out += lines[last + 1:j]
                i = j
                continue
        out.append(lines[i])
        i += 1
    return out


def to_markdown(text: str) -> str:
    """The docstring ``text`` with its reST habits turned into Markdown."""
    text = ROLE.sub(lambda m: f"`{m.group(1)}`", text)
    lines = _tables(text.splitlines())
    lines = [line[:-1] if line.endswith("::") and not line.strip() == "::" else line for line in lines]
    return "\n".join(lines)


if griffe is not None:
    class RstDocstrings(griffe.Extension):
        """Rewrites every docstring griffe loads (see the module docstring)."""

        def on_instance(self, *, node, obj, agent, **kwargs) -> None:
            if obj.docstring is not None:
                obj.docstring.value = to_markdown(obj.docstring.value)
