"""The one exception type for bad user input (files, fields, options).

The CLI turns it into one line on stderr and exit code 2. Messages name the file,
line or field at fault, e.g. ``label/val/scene-0001.txt:17: expected 18 columns, got 17``.
planner and benchmarks raise it too; `sim` (which imports nothing of the predictor)
has its twin ``sim.errors.SimInputError``, which the CLI treats the same way.
"""


class InputError(ValueError):
    """Bad input from the user: a malformed file, a missing folder, a wrong option value."""
