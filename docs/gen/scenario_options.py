"""The scenario options reference: every option of every scenario, its unit, meaning and defaults.

Names and defaults come from the scenario classes (``sim.env_class(name).defaults()``: the common
options of ``sim.base.BASE_CONFIG``, the backend's and the scenario's own); the allowed ranges
from ``sim.options``. The meaning and unit of each option are written here, in :data:`OPTIONS`,
and the build fails when a scenario has an option this table does not describe (or the table
describes one that no scenario has).
"""

from __future__ import annotations

import dataclasses

# option -> (unit, meaning)
OPTIONS: dict[str, tuple[str, str]] = {
    "duration": ("s", "episode length: the episode is truncated after it"),
    "warmup": ("s", "lane following before t = 0, so that the 2 Hz history is full at the first observation"),
    "max_vehicles": ("vehicles", "V, the rows of the observation's `others_*` arrays (nearest first)"),
    "n_lanes": ("lanes", "L, the rows of the observation's `lanes` arrays"),
    "lane_points": ("points", "P, the points per lane centreline in the observation"),
    "lane_step": ("m", "spacing of the lane centreline points"),
    "mix": ("–", "the driver population: `{label: weight}` over `conservative`, `normal`, `aggressive`, "
                  "one label, or one aggressiveness in [0, 1] for everyone; `None`: equal thirds"),
    "density": ("×", "traffic multiplier (1 = the scenario's own traffic): vehicles, spawn rate or flow"),
    "ego_speed": ("m/s", "the ego's speed at reset (`None`: the scenario's)"),
    "accel_range": ("m/s²", "the action's acceleration bounds (low, high); actions are clipped to them"),
    "steer_range": ("rad", "the action's steering-angle bounds (low, high)"),
    "collision_penalty": ("reward", "subtracted from the step's reward on a collision"),
    "offroad_penalty": ("reward", "subtracted from the step's reward when the ego leaves the road"),
    "offroad_margin": ("m", "how far the ego's centre may be outside every lane before it is off-road"),
    "comfort_weight": ("reward", "weight of the comfort term (a / 3)² + (steer / 0.3)² in the reward"),
    "render_size": ("px", "(width, height) of `env.render()`"),
    "render_span": ("m", "road length shown across the rendered image's width"),
    "lateral_resolution": ("m", "SUMO's sublane width (0: sublane model off); with it, SUMO's drivers see "
                                "the ego's true lateral position"),
    "ssm_output": ("path", "a file for SUMO's own surrogate safety measures device (`device.ssm`: TTC and DRAC "
                           "of the ego's encounters, measured along SUMO's lanes); `None`: off. Not for runs "
                           "that fork the world (the oracle)"),
}


def _scenarios():
    import sim

    return [(name, sim.env_class(name)) for name in sim.SCENARIOS]


def backend(cls: type) -> str:
    """``highway-env`` or ``SUMO`` (the class's ``backend`` attribute where it has one)."""
    declared = getattr(cls, "backend", None)
    if isinstance(declared, str):
        return {"highway": "highway-env", "sumo": "SUMO"}.get(declared, declared)
    return "SUMO" if any(c.__name__ == "SumoScenario" for c in cls.__mro__) else "highway-env"


def all_options() -> set[str]:
    """Every option any scenario accepts."""
    return {opt for _, cls in _scenarios() for opt in cls.defaults()}


def check() -> None:
    """ValueError unless :data:`OPTIONS` describes exactly the scenarios' options."""
    names = all_options()
    missing, extra = sorted(names - set(OPTIONS)), sorted(set(OPTIONS) - names)
    if missing or extra:
        raise ValueError(f"docs/gen/scenario_options.py: undocumented scenario options {missing}, "
                         f"documented options no scenario has {extra}")


def _range(name: str) -> str:
    from sim import options

    ranges, counts = getattr(options, "_RANGES", {}), getattr(options, "_COUNTS", {})
    if name in ranges:
        lo, hi, open_low = ranges[name]
        return f"{'(' if open_low else '['}{lo:g}, {hi:g}]"
    if name in counts:
        lo, hi = counts[name]
        return f"{lo} … {hi}"
    return ""


def _code(value) -> str:
    return "`" + (f'"{value}"' if isinstance(value, str) else repr(value)) + "`"


def markdown() -> str:
    """The common options with their defaults, then each scenario's own defaults where they differ."""
    from sim.base import BASE_CONFIG

    check()
    scenarios = _scenarios()
    lines = ["### Options of every scenario\n", "| option | unit | default | allowed | meaning |", "|---|---|---|---|---|"]
    for name, default in BASE_CONFIG.items():
        unit, meaning = OPTIONS[name]
        lines.append(f"| `{name}` | {unit} | {_code(default)} | {_range(name) or '–'} | {meaning} |")
    backend_only: dict[str, dict[str, tuple[object, list[str]]]] = {}
    for name, cls in scenarios:
        for opt, value in getattr(cls, "backend_config", {}).items():
            entry = backend_only.setdefault(backend(cls), {}).setdefault(opt, (value, []))
            entry[1].append(name)
    for be, opts in backend_only.items():
        lines += ["", f"### Options of the {be} scenarios only\n", "| option | unit | default | allowed | meaning |",
                  "|---|---|---|---|---|"]
        for opt, (value, _) in opts.items():
            unit, meaning = OPTIONS[opt]
            lines.append(f"| `{opt}` | {unit} | {_code(value)} | {_range(opt) or '–'} | {meaning} |")
    lines += ["", "### Defaults of each scenario\n",
              "What each scenario sets differently from the common defaults above.\n",
              "| scenario | backend | gym id | revision | its own defaults |", "|---|---|---|---|---|"]
    import sim

    for name, cls in scenarios:
        own = {k: v for k, v in cls.defaults().items() if BASE_CONFIG.get(k, object()) != v
               and k not in getattr(cls, "backend_config", {})}
        text = ", ".join(f"`{k}={v!r}`" for k, v in own.items()) or "–"
        lines.append(f"| `{name}` | {backend(cls)} | `{sim.GYM_IDS[name]}` | {cls.revision} | {text} |")
    return "\n".join(lines) + "\n"


