"""Scenario options, checked before anything is built: one line naming the option, InputError.

:func:`check_options` is what ``DrivingEnv.__init__`` runs, and what ``prefcvae bench``
runs once per scenario before any episode starts (:func:`sim.check_options`). Every number
must be finite and within the range below; a scenario's own numeric options must be finite.
"""

from __future__ import annotations

import os
from numbers import Real
from pathlib import Path
from typing import Any

from common.checks import SPEED_LIMIT, integer, number
from common.errors import InputError
from sim.styles import parse_mix

# option -> (low, high, low excluded)
_RANGES = {
    "duration": (0.0, 3600.0, True), "warmup": (0.0, 60.0, False), "density": (0.0, 10.0, True),
    "ego_speed": (0.0, SPEED_LIMIT, False), "lane_step": (0.0, 100.0, True),
    "collision_penalty": (0.0, 1e6, False), "offroad_penalty": (0.0, 1e6, False),
    "offroad_margin": (0.0, 100.0, False), "comfort_weight": (0.0, 1e6, False), "render_span": (0.0, 1e4, True),
    "lateral_resolution": (0.0, 3.5, False),
}
_COUNTS = {"max_vehicles": (1, 256), "n_lanes": (1, 16), "lane_points": (2, 1000)}
_PAIRS = ("accel_range", "steer_range", "render_size")
_OUTPUT_FILES = ("ssm_output",)  # None, or a file to write into an existing folder


def _pair(where: str, name: str, value) -> None:
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise InputError(f"{where}: option {name} must be a pair (low, high), got {value!r}")
    lo, hi = (number(v, f"{where}: option {name}") for v in value)
    if not lo < hi and name != "render_size":
        raise InputError(f"{where}: option {name} must be (low, high) with low < high, got {value!r}")
    if name == "render_size" and min(lo, hi) < 1:
        raise InputError(f"{where}: option {name} must be (width, height) in pixels, got {value!r}")


def _output_file(label: str, value) -> None:
    if value is None:
        return
    text = os.fspath(value) if isinstance(value, (str, os.PathLike)) else None
    if not isinstance(text, str) or not text.strip():
        raise InputError(f"{label}: expected a file path or None, got {value!r}")
    path = Path(text).resolve()
    if path.is_dir():
        raise InputError(f"{label}: {text} is a folder, expected a file path")
    if not path.parent.is_dir():
        raise InputError(f"{label}: folder {path.parent} does not exist")


def check_options(where: str, defaults: dict[str, Any], options: dict[str, Any]) -> dict[str, Any]:
    """The scenario's config (defaults updated by options) after checking every option; InputError otherwise."""
    unknown = set(options) - set(defaults)
    if unknown:
        raise InputError(f"{where}: unknown option(s) {sorted(unknown)}; known: {sorted(defaults)}")
    config = {**defaults, **options}
    for name, default in defaults.items():
        value, label = config[name], f"{where}: option {name}"
        if name in _COUNTS:
            integer(value, label, *_COUNTS[name])
        elif name in _PAIRS:
            _pair(where, name, value)
        elif name in _OUTPUT_FILES:
            _output_file(label, value)
        elif name == "mix":
            try:
                parse_mix(value)
            except InputError as exc:
                raise InputError(f"{label}: {str(exc).removeprefix('mix: ')}") from None
        elif name == "ego_speed" and value is None:
            continue
        elif name in _RANGES:
            low, high, above = _RANGES[name]
            number(value, label, low, high, above=above)
        elif isinstance(default, Real) and not isinstance(default, bool):
            number(value, label)
    return config
