"""Bad user input in the simulators (unknown scenario, bad option value).

`sim` imports nothing of `predictor`, so it has its own twin of
``predictor.errors.InputError``; the CLI turns either into one line and exit code 2.
"""


class SimInputError(ValueError):
    """Bad input from the user: an unknown scenario name, a wrong option value."""
