"""The sampling modes table, from the mode registry (``common.modes``): what each mode needs and gives."""

from __future__ import annotations

import numpy as np


def _levels(values) -> str:
    if values is None:
        return "–"
    return ", ".join(f"{v:g}" for v in np.ravel(values))


def markdown(k: int = 5) -> str:
    """One row per registered mode, in registration order, with its levels / quantiles at ``k``."""
    from common.modes import Mode

    lines = [f"| mode | needs a model | futures the planner gets at K = {k} | random draws | "
             f"semantic levels at K = {k} | belief quantiles at K = {k} |", "|---|---|---|---|---|---|"]
    for m in Mode:
        needs = "the simulator" if m.needs_simulator else ("yes" if m.needs_model else "no")
        lines.append(f"| `{m}` | {needs} | {m.planner_k(k)} | {'yes' if m.stochastic else 'no'} | "
                     f"{_levels(m.default_levels(k))} | {_levels(m.belief_quantiles(k))} |")
    return "\n".join(lines) + "\n"
