"""The command-line conventions every entry point shares: a one-line error and exit code 2 on bad input.

``prefcvae`` (``benchmarks.cli``) and a module's own ``python -m`` entry (``predictor.cli.train``,
which torchrun launches) both go through :func:`run_command`, so bad input reads the same
everywhere: ``prefcvae train: error: <what is wrong and where>``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable

from common.errors import InputError


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error (and exit code 2) instead of usage + error."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def parse_assignments(items, error: Callable[[str], str], strip: bool = False) -> dict:
    """``["NAME=VALUE", ...]`` -> {NAME: VALUE}, VALUE parsed as JSON when it parses, else kept as its text; a
    name given twice keeps its last value. An item without ``=`` or a name is InputError(``error(item)``)."""
    out: dict = {}
    for item in items:
        name, sep, text = str(item).partition("=")
        name = name.strip() if strip else name
        if not sep or not name:
            raise InputError(error(item))
        try:
            out[name] = json.loads(text)
        except json.JSONDecodeError:
            out[name] = text
    return out


def run_command(name: str, run: Callable[[argparse.Namespace], int | None], args: argparse.Namespace) -> int:
    """``run(args)``, with an InputError as one line on stderr and exit code 2, Ctrl-C as exit code 130."""
    try:
        return int(run(args) or 0)
    except InputError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return 130


def command_line(prog: str, argv: list[str] | None = None) -> str:
    """The command that ran, for a result file: ``prog`` and its arguments (``argv``, else the process's)."""
    return " ".join([prog, *(sys.argv[1:] if argv is None else argv)])


def module_main(name: str, add_arguments: Callable[[argparse.ArgumentParser], None],
                run: Callable[[argparse.Namespace], int | None], description: str,
                argv: list[str] | None = None) -> int:
    """A ``python -m package.module`` entry point with the same parser and error handling as ``prefcvae``."""
    parser = Parser(prog=name, description=description)
    add_arguments(parser)
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    return run_command(name, run, args)
