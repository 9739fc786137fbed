"""A bench run's configuration and its episodes: options resolved and checked, cells, specs, fingerprints.

:func:`resolve` turns parsed `prefcvae bench` arguments into the run's configuration (what
results.json records; every bad option is one InputError before anything starts);
:func:`cells` and :func:`specs` list the (scenario, mode, K) cells and every episode;
:func:`spec_hash` fingerprints what decides an episode's outcome (resume skips finished ones).
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import warnings
from pathlib import Path

import sim
from benchmarks.engine.agents import load_factory
from benchmarks.engine.episode import EpisodeSpec, episode_seed
from benchmarks.engine.mpc_agent import AgentCaches, planner_options
from common.cli import parse_assignments
from common.errors import InputError
from common.modes import NAMES, Mode
from planner.types import REVISION as PLANNER_REVISION

CHECKPOINT_DIR = Path(__file__).resolve().parents[2] / "predictor" / "checkpoints"
# which model drives each scenario by default: highway speeds are far outside nuScenes
# (median ~5 m/s), so the simulator-tuned model is preferred everywhere it exists
SIM_CHECKPOINT = "sim-prefcvae.pt"
FALLBACK_CHECKPOINT = "nuscenes-prefcvae.pt"
K_SWEEP = (1, 3, 5, 9)
# what a run holds unless its flags say otherwise (`prefcvae bench --preset NAME`); timed on 2 cores
PRESETS = {
    # the default: the question (controlled vs random) where it can show, on two hard scenarios with
    # enough pairs for a pooled interval of about +-0.1, in about 3 min
    "hard": {"scenarios": ("cut-in", "braking"), "modes": (Mode.CONTROLLED, Mode.RANDOM), "episodes": 18,
             "duration": 10.0, "k_sweep": False, "sweep_scenarios": ()},
    # every mode on the six default scenarios, a K sweep on highway: about 8 min
    "full": {"scenarios": sim.DEFAULT_SCENARIOS, "modes": NAMES, "episodes": 4, "duration": 10.0,
             "k_sweep": True, "sweep_scenarios": ("highway",)},
    # a smoke run of the full grid: one 3-s episode per cell, about 1 min
    "quick": {"scenarios": sim.DEFAULT_SCENARIOS, "modes": NAMES, "episodes": 1, "duration": 3.0,
              "k_sweep": False, "sweep_scenarios": ()},
}
DEFAULT_PRESET = "hard"


def split_list(text: str, what: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise InputError(f"{what}: empty list")
    return list(dict.fromkeys(items))


def parse_sim_options(items: list[str]) -> dict:
    """``--sim-option`` KEY=VALUE pairs, VALUE parsed as JSON when it parses, else kept as a string (checked
    per scenario by ``sim.check_options``)."""
    return parse_assignments(items, lambda item: f"--sim-option: expected KEY=VALUE, got {item!r}")


def resolve_checkpoint(scenario: str, override: Path | None) -> str:
    """The checkpoint a scenario's learned modes use (SIM_CHECKPOINT unless --checkpoint)."""
    if override is not None:
        if not override.is_file():
            raise InputError(f"--checkpoint: file not found: {override}")
        return str(override.resolve())
    wanted = CHECKPOINT_DIR / SIM_CHECKPOINT
    if wanted.is_file():
        return str(wanted)
    for alt in [CHECKPOINT_DIR / FALLBACK_CHECKPOINT] + sorted(CHECKPOINT_DIR.glob("*.pt")):
        if alt.is_file():
            warnings.warn(f"{scenario}: {wanted.name} not found, using {alt.name}", stacklevel=2)
            return str(alt)
    raise InputError(f"--checkpoint: no checkpoint in {CHECKPOINT_DIR} for the learned modes "
                     f"(pass --checkpoint or --modes cv,static)")


def parse_planner_flags(items: list[str]) -> dict:
    """``--planner-option`` NAME=VALUE items as PlannerConfig fields, parsed and checked once by
    ``planner.parse_planner_options`` (InputError naming the flag, before anything starts)."""
    from planner import parse_planner_options

    try:
        return parse_planner_options(items)
    except InputError as exc:
        raise InputError(f"--planner-option: {exc}") from None


def ints(text: str, flag: str) -> list[int]:
    try:
        ks = [int(t) for t in split_list(text, flag)]
    except ValueError as exc:
        raise InputError(f"{flag}: expected integers, got {text!r}") from exc
    if any(k < 1 for k in ks):
        raise InputError(f"{flag}: K must be >= 1, got {text!r}")
    return ks