def events_markdown() -> str:
    """The scripted events of the hard scenarios, from each class's ``event_plan``."""
    rows = [(name, cls.event_plan) for name, cls in _scenarios() if getattr(cls, "event_plan", None) is not None]
    lines = ["| scenario | event | first at (s) | then every (s) | lasts (s) | braking (m/s²) | "
             "survivable at (m/s²) | farthest target ahead (m) |", "|---|---|---|---|---|---|---|---|"]
    for name, plan in rows:
        p = dataclasses.asdict(plan)
        braking = f"{p['decel']:g} to {p['brake_speed']:g} m/s" if plan.kind == "brake" else (
            f"{p['cut_in_decel']:g} while moving in" if p["cut_in_decel"] else "none (keeps its speed)")
        survivable = f"{p['survivable_decel']:g}" if plan.kind == "cut-in" else "–"
        far = p["max_gap"] if p["max_gap"] is not None else (60 if plan.kind == "brake" else 20)
        lines.append(f"| `{name}` | {plan.kind} | {p['first'][0]:g}–{p['first'][1]:g} | {p['every'][0]:g}–{p['every'][1]:g} "
                     f"| {p['duration']:g} | {braking} | {survivable} | {far:g} |")
    return "\n".join(lines) + "\n"


def styles_markdown() -> str:
    """The driver-style parameters at the two ends of the aggressiveness scale (``sim.styles.driver_params``)."""
    from sim.styles import LABEL_CENTRE, driver_params

    ends = [driver_params(0.0), *(driver_params(LABEL_CENTRE[k]) for k in LABEL_CENTRE), driver_params(1.0)]
    heads = ["0", *(f"{k} ({v:.2f})" for k, v in LABEL_CENTRE.items()), "1"]
    lines = ["| parameter | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    for f in dataclasses.fields(ends[0]):
        if f.name == "aggressiveness":
            continue
        lines.append(f"| `{f.name}` | " + " | ".join(f"{getattr(p, f.name):.2f}" for p in ends) + " |")
    return "\n".join(lines) + "\n"


def scenarios_markdown() -> str:
    """Every scenario with its backend, episode length and the first line of its class docstring."""
    import sim

    hard = set(getattr(sim, "HARD_SCENARIOS", ()))
    lines = ["| scenario | backend | kind | episode (s) | what it is |", "|---|---|---|---|---|"]
    for name, cls in _scenarios():
        doc = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
        doc = doc.replace("``", "`")
        if doc.startswith(f"`{name}`: "):
            doc = doc[len(name) + 4:]
            doc = doc[:1].upper() + doc[1:]
        plan, parent = getattr(cls, "event_plan", None), cls.__mro__[1]
        if plan is not None and getattr(parent, "event_plan", None) is None and hasattr(parent, "defaults"):
            own, base = cls.defaults(), parent.defaults()
            extra = [f"{own['density']:g} × traffic"] if own["density"] != base["density"] else []
            extra += [f"every driver {own['mix']}"] if own["mix"] != base["mix"] and isinstance(own["mix"], str) else []
            doc = f"`{parent.name}`" + (f", {', '.join(extra)}" if extra else "") + f", with scripted {plan.kind} events"
        kind = "hard" if name in hard else "default"
        lines.append(f"| `{name}` | {backend(cls)} | {kind} | {cls.defaults()['duration']:g} | {doc} |")
    return "\n".join(lines) + "\n"


def collision_constants_markdown() -> str:
    """The thresholds of the fault rules (``sim.collisions``), with the comment beside each."""
    import inspect
    import io
    import tokenize

    from sim import collisions

    source = inspect.getsource(collisions)
    comments = {tok.start[0]: tok.string.lstrip("# ").strip()
                for tok in tokenize.generate_tokens(io.StringIO(source).readline) if tok.type == tokenize.COMMENT}
    lines = ["| constant | value | what |", "|---|---|---|"]
    for number, line in enumerate(source.splitlines(), 1):
        name = line.split("=")[0].strip()
        if name.isupper() and name.isidentifier() and isinstance(getattr(collisions, name, None), (int, float)):
            unit, _, what = comments.get(number, "").partition(":")
            lines.append(f"| `{name}` | {getattr(collisions, name):g} {unit.strip()} | {what.strip()} |")
    return "\n".join(lines) + "\n"
