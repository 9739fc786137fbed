"""The MPC problem set recorded from the closed loop: ``python -m benchmarks.speed.mpc_problems [--out FILE]``.

Every ``plan()`` call of ``prefcvae bench`` episodes, in order: the ego state, the lane
reference and the predicted obstacles (the predictor's K samples of the nearest vehicles),
one episode per (scenario, mode, K) cell, the default and the hard scenarios, controlled
and random samples at K = 5 and 9. The warm start is not stored: replaying an episode's
problems in order through one planner (:func:`replay`) rebuilds it as the loop does, from
the planner's own previous solution, so a changed planner is timed with its own warm
starts. The status the recording planner returned is kept (``recorded_status``).

The file (``runs/mpc_problems.npz`` by default, written atomically) holds flat arrays;
:func:`load` turns them back into :class:`Episode` objects. The same command on the same
machine regenerates it bit for bit; another CPU or library build may flip a plan and so
the rest of that episode (the loop is chaotic), which changes the problems but not what
they are: real planning problems of these scenarios.
"""

from __future__ import annotations

import argparse
import io
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

import sim
from common import atomic
from common.errors import InputError
from common.modes import Mode

DEFAULT_PATH = Path("runs") / "mpc_problems.npz"  # regenerated, not committed (about 26 MB)
SCENARIOS = sim.SCENARIOS  # the default and the hard scenarios
MODES = (Mode.CONTROLLED.value, Mode.RANDOM.value)
KS = (5, 9)
DURATION_S = 10.0  # s per recorded episode: 50 plans at the loop's 5 Hz


@dataclass
class Problem:
    """One plan() call's input (planner types) and what the recording planner answered."""

    ego: object  # planner.EgoState
    reference: object  # planner.Reference
    obstacles: object  # planner.Obstacles
    recorded_status: str


@dataclass
class Episode:
    """The problems of one recorded episode, in the order they were planned."""

    scenario: str
    mode: str
    k: int
    seed: int
    problems: list[Problem]

    @property
    def cell(self) -> str:
        return f"{self.scenario}|{self.mode}|k{self.k}"


class RecordingPlanner:
    """Stands in for an MPCPlanner in the agent: forwards every call and keeps its inputs."""

    def __init__(self, planner) -> None:
        self.planner = planner
        self.cfg = planner.cfg
        self.problems: list[Problem] = []

    def reset(self) -> None:
        self.planner.reset()

    def solver_identity(self) -> dict:
        return self.planner.solver_identity()

    def plan(self, ego, reference, obstacles, sanitize: bool = False):
        plan = self.planner.plan(ego, reference, obstacles, sanitize)
        self.problems.append(Problem(ego, reference, obstacles, plan.status))
        return plan


def drive_wrapped(spec, caches, wrap):
    """Drive one bench episode of ``spec`` (the shipped agent) with its planner replaced by ``wrap(planner)``,
    a stand-in that forwards every call; returns the stand-in."""
    from benchmarks.engine.episode import drive
    from benchmarks.engine.mpc_agent import PredictionMPCAgent

    agent = PredictionMPCAgent.from_spec(spec, caches)
    agent.planner = wrap(agent.planner)
    drive(spec.scenario, spec.seed, spec.sim_options, agent, None, [])
    return agent.planner


def record_episode(scenario: str, mode: str, k: int, seed: int, duration: float, checkpoint: str | None,
                   caches) -> Episode:
    """Drive one bench episode (the shipped agent and defaults) and keep its planning problems."""
    from benchmarks.engine.episode import EpisodeSpec

    spec = EpisodeSpec(scenario=scenario, mode=mode, k=k, episode=0, seed=seed, checkpoint=checkpoint,
                       sim_options={"duration": duration})
    return Episode(scenario, mode, k, seed, drive_wrapped(spec, caches, RecordingPlanner).problems)