def resolve(args: argparse.Namespace) -> dict:
    """Validated, fully resolved configuration of the run (what results.json records)."""
    import sim

    preset_name = "quick" if args.quick else getattr(args, "preset", DEFAULT_PRESET)
    preset = PRESETS[preset_name]
    scenarios = split_list(args.scenarios, "--scenarios") if args.scenarios else list(preset["scenarios"])
    for s in scenarios:
        if s not in sim.SCENARIOS:
            raise InputError(f"--scenarios: unknown scenario {s!r} (choose from {', '.join(sim.SCENARIOS)})")
    if args.modes is None:
        modes = [] if args.agent else list(preset["modes"])
    else:
        modes = [Mode.parse(m, "--modes").value for m in split_list(args.modes, "--modes")]
    if args.agent:
        load_factory(args.agent)  # a bad --agent is one InputError now, not an error row per episode
    ks = ints(args.k, "--k")
    k_sweep = preset["k_sweep"] if args.k_sweep is None else args.k_sweep
    if args.sweep_scenarios:
        sweep_sc = split_list(args.sweep_scenarios, "--sweep-scenarios")
        bad = [s for s in sweep_sc if s not in scenarios]
        if bad:
            raise InputError(f"--sweep-scenarios: {bad[0]!r} is not among --scenarios")
    elif args.k_sweep:  # asked for explicitly: sweep every scenario
        sweep_sc = scenarios
    else:
        sweep_sc = [s for s in preset["sweep_scenarios"] if s in scenarios]
    if args.workers < 0:
        raise InputError(f"--workers: must be >= 0 (0 = in this process), got {args.workers}")
    episodes = preset["episodes"] if args.episodes is None else args.episodes
    if episodes < 1:
        raise InputError(f"--episodes: must be >= 1, got {episodes}")
    for flag, v in (("--predict-every", args.predict_every), ("--predict-agents", args.predict_agents)):
        if v < 1:
            raise InputError(f"{flag}: must be >= 1, got {v}")
    if args.max_steps is not None and args.max_steps < 1:
        raise InputError(f"--max-steps: must be >= 1, got {args.max_steps}")
    sim_options = {"duration": preset["duration"] if args.duration is None else args.duration}
    sim_options.update(parse_sim_options(args.sim_option))
    for s in scenarios:  # every option of every scenario, before anything starts
        sim.check_options(s, **sim_options)
    planner_options = parse_planner_flags(args.planner_option)
    learned = any(Mode(m).needs_model for m in modes)
    checkpoints = {s: resolve_checkpoint(s, args.checkpoint) if learned else None for s in scenarios}
    caches = AgentCaches()
    for path in sorted({c for c in checkpoints.values() if c}):
        caches.predictor(path)  # a bad checkpoint is one InputError now, not an error row per episode
    return {
        "scenarios": scenarios, "modes": modes, "agent": args.agent, "k": ks, "primary_k": ks[0],
        "k_sweep": list(K_SWEEP) if k_sweep else [], "sweep_scenarios": sweep_sc if k_sweep else [],
        "episodes": episodes, "seed": args.seed, "max_steps": args.max_steps,
        "predict_every": args.predict_every, "plan_every": args.plan_every,
        "predict_agents": args.predict_agents, "speed_factor": args.speed_factor, "use_map": args.use_map,
        "sim_options": sim_options, "planner_options": planner_options,
        "checkpoints": checkpoints, "workers": args.workers, "ray_address": args.ray_address,
        "preset": preset_name, "quick": preset_name == "quick", "record": bool(args.record),
    }


def cells(cfg: dict) -> list[tuple[str, str, int]]:
    """(scenario, mode, K) cells; K-independent modes run once, at the headline K, and so do the sampled
    modes outside ``cfg["sweep_modes"]`` (default: all) or ``cfg["sweep_scenarios"]``; a user's agent
    (its ``module:factory`` as the mode label) once per scenario at the headline K."""
    out = []
    for s in cfg["scenarios"]:
        for m in cfg["modes"]:
            sampled = Mode(m).sampled
            ks = cfg["k"] if sampled else [cfg["primary_k"]]
            if sampled and s in cfg["sweep_scenarios"] and m in cfg.get("sweep_modes", NAMES):
                ks = sorted(set(ks) | set(cfg["k_sweep"]), key=lambda k: (k != cfg["primary_k"], k))
            out += [(s, m, k) for k in ks]
        if cfg.get("agent"):
            out.append((s, cfg["agent"], cfg["primary_k"]))
    return out


def specs(cfg: dict, out: Path) -> list[EpisodeSpec]:
    """Every episode of the run, interleaved by episode index so partial runs stay paired."""
    result = []
    recorded: set[str] = set()
    for e in range(cfg["episodes"]):
        for s, m, k in cells(cfg):
            record = None
            if cfg["record"] and e == 0 and s == cfg["scenarios"][0] and m not in recorded:
                recorded.add(m)
                record = str(out / "gifs" / f"{s}_{m}_k{k}.gif")
            result.append(EpisodeSpec(
                scenario=s, mode=m, k=k, episode=e, seed=episode_seed(cfg["seed"], s, e),
                checkpoint=cfg["checkpoints"][s] if m == cfg.get("agent") or Mode(m).needs_model else None,
                max_steps=cfg["max_steps"], predict_every=cfg["predict_every"], plan_every=cfg["plan_every"],
                predict_agents=cfg["predict_agents"], speed_factor=cfg["speed_factor"], use_map=cfg.get("use_map", True),
                sim_options=dict(cfg["sim_options"]), planner_options=dict(cfg["planner_options"]), record=record,
                agent=m if m == cfg.get("agent") else None))
    return result


