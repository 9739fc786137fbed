"""A study protocol: the committed TOML file that fixes a study before it runs.

It names the design (fork lead, branch horizon, the prefix's reference agent, the checkpoint), the
arms, the hypotheses and their endpoints, the secondary cells, the speed-matched comparisons, the
candidate scenarios with the rule that qualifies them, the stopping rule and the criticality bands
(``benchmarks/protocols/primary.toml`` is the primary study's). :func:`load` reads and checks it:
an unknown scenario, mode, arm or endpoint, or a K that the checkpoint cannot serve, is one
:class:`~common.errors.InputError` naming the file and the field, before anything runs.
"""

from __future__ import annotations

import hashlib
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

from common.errors import InputError

# the per-branch fields a protocol may name as an endpoint (binary ones first)
BINARY_ENDPOINTS = ("at_fault", "collision", "near_miss")
CONTINUOUS_ENDPOINTS = ("tit_s2", "tet_s", "min_ttc_s", "max_drac_mps2", "min_gap_m", "impact_speed_mps",
                        "mean_speed", "progress_m", "max_abs_jerk_mps3", "slow_time_s", "in_loop_min_ade_m")


@dataclass(frozen=True)
class Comparison:
    name: str
    a: str  # arm names: a minus b
    b: str
    k: int | None = None


@dataclass(frozen=True)
class SpeedMatch:
    k: int
    controlled: str
    random: tuple[str, ...]


@dataclass
class Protocol:
    path: Path
    sha256: str
    name: str
    question: str
    design: dict
    arms: list[dict]
    hypotheses: list[Comparison]
    endpoints: dict
    secondary: list[Comparison]
    speed_matched: list[SpeedMatch]
    scenarios: dict
    stopping: dict
    criticality_bands: list[float] = field(default_factory=list)

    def arm(self, name: str) -> dict:
        return next(a for a in self.arms if a["name"] == name)

    @property
    def arm_names(self) -> list[str]:
        return [a["name"] for a in self.arms]


def _need(table: dict, key: str, where: str, kind: type | tuple):
    if key not in table:
        raise InputError(f"{where}: missing field {key!r}")
    value = table[key]
    if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
        expected = " or ".join(t.__name__ for t in (kind if isinstance(kind, tuple) else (kind,)))
        raise InputError(f"{where}.{key}: expected {expected}, got {value!r}")
    return value


def _comparisons(doc: dict, section: str, arms: set[str], src: str) -> list[Comparison]:
    out = []
    for i, c in enumerate(doc.get(section, [])):
        where = f"{src}: {section}[{i}]"
        for side in ("a", "b"):
            if _need(c, side, where, str) not in arms:
                raise InputError(f"{where}.{side}: unknown arm {c[side]!r} (arms: {', '.join(sorted(arms))})")
        out.append(Comparison(_need(c, "name", where, str), c["a"], c["b"], c.get("k")))
    return out


def _check_arm(a: dict, where: str) -> None:
    from common.modes import Mode

    Mode.parse(_need(a, "mode", where, str), f"{where}.mode")
    if _need(a, "k", where, int) < 1:
        raise InputError(f"{where}.k: must be >= 1, got {a['k']}")
    if not 0.1 <= float(a.get("speed_factor", 1.0)) <= 2.0:
        raise InputError(f"{where}.speed_factor: expected 0.1 .. 2, got {a.get('speed_factor')}")


def _check_arms(arms: list[dict], src: str) -> None:
    seen = set()
    for i, a in enumerate(arms):
        where = f"{src}: arms[{i}]"
        name = _need(a, "name", where, str)
        if name in seen:
            raise InputError(f"{where}.name: arm {name!r} appears twice")
        seen.add(name)
        _check_arm(a, where)


def _check_k(k, arm_names: list[str], arms: list[dict], where: str) -> int:
    """The K of a comparison: its arms' common K; a K given in the file must be theirs."""
    ks = {a["name"]: a["k"] for a in arms}
    theirs = ", ".join(f"{n} K = {ks[n]}" for n in arm_names)
    if k is not None and (not isinstance(k, int) or isinstance(k, bool) or any(ks[n] != k for n in arm_names)):
        raise InputError(f"{where}.k: {k!r}, but its arms run {theirs}")
    if len({ks[n] for n in arm_names}) > 1:
        raise InputError(f"{where}: its arms run different K ({theirs}): it compares at one K")
    return ks[arm_names[0]]


def _check_serves(arms: list[dict], design: dict, src: str) -> None:
    """Every learned arm's K on its checkpoint: the predictor predicts once with it (InputError: it cannot)."""
    import numpy as np

    from benchmarks.engine.runs import CHECKPOINT_DIR
    from common.modes import Mode
    from predictor.api import Predictor

    for i, a in enumerate(arms):
        mode = Mode(a["mode"])
        if not mode.needs_model:
            continue
        path = CHECKPOINT_DIR / a.get("checkpoint", design["checkpoint"])
        if not path.is_file():
            raise InputError(f"{src}: arms[{i}].checkpoint: no checkpoint {path.name} in {CHECKPOINT_DIR}")
        history = np.cumsum(np.ones((1, 4, 2), np.float32), axis=1)
        try:
            Predictor.from_checkpoint(str(path)).predict(history, mode, mode.planner_k(a["k"]), seed=0)
        except InputError as exc:
            raise InputError(f"{src}: arms[{i}] ({a['name']}): K = {a['k']} cannot be served by "
                             f"{path.name}: {exc}") from None


