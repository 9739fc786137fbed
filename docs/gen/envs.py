"""The gym envs reference: every registered id, the observation and action spaces, the ``info`` keys.

The ids come from ``sim.GYM_IDS`` and the gymnasium registry; the spaces from
``sim.observation.observation_space`` at each scenario's default sizes (``max_vehicles``,
``n_lanes``, ``lane_points``) and the action bounds of its config; the ``info`` keys from the
source of ``sim.base.DrivingEnv`` and ``sim.wrappers.PredictionWrapper`` (every key they write).
What each key means is written here (:data:`OBSERVATION`, :data:`INFO`, :data:`WRAPPER_INFO`);
the build fails when the code has a key these tables do not describe, or the other way round.
"""

from __future__ import annotations

import ast
import inspect

import numpy as np

OBSERVATION: dict[str, str] = {
    "ego": "x, y (m), heading (rad), speed (m/s), length, width (m) of the ego",
    "others_hist": "each vehicle's positions at t − 1.5, t − 1.0, t − 0.5, t s, oldest first (0 where not observed)",
    "others_heading": "their headings (rad) at the same frames",
    "others_speed": "their speeds (m/s) at the same frames",
    "others_size": "length, width (m)",
    "others_id": "the simulator's vehicle id; −1 marks an empty row",
    "others_mask": "1 where the frame was observed",
    "lanes": "lane centrelines from 30 m behind to 120 m ahead of the ego, right to left, in the direction of travel",
    "lane_widths": "their widths (m)",
    "lane_mask": "1 for a real lane row, 0 for padding",
    "lane_ends": "metres ahead at which the lane ends beside one that goes on (a merge's acceleration lane); "
                 "1e4 where it does not end so",
    "ego_lane": "the row of `lanes` the ego drives in",
    "speed_limit": "the ego lane's speed limit (m/s)",
}

INFO: dict[str, str] = {
    "collision": "the ego's box overlaps another vehicle's (or a road object) this step; the episode terminates",
    "collision_with": "the vehicle id it overlaps (−1: a road object), `None` without a collision",
    "collision_kind": "`front`, `rear`, `side`, `lateral-move` or `object` (see *At-fault collisions*); `None` without one",
    "at_fault": "whether the ego caused the collision (nuPlan-style rules); `False` without one",
    "simulator_collision_with": "what the simulator itself reports the ego hit; reported only, never counted",
    "offroad": "the ego's centre is more than `offroad_margin` m outside every lane; the episode terminates",
    "min_ttc": "car-following time to collision (s) at constant velocities; `inf` when nobody closes in",
    "min_distance": "distance (m) to the nearest vehicle",
    "styles": "each surrounding driver's aggressiveness in [0, 1], by vehicle id",
    "style_labels": "the same as labels: `conservative`, `normal`, `aggressive`",
    "time": "seconds since t = 0 (the end of the warm-up)",
    "progress": "metres driven along the ego's lane since t = 0",
    "scenario": "the scenario's name",
    "cleared_at_start": "vehicles removed at reset so that nobody starts inside the ego's safe gap",
    "events": "the scripted events that fired so far (hard scenarios): `time`, `scheduled`, `kind`, `vehicle`",
}

WRAPPER_INFO: dict[str, str] = {
    "futures": "float32 [A, k, 12, 2]: each vehicle's predicted positions at t + 0.5 … 6.0 s "
               "(NaN for a vehicle the predictor refused)",
    "futures_ids": "int64 [A]: the vehicle of each row, nearest first, as in `others_id`",
    "prediction_mode": "the mode asked for (a `common.modes.Mode`, equal to its name)",
    "prediction_k": "the number of futures per vehicle asked for",
    "latent_levels": "controlled mode only: the semantic level of each of the k futures, [k] (or [k, 2] "
                     "for a model with two semantic dimensions)",
    "style_beliefs": "inferred mode only: float64 [A, 2], each vehicle's Beta(α, β) belief of its semantic "
                     "level; NaN rows: no belief yet",
}


def _string_keys(node: ast.AST, names: tuple[str, ...]) -> list[str]:
    """Keys of the dict literals returned or assigned in ``node``, and of ``NAME["key"] = ...`` writes."""
    keys: list[str] = []

    def target_name(t: ast.AST) -> str:
        return ast.unparse(t)

    for sub in ast.walk(node):
        if isinstance(sub, (ast.Return, ast.Assign)) and isinstance(sub.value, ast.Dict):
            if isinstance(sub, ast.Assign) and not any(target_name(t) in names for t in sub.targets):
                continue
            keys += [k.value for k in sub.value.keys if isinstance(k, ast.Constant) and isinstance(k.value, str)]
        if isinstance(sub, ast.Assign):
            for t in sub.targets:
                for elt in (t.elts if isinstance(t, ast.Tuple) else [t]):
                    if (isinstance(elt, ast.Subscript) and target_name(elt.value) in names
                            and isinstance(elt.slice, ast.Constant) and isinstance(elt.slice.value, str)):
                        keys.append(elt.slice.value)
    return list(dict.fromkeys(keys))