def record(scenarios=SCENARIOS, modes=MODES, ks=KS, seed: int = 0, duration: float = DURATION_S,
           checkpoint: str | None = None, progress: bool = True) -> list[Episode]:
    """One recorded episode per (scenario, mode, K); the seed is the bench's episode 0 of each scenario."""
    from benchmarks.engine.episode import episode_seed
    from benchmarks.engine.mpc_agent import AgentCaches
    from benchmarks.engine.runs import resolve_checkpoint

    caches = AgentCaches()
    cells = [(s, m, k) for s in scenarios for m in modes for k in ks]
    out = []
    for s, m, k in tqdm(cells, desc="recording plan() calls", disable=not progress):
        ckpt = resolve_checkpoint(s, None if checkpoint is None else Path(checkpoint))
        out.append(record_episode(s, m, k, episode_seed(seed, s, 0), duration, ckpt, caches))
    return out


# ---------------------------------------------------------------- storage

def _pack(episodes: list[Episode]) -> dict[str, np.ndarray]:
    """Flat arrays of the episodes (lane sets stored once, obstacles concatenated with counts)."""
    lane_sets: dict[bytes, int] = {}
    lane_arrays, width_arrays = [], []
    cols: dict[str, list] = {k: [] for k in ("episode", "ego", "ego_lane", "desired_speed", "speed_limit",
                                               "lane_set", "lane_mask", "n_obstacles", "n_samples", "obs_dt",
                                               "status")}
    centers, headings, sizes = [], [], []
    for e_i, ep in enumerate(episodes):
        for pr in ep.problems:
            ref, obs = pr.reference, pr.obstacles
            lanes = np.asarray(ref.lanes, dtype=np.float64)
            key = lanes.shape[0].to_bytes(2, "little") + lanes.tobytes() + np.asarray(ref.widths, float).tobytes()
            if key not in lane_sets:
                lane_sets[key] = len(lane_arrays)
                lane_arrays.append(lanes)
                width_arrays.append(np.asarray(ref.widths, dtype=np.float64))
            c = np.asarray(obs.centers, dtype=np.float64)
            m, k = c.shape[:2]
            mask = np.ones(lanes.shape[0]) if ref.lane_mask is None else np.asarray(ref.lane_mask, float)
            for name, value in (("episode", e_i), ("ego", pr.ego.as_array()), ("ego_lane", int(ref.ego_lane)),
                                ("desired_speed", float(ref.desired_speed)), ("speed_limit", float(ref.speed_limit)),
                                ("lane_set", lane_sets[key]), ("lane_mask", mask), ("n_obstacles", m),
                                ("n_samples", k), ("obs_dt", float(obs.dt)), ("status", pr.recorded_status)):
                cols[name].append(value)
            centers.append(c.reshape(-1, 2))
            heads = (np.full(c.shape[:3], np.nan) if obs.headings is None
                     else np.asarray(obs.headings, dtype=np.float64))
            headings.append(heads.reshape(-1))
            sizes.append(np.asarray(obs.sizes, dtype=np.float64).reshape(-1, 2))
    steps = {np.asarray(p.obstacles.centers).shape[2] for ep in episodes for p in ep.problems
             if len(p.obstacles.centers)}
    if len(steps) > 1:
        raise ValueError(f"recorded obstacles have different horizons {sorted(steps)}")
    return {
        "cells": np.array([f"{ep.scenario}|{ep.mode}|{ep.k}|{ep.seed}" for ep in episodes]),
        "lane_points": np.concatenate([a.reshape(-1, 2) for a in lane_arrays]),
        "lane_shape": np.array([a.shape[:2] for a in lane_arrays], dtype=np.int64),
        "lane_widths": np.concatenate(width_arrays),
        "lane_mask": np.concatenate(cols.pop("lane_mask")),
        "centers": np.concatenate(centers), "headings": np.concatenate(headings),
        "sizes": np.concatenate(sizes), "steps": np.array(steps.pop() if steps else 12),
        **{name: np.array(v) for name, v in cols.items()},
    }


