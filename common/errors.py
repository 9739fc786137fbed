"""The project's one error type for bad input; the CLI maps it to a one-line message and exit code 2."""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input (a file, a field, an option): the message names what is wrong and where."""
