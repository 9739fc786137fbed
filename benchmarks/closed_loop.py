"""`prefcvae bench`: closed-loop safety benchmark, controlled vs random predicted samples.

For every scenario x mode x K the same episode indices (same simulator seeds, so the
comparison is paired) are driven by the MPC planning against the predictor's futures
(see :mod:`benchmarks.episode`). Each finished episode is appended to
``OUT/episodes.jsonl`` at once; ``--resume`` skips those already there. At the end
``OUT/results.{json,csv,md}`` and the plots are written (:mod:`benchmarks.report`).

Default checkpoint for every scenario: :data:`SIM_CHECKPOINT` (``--checkpoint`` overrides
all); a missing file falls back to ``nuscenes-prefcvae.pt``, then to any checkpoint in
``predictor/checkpoints/``, with a warning.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import os
import platform
import shlex
import subprocess
import sys
import time
import warnings
from pathlib import Path

import sim
from benchmarks.agents import load_factory
from benchmarks.episode import EpisodeSpec, episode_seed
from benchmarks.episode_store import open_store
from benchmarks.mpc_agent import AgentCaches
from benchmarks.report import build_results, summary_table, write_all
from benchmarks.workers import run_all
from common.errors import InputError
from common.modes import NAMES, Mode
from planner.types import REVISION as PLANNER_REVISION

CHECKPOINT_DIR = Path(__file__).resolve().parents[1] / "predictor" / "checkpoints"
# which model drives each scenario by default: highway speeds are far outside nuScenes
# (median ~5 m/s), so the simulator-tuned model is preferred everywhere it exists
SIM_CHECKPOINT = "sim-prefcvae.pt"
FALLBACK_CHECKPOINT = "nuscenes-prefcvae.pt"
K_SWEEP = (1, 3, 5, 9)
# sized on this 2-core machine (see the README): full run ~15 min, --quick < 3 min
PRESETS = {
    "full": {"episodes": 4, "duration": 10.0, "k_sweep": True, "sweep_scenarios": ("highway",)},
    "quick": {"episodes": 1, "duration": 3.0, "k_sweep": False, "sweep_scenarios": ()},
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("results/bench"), help="output folder (default results/bench)")
    p.add_argument("--scenarios", default=None, help="comma list (default: sim.DEFAULT_SCENARIOS; the hard ones "
                   "are sim.HARD_SCENARIOS)")
    p.add_argument("--modes", default=None, help=f"comma list of {', '.join(NAMES)} (default all; none with --agent)")
    p.add_argument("--agent", default=None, metavar="MODULE:FACTORY",
                   help="also run your own agent: FACTORY(spec) returns an object with reset(seed, info) and "
                        "act(obs, info) -> action (see benchmarks.agents)")
    p.add_argument("--k", default="5", help="samples per vehicle, comma list allowed (default 5; the first is the headline K)")
    p.add_argument("--k-sweep", action=argparse.BooleanOptionalAction, default=None,
                   help=f"also run controlled/random at K in {K_SWEEP} (default: on in the full run, on "
                        "--sweep-scenarios only)")
    p.add_argument("--sweep-scenarios", default=None, help="scenarios of the K sweep (default: highway in the full run)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per (scenario, mode, K)")
    p.add_argument("--quick", action="store_true", help="a smoke run: 1 short episode per cell (< 3 min)")
    p.add_argument("--duration", type=float, default=None, help="episode length in s (scenario option)")
    p.add_argument("--max-steps", type=int, default=None, help="cap on env steps per episode")
    p.add_argument("--checkpoint", type=Path, default=None, help="predictor checkpoint for every scenario")
    p.add_argument("--predict-every", type=int, default=5, help="env steps between predictions (5 = 2 Hz, 1 = every step)")
    p.add_argument("--plan-every", type=int, default=2, choices=(1, 2), help="env steps between MPC solves (0.1 or 0.2 s)")
    p.add_argument("--predict-agents", type=int, default=8, help="nearest vehicles predicted and constrained (M)")
    p.add_argument("--speed-factor", type=float, default=1.0, help="desired speed = factor x speed limit")
    p.add_argument("--no-map", dest="use_map", action="store_false",
                   help="the learned modes' predictor gets no map (default: the observed lanes, rasterised)")
    p.add_argument("--sim-option", action="append", default=[], metavar="KEY=VALUE",
                   help="scenario option for sim.make (JSON value), e.g. density=1.5 or mix='\"aggressive\"'")
    p.add_argument("--planner-option", action="append", default=[], metavar="KEY=VALUE",
                   help="PlannerConfig field (JSON value), e.g. solver='\"ipopt\"'")
    p.add_argument("--workers", type=int, default=2, help="worker processes (0 = in this process)")
    p.add_argument("--ray-address", default=None, help="run episodes as Ray tasks on this cluster")
    p.add_argument("--episode-timeout", type=float, default=900.0, help="s before a worker is killed")
    p.add_argument("--resume", action="store_true", help="skip episodes already finished in OUT/episodes.jsonl")
    p.add_argument("--seed", type=int, default=0, help="base seed (same command + seed = same numbers)")
    p.add_argument("--record", action="store_true", help="save one GIF per mode (episode 0 of the first scenario)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _split(text: str, what: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise InputError(f"{what}: empty list")
    return list(dict.fromkeys(items))


def _options(items: list[str], flag: str) -> dict:
    """KEY=VALUE pairs, VALUE parsed as JSON when it parses, else kept as a string."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise InputError(f"{flag}: expected KEY=VALUE, got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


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