def load(path: Path, check_model: bool = True) -> Protocol:
    """Read and check a protocol file (see the module docstring); ``check_model`` also asks the checkpoints."""
    import sim
    from common.modes import Mode

    src = str(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise InputError(f"{src}: cannot read the protocol ({exc.strerror})") from None
    try:
        doc = tomllib.loads(raw.decode())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{src}: not a TOML file: {exc}") from None
    study = _need(doc, "study", src, dict)
    design = _need(doc, "design", src, dict)
    for key, kind in (("lead_s", (int, float)), ("horizon_s", (int, float)), ("prefix_s", (int, float)),
                      ("checkpoint", str), ("seed", int), ("pilot_seed", int), ("reference", dict)):
        _need(design, key, f"{src}: design", kind)
    arms = _need(doc, "arms", src, list)
    _check_arms(arms, src)
    _check_arm(design["reference"], f"{src}: design.reference")
    names = {a["name"] for a in arms}
    hypotheses = _comparisons(doc, "hypotheses", names, src)
    if not hypotheses:
        raise InputError(f"{src}: hypotheses: at least one is needed")
    hypotheses = [replace(h, k=_check_k(h.k, [h.a, h.b], arms, f"{src}: hypotheses[{i}]"))
                  for i, h in enumerate(hypotheses)]
    endpoints = _need(doc, "endpoints", src, dict)
    if _need(endpoints, "primary", f"{src}: endpoints", str) not in BINARY_ENDPOINTS:
        raise InputError(f"{src}: endpoints.primary: unknown binary endpoint {endpoints['primary']!r} "
                         f"(choose from {', '.join(BINARY_ENDPOINTS)})")
    for key in ("key_secondary",):
        if _need(endpoints, key, f"{src}: endpoints", str) not in CONTINUOUS_ENDPOINTS:
            raise InputError(f"{src}: endpoints.{key}: unknown endpoint {endpoints[key]!r} "
                             f"(choose from {', '.join(CONTINUOUS_ENDPOINTS)})")
    for key in ("cost", "surrogate"):
        for e in endpoints.get(key, []):
            if e not in CONTINUOUS_ENDPOINTS:
                raise InputError(f"{src}: endpoints.{key}: unknown endpoint {e!r} "
                                 f"(choose from {', '.join(CONTINUOUS_ENDPOINTS)})")
    matched = []
    for i, m in enumerate(doc.get("speed_matched", [])):
        where = f"{src}: speed_matched[{i}]"
        # the fields are named after the two modes they compare
        arm, against = _need(m, Mode.CONTROLLED, where, str), _need(m, Mode.RANDOM, where, list)
        for name in [arm, *against]:
            if name not in names:
                raise InputError(f"{where}: unknown arm {name!r}")
        matched.append(SpeedMatch(_check_k(_need(m, "k", where, int), [arm, *against], arms, where), arm,
                                  tuple(against)))
    scenarios = _need(doc, "scenarios", src, dict)
    for i, s in enumerate(_need(scenarios, "candidates", f"{src}: scenarios", list)):
        if s not in sim.SCENARIOS:
            raise InputError(f"{src}: scenarios.candidates[{i}]: unknown scenario {s!r} "
                             f"(choose from {', '.join(sim.SCENARIOS)})")
        if sim.env_class(s).event_plan is None:
            raise InputError(f"{src}: scenarios.candidates[{i}]: {s!r} has no scripted events to branch on")
    for key in ("random_arm", "oracle_arm"):
        if _need(scenarios, key, f"{src}: scenarios", str) not in names:
            raise InputError(f"{src}: scenarios.{key}: unknown arm {scenarios[key]!r}")
    pilot = scenarios.get("pilot_arms", sorted(names))
    for i, arm in enumerate(pilot):
        if arm not in names:
            raise InputError(f"{src}: scenarios.pilot_arms[{i}]: unknown arm {arm!r}")
    needed = {scenarios["random_arm"], scenarios["oracle_arm"]} | {x for h in hypotheses for x in (h.a, h.b)}
    if needed - set(pilot):
        raise InputError(f"{src}: scenarios.pilot_arms: the pilot's rule needs {', '.join(sorted(needed - set(pilot)))}")
    stopping = _need(doc, "stopping", src, dict)
    for key in ("ci_half_width", "looks", "alpha", "max_error_share", "chunk_episodes"):
        _need(stopping, key, f"{src}: stopping", (int, float))
    proto = Protocol(path=Path(path), sha256=hashlib.sha256(raw).hexdigest(), name=_need(study, "name", src, str),
                     question=study.get("question", ""), design=design, arms=arms, hypotheses=hypotheses,
                     endpoints=endpoints, secondary=_comparisons(doc, "secondary", names, src),
                     speed_matched=matched, scenarios=scenarios, stopping=stopping,
                     criticality_bands=list(doc.get("criticality", {}).get("bands", [])))
    if check_model:
        _check_serves(arms, design, src)
    return proto