def env_info_keys() -> list[str]:
    """Every key ``DrivingEnv.reset`` / ``step`` put in ``info`` (read from the source)."""
    from sim.base import DrivingEnv

    keys: list[str] = []
    for method in ("_info", "reset", "step"):
        tree = ast.parse(inspect.cleandoc("\n" + inspect.getsource(getattr(DrivingEnv, method))))
        keys += _string_keys(tree, ("info",))
    return list(dict.fromkeys(keys))


def wrapper_info_keys() -> list[str]:
    """Every key ``PredictionWrapper`` adds to ``info`` (read from the source)."""
    from sim.wrappers import PredictionWrapper

    tree = ast.parse(inspect.cleandoc("\n" + inspect.getsource(PredictionWrapper._predict)))
    return _string_keys(tree, ("self._last", "info"))


def _check(where: str, documented: dict[str, str], found: list[str]) -> None:
    missing, extra = sorted(set(found) - set(documented)), sorted(set(documented) - set(found))
    if missing or extra:
        raise ValueError(f"docs/gen/envs.py: {where}: undocumented keys {missing}, documented keys not in the code {extra}")


def _spaces(name: str):
    import sim
    from sim.observation import observation_space

    cfg = sim.env_class(name).defaults()
    return cfg, observation_space(cfg["max_vehicles"], cfg["n_lanes"], cfg["lane_points"])


def ids_markdown() -> str:
    """One row per registered id."""
    import gymnasium as gym

    import sim

    from .scenario_options import backend

    lines = ["| gym id | scenario | backend | episode (s) | scripted events |", "|---|---|---|---|---|"]
    for name, gym_id in sim.GYM_IDS.items():
        gym.spec(gym_id)  # registered, or this raises
        cls = sim.env_class(name)
        plan = getattr(cls, "event_plan", None)
        lines.append(f"| `{gym_id}` | `{name}` | {backend(cls)} | {cls.defaults()['duration']:g} | "
                     f"{plan.kind if plan else '–'} |")
    return "\n".join(lines) + "\n"


def _number(v, integer: bool) -> str:
    if np.isinf(v):
        return "−∞" if v < 0 else "∞"
    if integer and abs(int(v)) >= 2**62:
        return "int64 max" if v > 0 else "int64 min"
    return f"{v:g}"


def _bound(values: np.ndarray) -> str:
    """One number when every element shares it; the vector when it is short; else the range."""
    integer = np.issubdtype(values.dtype, np.integer)
    unique = np.unique(values)
    if unique.size == 1:
        return _number(unique[0], integer)
    if values.ndim == 1 and values.size <= 8:
        return "[" + ", ".join(_number(v, integer) for v in values) + "]"
    return f"{_number(unique.min(), integer)} … {_number(unique.max(), integer)}"


def observation_markdown() -> str:
    """The Dict observation's keys with shape, dtype, bounds (default sizes) and meaning."""
    cfg, space = _spaces("highway")
    _check("observation", OBSERVATION, list(space.spaces))
    lines = [f"At the default sizes V = {cfg['max_vehicles']} vehicles, L = {cfg['n_lanes']} lanes, "
             f"P = {cfg['lane_points']} points per lane, T = 4 past frames (the same in every scenario).\n",
             "| key | shape | dtype | low | high | what |", "|---|---|---|---|---|---|"]
    for key in sorted(space.spaces, key=list(OBSERVATION).index):  # the contract's order, not the Dict's
        box = space.spaces[key]
        lines.append(f"| `{key}` | {list(box.shape)} | {box.dtype} | {_bound(box.low)} | {_bound(box.high)} "
                     f"| {OBSERVATION[key]} |")
    return "\n".join(lines) + "\n"


def action_markdown() -> str:
    """The action Box of each scenario (from its config's ranges)."""
    import sim

    seen: dict[tuple, list[str]] = {}
    for name in sim.SCENARIOS:
        cfg = sim.env_class(name).defaults()
        seen.setdefault((tuple(cfg["accel_range"]), tuple(cfg["steer_range"])), []).append(name)
    lines = ["| scenarios | shape | dtype | acceleration (m/s²) | steering angle (rad) |", "|---|---|---|---|---|"]
    for (acc, steer), names in seen.items():
        which = "all" if len(names) == len(sim.SCENARIOS) else ", ".join(f"`{n}`" for n in names)
        lines.append(f"| {which} | [2] | float32 | {acc[0]:g} … {acc[1]:g} | {steer[0]:g} … {steer[1]:g} |")
    return "\n".join(lines) + "\n"


def info_markdown() -> str:
    """The env's ``info`` keys, then the keys ``PredictionWrapper`` adds."""
    env_keys, wrapper_keys = env_info_keys(), wrapper_info_keys()
    _check("env info", INFO, env_keys)
    _check("wrapper info", WRAPPER_INFO, wrapper_keys)
    lines = ["**Every env**, after `reset` and every `step`:\n", "| key | what |", "|---|---|"]
    lines += [f"| `{k}` | {INFO[k]} |" for k in env_keys]
    lines += ["", "**`sim.PredictionWrapper`** adds:\n", "| key | what |", "|---|---|"]
    lines += [f"| `{k}` | {WRAPPER_INFO[k]} |" for k in wrapper_keys]
    return "\n".join(lines) + "\n"
