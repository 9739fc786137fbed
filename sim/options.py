"""Scenario options, checked before anything is built: one line naming the option, InputError.

:func:`check_options` is what ``DrivingEnv.__init__`` runs, and what ``prefcvae bench``
runs once per scenario before any episode starts (:func:`sim.check_options`).
"""

from __future__ import annotations

import math
from numbers import Real
from typing import Any

from common.errors import InputError
from sim.styles import parse_mix

# option -> (lowest allowed, whether the lowest is allowed); the rest of the numbers must be finite
_LOWER = {
    "duration": (0.0, False), "warmup": (0.0, True), "density": (0.0, False), "ego_speed": (0.0, True),
    "lane_step": (0.0, False), "collision_penalty": (0.0, True), "offroad_penalty": (0.0, True),
    "offroad_margin": (0.0, True), "comfort_weight": (0.0, True), "render_span": (0.0, False),
}
_COUNTS = {"max_vehicles": 1, "n_lanes": 1, "lane_points": 2}
_RANGES = ("accel_range", "steer_range")
MAX_DENSITY = 10.0  # far beyond any scenario's capacity; the documented range is [0.5, 2]


def _number(name: str, value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, Real):
        raise InputError(f"{where}: option {name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise InputError(f"{where}: option {name} must be finite, got {value!r}")
    return float(value)


def check_options(where: str, defaults: dict[str, Any], options: dict[str, Any]) -> dict[str, Any]:
    """The scenario's config (defaults updated by options) after checking every option; InputError otherwise."""
    unknown = set(options) - set(defaults)
    if unknown:
        raise InputError(f"{where}: unknown option(s) {sorted(unknown)}; known: {sorted(defaults)}")
    config = {**defaults, **options}
    for name, default in defaults.items():
        value = config[name]
        if name in _COUNTS:
            if _number(name, value, where) != int(value) or int(value) < _COUNTS[name]:
                raise InputError(f"{where}: option {name} must be an integer >= {_COUNTS[name]}, got {value!r}")
        elif name in _RANGES:
            if not isinstance(value, (tuple, list)) or len(value) != 2 \
                    or not _number(name, value[0], where) < _number(name, value[1], where):
                raise InputError(f"{where}: option {name} must be a pair (low, high) with low < high, got {value!r}")
        elif name == "render_size":
            if not isinstance(value, (tuple, list)) or len(value) != 2 \
                    or any(_number(name, v, where) < 1 for v in value):
                raise InputError(f"{where}: option {name} must be (width, height) in pixels, got {value!r}")
        elif name == "mix":
            try:
                parse_mix(value)
            except InputError as exc:
                raise InputError(f"{where}: option mix: {str(exc).removeprefix('mix: ')}") from None
        elif value is None and name == "ego_speed":
            continue
        elif isinstance(default, Real) or name in _LOWER:
            x = _number(name, value, where)
            low, inclusive = _LOWER.get(name, (-math.inf, True))
            if x < low or (x == low and not inclusive):
                raise InputError(f"{where}: option {name} must be {'>=' if inclusive else '>'} {low:g}, got {value!r}")
    if float(config["density"]) > MAX_DENSITY:
        raise InputError(f"{where}: option density must be <= {MAX_DENSITY:g}, got {config['density']!r}")
    return config
