"""The CLI reference: every ``prefcvae`` subcommand's ``--help``, taken from its argparse parser.

``benchmarks.cli._build(argv)`` builds the parser lazily: only the subcommand named in ``argv``
gets its options. So each subcommand's parser is built on its own, with that subcommand as
``argv``, and its help is formatted at a fixed width (86 columns, what fits a code block on the site), as a terminal would show it.
"""

from __future__ import annotations

import argparse
import os
from contextlib import contextmanager

WIDTH = "86"  # columns: what the site's code blocks show without scrolling


def commands() -> list[tuple[tuple[str, ...], str]]:
    """Every runnable subcommand as (words after ``prefcvae``, one-line help), in the dispatcher's order."""
    from benchmarks.cli import COMMANDS, DATA_COMMANDS

    out = [(("data", name), help_) for name, (_, help_) in DATA_COMMANDS.items()]
    out += [((name,), help_) for name, (_, help_) in COMMANDS.items()]
    return out


@contextmanager
def _columns():
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = WIDTH
    try:
        yield
    finally:
        if old is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = old


def _subparser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices[name]
    raise KeyError(f"{parser.prog} has no subcommand {name!r}")


def parser_for(words: tuple[str, ...]) -> argparse.ArgumentParser:
    """The parser of ``prefcvae WORDS...`` with its options added (``()``: the top-level parser)."""
    from benchmarks.cli import _build

    with _columns():
        parser = _build(list(words))
        for word in words:
            parser = _subparser(parser, word)
    return parser


def help_text(words: tuple[str, ...]) -> str:
    """``prefcvae WORDS... --help`` as printed at WIDTH columns."""
    parser = parser_for(words)
    with _columns():
        return parser.format_help().rstrip() + "\n"


def anchor(words: tuple[str, ...]) -> str:
    return "-".join(words)


def summary() -> str:
    """A table of the subcommands, each linked to its section below."""
    lines = ["| command | what it does |", "|---|---|"]
    for words, help_ in commands():
        lines.append(f"| [`prefcvae {' '.join(words)}`](#{anchor(words)}) | {help_} |")
    return "\n".join(lines) + "\n"


def _block(text: str) -> str:
    return "```text\n" + text + "```\n"


def markdown() -> str:
    """One section per subcommand: its one-line help and its full ``--help``."""
    parts = ["## `prefcvae` {#prefcvae}\n", _block(help_text(())),
             "## `prefcvae data` {#data}\n", _block(help_text(("data",)))]
    for words, help_ in commands():
        level = "###" if words[0] == "data" else "##"
        parts.append(f"{level} `prefcvae {' '.join(words)}` {{#{anchor(words)}}}\n")
        parts.append(help_[0].upper() + help_[1:] + ".\n")
        parts.append(_block(help_text(words)))
    return "\n".join(parts)


def make_targets() -> str:
    """The Makefile's targets and the commands each runs (``$(BIN)`` written out as ``.venv/bin``)."""
    import re
    from pathlib import Path

    makefile = Path(__file__).resolve().parents[2] / "Makefile"
    variables = {"BIN": ".venv/bin", "VENV": ".venv", "PYTHON": "python3", "STAMP": ".venv/.installed"}

    def expand(text: str) -> str:
        return re.sub(r"\$\((\w+)\)", lambda m: variables.get(m.group(1), m.group(0)), text)

    targets: dict[str, list[str]] = {}
    current = None
    for line in makefile.read_text().splitlines():
        head = re.match(r"^([A-Za-z][\w-]*)\s*:(?!=)", line)
        if head:
            current = head.group(1)
            targets[current] = []
        elif line.startswith("\t") and current is not None:
            command = line.strip()
            if not command.startswith("#"):
                targets[current].append(expand(command))
        elif line.strip() and not line.startswith("\t"):
            current = None
    lines = ["| command | runs |", "|---|---|"]
    for name, commands in targets.items():
        if name == "install":
            text = "the set-up alone (every other target but `clean` runs it first, once)"
        else:
            text = "<br>".join(f"`{c}`" for c in commands) or "–"
        lines.append(f"| `make {name}` | {text} |")
    return "\n".join(lines) + "\n"
