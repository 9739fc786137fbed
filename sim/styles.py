"""Driver styles: one aggressiveness in [0, 1] mapped to car-following and lane-change parameters.

A style is a single number ``a`` (0 = most conservative, 1 = most aggressive). Labels map
to the centre of three equal bins: conservative -> 1/6, normal -> 1/2, aggressive -> 5/6, and
any aggressiveness maps back to its bin's label. Both backends read the same
:class:`DriverParams`; the population is a mix over the three labels (scenario option ``mix``)
with aggressiveness drawn uniformly inside each label's bin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.errors import InputError

LABELS = ("conservative", "normal", "aggressive")
LABEL_CENTRE = {"conservative": 1 / 6, "normal": 1 / 2, "aggressive": 5 / 6}
DEFAULT_MIX = {"conservative": 1 / 3, "normal": 1 / 3, "aggressive": 1 / 3}


@dataclass(frozen=True)
class DriverParams:
    """Behaviour parameters of one surrounding driver (SI units)."""

    aggressiveness: float
    speed_factor: float  # desired speed = speed_factor * speed limit
    time_headway: float  # s
    min_gap: float  # m, bumper to bumper at standstill
    max_accel: float  # m/s^2
    comfort_decel: float  # m/s^2, positive
    politeness: float  # MOBIL politeness in [0, 1]
    lane_change_gain: float  # m/s^2, MOBIL threshold: lower = more eager lane changes
    assertiveness: float  # SUMO lcAssertive (>= 1 accepts smaller gaps)


def _lerp(lo: float, hi: float, a: float) -> float:
    return lo + (hi - lo) * a


def driver_params(aggressiveness: float) -> DriverParams:
    """Parameters of a driver of the given aggressiveness (linear between the two extremes)."""
    a = float(np.clip(aggressiveness, 0.0, 1.0))
    return DriverParams(
        aggressiveness=a,
        speed_factor=_lerp(0.85, 1.15, a),
        time_headway=_lerp(2.2, 0.6, a),
        min_gap=_lerp(4.0, 1.5, a),
        max_accel=_lerp(1.2, 3.5, a),
        comfort_decel=_lerp(2.0, 4.5, a),
        politeness=_lerp(0.8, 0.0, a),
        lane_change_gain=_lerp(0.6, 0.05, a),
        assertiveness=_lerp(1.0, 3.0, a),
    )


def style_label(aggressiveness: float) -> str:
    """The label of the bin an aggressiveness falls in."""
    return LABELS[min(int(float(aggressiveness) * 3), 2)]


def parse_style(value: float | str) -> float:
    """An aggressiveness from a number in [0, 1] or a label."""
    if isinstance(value, str):
        if value not in LABEL_CENTRE:
            raise InputError(f"style: unknown label {value!r} (expected one of {', '.join(LABELS)})")
        return LABEL_CENTRE[value]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"style: expected a label or an aggressiveness in [0, 1], got {value!r}")
    a = float(value)
    if not 0.0 <= a <= 1.0:
        raise InputError(f"style: aggressiveness {a} outside [0, 1]")
    return a


def parse_mix(mix: dict | str | float | None) -> dict[str, float]:
    """A normalised population mix; a label or number means everyone drives that way."""
    if mix is None:
        return dict(DEFAULT_MIX)
    if isinstance(mix, str | float | int):
        return {style_label(parse_style(mix)): 1.0, "_fixed": parse_style(mix)}
    if not isinstance(mix, dict):
        raise InputError(f"mix: expected a label, an aggressiveness or {{label: weight}}, got {mix!r}")
    bad = set(mix) - set(LABELS)
    if bad:
        raise InputError(f"mix: unknown label(s) {sorted(bad)} (expected {', '.join(LABELS)})")
    if any(isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) for v in mix.values()):
        raise InputError(f"mix: weights must be finite numbers, got {mix}")
    total = float(sum(mix.values()))
    if total <= 0 or any(v < 0 for v in mix.values()):
        raise InputError(f"mix: weights must be >= 0 and not all zero, got {mix}")
    return {k: float(mix.get(k, 0.0)) / total for k in LABELS}


class StylePopulation:
    """Draws each new driver's aggressiveness from a mix, reproducibly for a seed."""

    def __init__(self, mix: dict | str | float | None, seed: int | None):
        self.mix = parse_mix(mix)
        self.rng = np.random.default_rng(seed)

    def draw(self) -> float:
        """One aggressiveness: a label from the mix, then uniform inside its bin."""
        if "_fixed" in self.mix:
            return self.mix["_fixed"]
        label = self.rng.choice(LABELS, p=[self.mix[k] for k in LABELS])
        lo = LABELS.index(label) / 3
        return float(self.rng.uniform(lo, lo + 1 / 3))