@functools.lru_cache(maxsize=16)
def _weights_id(path: str, size: int, mtime_ns: int) -> str:
    h = hashlib.sha1()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return f"{Path(path).name}@{h.hexdigest()[:16]}"


def checkpoint_id(path: str | None) -> str | None:
    """A checkpoint by its name and content, not its folder: a clone elsewhere resumes the same episodes."""
    if path is None or not Path(path).is_file():
        return path
    st = Path(path).stat()
    return _weights_id(str(path), st.st_size, st.st_mtime_ns)


# what serves the planner on a machine with a C compiler; runs of it keep the hashes they had before the
# solver was fingerprinted, any other (HPIPM where Riccati cannot compile, uncompiled functions) gets its own
DEFAULT_SOLVER = {"solver": "sqp", "qpsol": "riccati", "compiled": True}


@functools.lru_cache(maxsize=64)
def _solver(options_json: str, jit: bool) -> tuple:
    from planner import make_config, solver_identity

    return tuple(sorted(solver_identity(make_config(**json.loads(options_json))).items()))


def solver_of(mode: str, k: int, predict_agents: int, options: dict) -> dict:
    """The QP solver and whether the compiled functions serve, for an MPC agent of this mode, K and options
    here (:func:`planner.solver_identity`)."""
    spec = EpisodeSpec(scenario="", mode=mode, k=k, episode=0, seed=0, predict_agents=predict_agents,
                       planner_options=options)
    from planner.compiled import jit_enabled

    return dict(_solver(json.dumps(planner_options(spec), sort_keys=True, default=str), jit_enabled()))


def spec_solver(spec: EpisodeSpec) -> dict | None:
    """The solver identity of an episode's built-in agent (None for a user's agent)."""
    return None if spec.agent is not None else solver_of(spec.mode, spec.k, spec.predict_agents, spec.planner_options)


def compile_planners(option_sets: list[dict]) -> float:
    """Build one planner per distinct configuration here, before any worker starts, so that the planner's
    C code is compiled once per machine (the workers then load it from the cache); the seconds spent
    compiling (0 when everything was cached)."""
    from planner import MPCPlanner, compiled, make_config

    seen = {json.dumps(o, sort_keys=True, default=str): o for o in option_sets}
    with compiled.watch() as log:
        for options in seen.values():
            MPCPlanner(make_config(**options))
    return sum(r.seconds for r in log if r.compiled)


def spec_hash(spec: EpisodeSpec) -> str:
    """Fingerprint of what determines an episode's outcome (not where or whether it is recorded)."""
    d = spec.to_dict()
    solver = spec_solver(spec)
    if solver is not None and solver != DEFAULT_SOLVER:
        d["solver"] = solver
    d.pop("record")
    d["checkpoint"] = checkpoint_id(d["checkpoint"])
    if spec.agent is None and spec.mode in NAMES and not Mode(spec.mode).needs_model:
        d.pop("use_map")  # no model reads it (and runs from before the map was added keep their hashes)
    if spec.agent is None and PLANNER_REVISION > 1:  # revision 1 is absent: runs from before keep their hashes
        d["planner_revision"] = PLANNER_REVISION
    scenario_revision = sim.env_class(spec.scenario).revision if spec.scenario in sim.SCENARIOS else 1
    if scenario_revision > 1:  # likewise
        d["scenario_revision"] = scenario_revision
    return hashlib.sha1(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]




def task_solvers(task) -> dict[str, dict]:
    """Arm name -> its solver identity, for a branch task (the reference's under "reference")."""
    return {a["name"]: solver_of(a["mode"], a["k"], task.predict_agents, task.planner_options)
            for a in [*task.arms, task.reference]}


def branch_hash(task) -> str:
    """Fingerprint of what determines a branch task's rows: the task (checkpoints by content), the planner
    revision and the scenario's revision."""
    d = task.to_dict()
    for arm in [*d["arms"], d["reference"]]:
        arm["checkpoint"] = checkpoint_id(arm.get("checkpoint"))
    d["planner_revision"] = PLANNER_REVISION
    d["scenario_revision"] = sim.env_class(task.scenario).revision
    solvers = task_solvers(task)
    if any(s != DEFAULT_SOLVER for s in solvers.values()):
        d["solvers"] = solvers
    return hashlib.sha1(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]