def save(episodes: list[Episode], path: Path) -> None:
    """Write the episodes to ``path`` (compressed npz, atomically)."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **_pack(episodes))
    atomic.write_bytes(path, buf.getvalue())


def load(path: Path = DEFAULT_PATH) -> list[Episode]:
    """The recorded episodes of ``path``; InputError naming the file when it is missing or not a problem set."""
    from planner import EgoState, Obstacles, Reference

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no MPC problem set (record one: python -m benchmarks.speed.mpc_problems --out {path})")
    try:
        with np.load(path) as z:
            d = {name: z[name] for name in z.files}
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable .npz problem set ({exc})") from None
    needed = {"cells", "lane_points", "lane_shape", "lane_widths", "centers", "episode", "ego"}
    if not needed <= set(d):
        raise InputError(f"{path}: not an MPC problem set (missing {', '.join(sorted(needed - set(d)))})")
    shapes = d["lane_shape"]
    ends = np.cumsum(shapes[:, 0] * shapes[:, 1])
    lane_sets = [(d["lane_points"][e - s0 * s1:e].reshape(s0, s1, 2),
                  d["lane_widths"][w - s0:w])
                 for (s0, s1), e, w in zip(shapes, ends, np.cumsum(shapes[:, 0]))]
    episodes = []
    for text in d["cells"]:
        scenario, mode, k, seed = str(text).split("|")
        episodes.append(Episode(scenario, mode, int(k), int(seed), []))
    steps = int(d["steps"])
    c_at = h_at = s_at = mask_at = 0
    for i in range(len(d["episode"])):
        lanes, widths = lane_sets[int(d["lane_set"][i])]
        n_l = lanes.shape[0]
        m, k = int(d["n_obstacles"][i]), int(d["n_samples"][i])
        n_pts = m * k * steps
        centers = d["centers"][c_at:c_at + n_pts].reshape(m, k, steps, 2)
        heads = d["headings"][h_at:h_at + n_pts].reshape(m, k, steps)
        sizes = d["sizes"][s_at:s_at + m]
        mask = d["lane_mask"][mask_at:mask_at + n_l]
        c_at, h_at, s_at, mask_at = c_at + n_pts, h_at + n_pts, s_at + m, mask_at + n_l
        ref = Reference(lanes, widths, int(d["ego_lane"][i]), float(d["desired_speed"][i]),
                        float(d["speed_limit"][i]), mask)
        obs = Obstacles(centers, sizes, None if np.isnan(heads).any() else heads, float(d["obs_dt"][i]))
        episodes[int(d["episode"][i])].problems.append(
            Problem(EgoState(*d["ego"][i].tolist()), ref, obs, str(d["status"][i])))
    return episodes


def replay(planner, episode: Episode, on_plan=None) -> list:
    """The plans of ``planner`` on the episode's problems in order, from a reset (so warm starts are its own).

    ``on_plan(problem, plan)`` is called after each (e.g. to time the calls)."""
    planner.reset()
    plans = []
    for pr in episode.problems:
        plan = planner.plan(pr.ego, pr.reference, pr.obstacles)
        if on_plan is not None:
            on_plan(pr, plan)
        plans.append(plan)
    return plans


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.speed.mpc_problems", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_PATH, help="the .npz to write (default: %(default)s)")
    parser.add_argument("--scenarios", default=",".join(SCENARIOS), help="comma-separated scenarios")
    parser.add_argument("--modes", default=",".join(MODES), help="comma-separated prediction modes")
    parser.add_argument("--k", default=",".join(map(str, KS)), help="comma-separated K")
    parser.add_argument("--duration", type=float, default=DURATION_S, help="seconds per episode")
    parser.add_argument("--seed", type=int, default=0, help="bench base seed (episode 0 of each scenario)")
    parser.add_argument("--checkpoint", default=None, help="predictor checkpoint (default: the bench's)")
    args = parser.parse_args(argv)
    try:
        scenarios = [s for s in args.scenarios.split(",") if s]
        for s in scenarios:
            sim.env_class(s)
        ks = [int(v) for v in args.k.split(",") if v]
        episodes = record(scenarios, [m for m in args.modes.split(",") if m], ks, args.seed, args.duration,
                          args.checkpoint)
    except (InputError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    save(episodes, args.out)
    n = sum(len(e.problems) for e in episodes)
    print(f"{n} problems from {len(episodes)} episodes -> {args.out} ({args.out.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
