"""Driving scenarios behind one gymnasium interface (highway-env and SUMO backends).

``sim.make(name, seed=..., **options)`` builds a scenario (names in ``sim.SCENARIOS``);
``sim.backend_of(name)`` is the simulator behind it (the env class's ``backend`` attribute);
``import sim`` also registers them for ``gymnasium.make("prefcvae/Highway-v0", ...)``.

==================  ==============================================================
highway             highway-env, 4 lanes, 24 IDM drivers, 40 s
merge               highway-env, 2 lanes + on-ramp merging in, 20 s (ends with the road)
intersection        highway-env 4-way junction, <= 10 m/s, ego straight S -> N, 20 s
sumo-highway        SUMO, 3 lanes x 2.5 km at 33 m/s, 5400 veh/h, 40 s
sumo-merge          SUMO, 2 lanes + on-ramp with a 250 m acceleration lane, 30 s
sumo-intersection   SUMO priority junction at 50 km/h, ego straight S -> N, 25 s
cut-in, braking,    the hard scenarios (``HARD_SCENARIOS``, :mod:`sim.scenarios.hard`): scripted
merge-dense,        cut-ins and braking leaders from the seed, a dense merge with forced cut-ins;
sumo-cut-in,        ``prefcvae bench --preset full`` runs ``DEFAULT_SCENARIOS`` (the six above),
sumo-braking        its default preset two hard ones
==================  ==============================================================

Common options (see ``sim.base.BASE_CONFIG``): ``mix`` (population mix {label: weight},
a label, or one aggressiveness for everyone), ``density`` (traffic multiplier), ``duration``,
``warmup``, ``ego_speed``, ``max_vehicles`` (V), ``n_lanes`` (L), ``lane_points`` (P).
Unknown options raise :class:`InputError`.
Observation, action, reward and info are described in :mod:`sim.observation` and
:mod:`sim.base`; driver styles in :mod:`sim.styles`. ``sim`` imports nothing from
``predictor``, ``planner`` or ``benchmarks``.
"""

from __future__ import annotations

import importlib

import gymnasium as gym

from common.errors import InputError  # noqa: F401 - re-exported

# name -> (gymnasium id, "module:Class")
_REGISTRY = {
    "highway": ("prefcvae/Highway-v0", "sim.scenarios.highway:Highway"),
    "merge": ("prefcvae/Merge-v0", "sim.scenarios.merge:Merge"),
    "intersection": ("prefcvae/Intersection-v0", "sim.scenarios.intersection:Intersection"),
    "sumo-highway": ("prefcvae/SumoHighway-v0", "sim.scenarios.sumo_highway:SumoHighway"),
    "sumo-merge": ("prefcvae/SumoMerge-v0", "sim.scenarios.sumo_merge:SumoMerge"),
    "sumo-intersection": ("prefcvae/SumoIntersection-v0", "sim.scenarios.sumo_intersection:SumoIntersection"),
    "cut-in": ("prefcvae/CutIn-v0", "sim.scenarios.hard:CutIn"),
    "braking": ("prefcvae/Braking-v0", "sim.scenarios.hard:Braking"),
    "merge-dense": ("prefcvae/MergeDense-v0", "sim.scenarios.hard:MergeDense"),
    "sumo-cut-in": ("prefcvae/SumoCutIn-v0", "sim.scenarios.hard:SumoCutIn"),
    "sumo-braking": ("prefcvae/SumoBraking-v0", "sim.scenarios.hard:SumoBraking"),
}
SCENARIOS: tuple[str, ...] = tuple(_REGISTRY)
HARD_SCENARIOS: tuple[str, ...] = ("cut-in", "braking", "merge-dense", "sumo-cut-in", "sumo-braking")
DEFAULT_SCENARIOS: tuple[str, ...] = tuple(s for s in SCENARIOS if s not in HARD_SCENARIOS)  # bench's full grid
GYM_IDS: dict[str, str] = {name: gym_id for name, (gym_id, _) in _REGISTRY.items()}


def env_class(name: str) -> type:
    """The env class of a scenario name."""
    if name not in _REGISTRY:
        raise InputError(f"unknown scenario {name!r} (expected one of {', '.join(SCENARIOS)})")
    module, cls = _REGISTRY[name][1].split(":")
    return getattr(importlib.import_module(module), cls)


def backend_of(name: str) -> str:
    """The simulator behind a scenario (``"highway"`` or ``"sumo"``): its env class's ``backend``."""
    return env_class(name).backend


def check_options(name: str, **options) -> dict:
    """The scenario's full config after checking ``options`` (InputError naming the first bad one); builds nothing."""
    from sim.options import check_options as check

    return check(name, env_class(name).defaults(), options)


def make(name: str, seed: int | None = None, **options) -> gym.Env:
    """A scenario env; ``seed`` is used by the first ``reset()`` that passes none."""
    return env_class(name)(seed=seed, **options)


def _register() -> None:
    for gym_id, entry in _REGISTRY.values():
        if gym_id not in gym.registry:
            gym.register(id=gym_id, entry_point=entry)  # gymnasium's passive env checker stays on


_register()


def __getattr__(attr: str):
    if attr == "PredictionWrapper":  # lazy: keeps `import sim` light
        from sim.wrappers import PredictionWrapper

        return PredictionWrapper
    raise AttributeError(attr)