def _check_planner_options(options: dict, predict_agents: int) -> None:
    """The planner options as every episode will use them, checked once (InputError, nothing started)."""
    from planner import make_config

    try:
        make_config(**{"samples": 1, "max_obstacles": predict_agents, "time_budget_ms": None, **options})
    except InputError as exc:
        raise InputError(f"--planner-option: {exc}") from None


def _ints(text: str, flag: str) -> list[int]:
    try:
        ks = [int(t) for t in _split(text, flag)]
    except ValueError as exc:
        raise InputError(f"{flag}: expected integers, got {text!r}") from exc
    if any(k < 1 for k in ks):
        raise InputError(f"{flag}: K must be >= 1, got {text!r}")
    return ks


def resolve(args: argparse.Namespace) -> dict:
    """Validated, fully resolved configuration of the run (what results.json records)."""
    import sim

    preset = PRESETS["quick" if args.quick else "full"]
    scenarios = _split(args.scenarios, "--scenarios") if args.scenarios else list(sim.DEFAULT_SCENARIOS)
    for s in scenarios:
        if s not in sim.SCENARIOS:
            raise InputError(f"--scenarios: unknown scenario {s!r} (choose from {', '.join(sim.SCENARIOS)})")
    if args.modes is None:
        modes = [] if args.agent else list(NAMES)
    else:
        modes = [Mode.parse(m, "--modes").value for m in _split(args.modes, "--modes")]
    if args.agent:
        load_factory(args.agent)  # a bad --agent is one InputError now, not an error row per episode
    ks = _ints(args.k, "--k")
    k_sweep = preset["k_sweep"] if args.k_sweep is None else args.k_sweep
    if args.sweep_scenarios:
        sweep_sc = _split(args.sweep_scenarios, "--sweep-scenarios")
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
    sim_options.update(_options(args.sim_option, "--sim-option"))
    for s in scenarios:  # every option of every scenario, before anything starts
        sim.check_options(s, **sim_options)
    planner_options = _options(args.planner_option, "--planner-option")
    _check_planner_options(planner_options, args.predict_agents)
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
        "quick": bool(args.quick), "record": bool(args.record),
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


def spec_hash(spec: EpisodeSpec) -> str:
    """Fingerprint of what determines an episode's outcome (not where or whether it is recorded)."""
    d = spec.to_dict()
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


def _versions() -> dict:
    """Versions of the parts that decide the numbers."""
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for dist in ("prefcvae", "numpy", "torch", "casadi", "highway-env", "gymnasium", "eclipse-sumo", "libsumo"):
        try:
            out[dist] = md.version(dist)
        except md.PackageNotFoundError:
            out[dist] = None
    try:
        out["git_commit"] = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                           cwd=Path(__file__).resolve().parents[1], timeout=5).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        out["git_commit"] = None
    return out


def _machine() -> str:
    return f"{platform.machine()} {platform.processor() or ''} {os.cpu_count()} CPUs, {platform.system()}".replace("  ", " ")


def command_line(name: str) -> str:
    """The ``prefcvae NAME ...`` command of this process, for results.json."""
    if len(sys.argv) > 1 and sys.argv[1] == name:
        return f"prefcvae {name} " + " ".join(shlex.quote(a) for a in sys.argv[2:])
    return f"prefcvae {name}"


def write_results(cfg: dict, out: Path, rows: list[dict], extra: dict, command: str = "bench") -> dict:
    """results.json/csv/md and the plots of these episode rows; returns the results object."""
    config = {**cfg, "command": command_line(command), "out": str(out), **extra, "machine": _machine(),
              "versions": _versions()}
    results = build_results(config, rows, cfg["scenarios"])
    write_all(out, results)
    return results


def finish(name: str, results: dict, rows: list[dict], wall: float, out: Path) -> int:
    """Print the summary table and the counts; exit code 1 when every episode failed."""
    errors = sum(1 for r in rows if r["status"] != "ok")
    print(summary_table(results), file=sys.stderr)
    print(f"prefcvae {name}: {len(rows) - errors} episodes ok, {errors} errors, {wall:.0f} s -> {out}/results.md",
          file=sys.stderr)
    if rows and errors == len(rows):
        first = next(r for r in rows if r["status"] != "ok")
        print(f"prefcvae {name}: every episode failed; the first: {first['key']}: {first['error']}", file=sys.stderr)
        return 1
    return 0


def run(args: argparse.Namespace) -> int:
    cfg = resolve(args)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    todo = specs(cfg, out)
    hashes = {s.key: spec_hash(s) for s in todo}
    store, done = open_store(out / "episodes.jsonl", hashes, args.resume)
    pending = [s for s in todo if s.key not in done]
    print(f"prefcvae bench: {len(todo)} episodes ({len(done)} already done), "
          f"{len(cells(cfg))} cells, workers={cfg['workers']}", file=sys.stderr)
    if cfg["workers"] <= 0 and not cfg["ray_address"] and os.environ.get("PYTHONHASHSEED") != "0":
        warnings.warn("--workers 0 without PYTHONHASHSEED=0: numbers may differ (slightly) from worker runs",
                      stacklevel=2)
    t0 = time.perf_counter()
    try:
        run_all(pending, store, workers=cfg["workers"], ray_address=cfg["ray_address"],
                timeout_s=args.episode_timeout, progress=not args.no_progress)
    finally:
        store.close()
    wall = time.perf_counter() - t0
    final = {**done, **{r["key"]: r for r in store.rows}}
    rows = [final[s.key] for s in todo if s.key in final]
    results = write_results(cfg, out, rows, {"resumed_episodes": len(done), "wall_s": round(wall, 1)})
    return finish("bench", results, rows, wall, out)
