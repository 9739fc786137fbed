"""``prefcvae data highway|sumo``: record simulator traffic in the predictor's label format.

Layout written under ``--out`` (as ``../shared/data/README.md`` describes the nuScenes data):

- ``label/<train|val|test>/<scene>.txt``: 18-column rows at 2 Hz (frame, agent, class,
  -1 x7, width height length, x z y, yaw, target flag), split by episode, written by
  :func:`common.labels.write_label_file` (so :func:`common.labels.read_label_file` reads them);
- ``map_0.1/<scene>.png`` + ``meta_<scene>.txt``: the lanes rasterised at 3 px/m with
  row = (x - x_min) * 3, col = (y - y_min) * 3; RGB-read channels (lane divider, road divider,
  drivable) like the shared maps: drivable = lane surfaces, lane divider = lane edges, road
  divider empty (the scenarios have no opposing-direction medians);
- ``styles/<scene>.json``: each agent's aggressiveness and label (the sidecar), with its split and
  ``road_speed`` (m/s a normal driver wants there: :attr:`sim.base.DrivingEnv.road_speed`).

Agent 0 is the ego (driven by :mod:`sim.lane_follower`, target flag 0); agent ``k + 1`` is
simulator vehicle ``k`` (target flag 1). Only vehicles within ``--radius`` m of the ego are
written. Every file is written atomically (:mod:`common.atomic`), the label file last, and
episodes whose label file is on disk are skipped, so an interrupted run resumes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm import tqdm

import sim
from common import atomic
from common.errors import InputError
from common.labels import LabelTable, make_table, write_label_file
from common.raster import PPM, lane_layers
from common.timegrid import FRAME_DT, STEPS_PER_FRAME
from sim.lane_follower import lane_follow_action
from sim.styles import style_label

BACKENDS = {"highway": ("highway", "merge", "intersection"),
            "sumo": ("sumo-highway", "sumo-merge", "sumo-intersection")}
HEIGHT = 1.5  # m, box height written in column 11


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--episodes", type=int, required=True, help="number of episodes (scenes) to record")
    p.add_argument("--out", type=Path, required=True, help="output data root")
    p.add_argument("--scenarios", nargs="+", help="scenarios to cycle through (default: all of the backend)")
    p.add_argument("--seed", type=int, default=0, help="seed of episode 0 (episode i uses seed + i)")
    p.add_argument("--duration", type=float, default=None, help="seconds per episode (default: scenario's)")
    p.add_argument("--radius", type=float, default=100.0, help="record vehicles within this many m of the ego")
    p.add_argument("--split", type=float, nargs=3, default=(0.7, 0.15, 0.15), metavar=("TRAIN", "VAL", "TEST"),
                   help="fractions of episodes per split")
    p.add_argument("--mix", default=None, help="everyone drives this style (label or aggressiveness); default mixed")
    p.add_argument("--density", type=float, default=1.0, help="traffic density multiplier")


def _splits(n: int, fractions, seed: int) -> list[str]:
    """A split name per episode: shuffled, with each non-zero split getting >= 1 episode when n >= 3."""
    f = np.asarray(fractions, np.float64)
    if (f < 0).any() or f.sum() <= 0:
        raise InputError(f"--split: fractions must be >= 0 and not all zero, got {list(fractions)}")
    f = f / f.sum()
    counts = np.floor(f * n).astype(int)
    if n >= 3:
        counts = np.maximum(counts, (f > 0).astype(int))
    counts[0] = n - counts[1:].sum()
    names = ["train"] * counts[0] + ["val"] * counts[1] + ["test"] * counts[2]
    return list(np.random.default_rng(seed).permutation(names))


class _Rows:
    """The label rows of one episode, gathered frame by frame (a :class:`common.labels.LabelTable` at the end)."""

    def __init__(self):
        self.frame, self.agent, self.states = [], [], []

    def add(self, frame: int, ego: np.ndarray, ids: np.ndarray, states: np.ndarray, radius: float) -> np.ndarray:
        """Add the ego (agent 0) and the vehicles within ``radius`` m of it (agent id + 1); their states [n, 6]."""
        states = np.asarray(states, np.float64).reshape(-1, 6)  # x, y, yaw, speed, length, width
        near = np.linalg.norm(states[:, :2] - ego[:2], axis=1) <= radius
        agents = np.concatenate([[0], np.asarray(ids, np.int64)[near] + 1])
        rows = np.concatenate([np.asarray(ego, np.float64)[None, :6], states[near]])
        self.frame.append(np.full(len(agents), frame, np.int64))
        self.agent.append(agents)
        self.states.append(rows)
        return rows

    def agents(self) -> set[int]:
        return {int(a) for chunk in self.agent for a in chunk}

    def table(self) -> LabelTable:
        """The rows as label columns: z = 0, height ``HEIGHT``, class Car, every agent but the ego a target."""
        frame, agent, st = np.concatenate(self.frame), np.concatenate(self.agent), np.concatenate(self.states)
        size = np.stack([st[:, 5], np.full(len(st), HEIGHT), st[:, 4]], 1)  # width, height, length
        xyz = np.stack([st[:, 0], st[:, 1], np.zeros(len(st))], 1)
        return make_table(frame, agent, ["Car"] * len(st), size, xyz, st[:, 2], agent > 0)


def rasterise(lanes, lo: np.ndarray, hi: np.ndarray) -> Image.Image:
    """RGB PNG of the lanes over the box [lo, hi] (x -> rows, y -> columns, 3 px/m), in the file's channel order."""
    layers = lane_layers([lane.sample(np.arange(0.0, lane.length + 1e-9, 1.0)) for lane in lanes],
                         [lane.width for lane in lanes], lo, hi, PPM)
    return Image.fromarray(np.ascontiguousarray(layers[::-1].transpose(1, 2, 0)), "RGB")  # RGB-read: lane divider, road divider, drivable


def record_episode(scenario: str, seed: int, out: Path, scene: str, split: str, args) -> dict:
    """Run one episode and write its label file, map raster and style sidecar."""
    options = {"density": args.density}
    if args.mix is not None:
        options["mix"] = args.mix
    if args.duration is not None:
        options["duration"] = args.duration
    env = sim.make(scenario, seed=seed, **options)
    try:
        obs, info = env.reset()
        base = env.unwrapped
        rows, points, step, frame = _Rows(), [], 0, 0
        while True:
            if step % STEPS_PER_FRAME == 0:  # 10 Hz steps -> 2 Hz frames
                ids, states = base._traffic()
                points.extend(rows.add(frame, base._ego(), ids, states, args.radius)[:, :2])
                frame += 1
            obs, _, terminated, truncated, info = env.step(lane_follow_action(obs))
            step += 1
            if terminated or truncated:
                break
        pts = np.array(points)
        lo, hi = np.floor(pts.min(0) - 30.0), np.ceil(pts.max(0) + 30.0)
        image = rasterise(base.lanes, lo, hi)
        road_speed = round(base.road_speed, 3)
    finally:
        env.close()
    label = out / "label" / split / f"{scene}.txt"
    png, meta = out / "map_0.1" / f"{scene}.png", out / "map_0.1" / f"meta_{scene}.txt"
    atomic.write_with(png, lambda tmp: image.save(tmp, format="PNG"))
    atomic.write_text(meta, f"{lo[0]:.2f}\n{lo[1]:.2f}\n{PPM:.2f}\n")
    styles = {str(a): {"aggressiveness": info["styles"][a - 1], "label": style_label(info["styles"][a - 1]),
                       "sim_id": a - 1} for a in sorted(rows.agents()) if a > 0}
    sidecar = {"scene": scene, "scenario": scenario, "backend": sim.backend_of(scenario), "seed": seed, "split": split,
               "frame_dt": FRAME_DT,
               "frames": frame, "ego_agent": 0, "ego_collision": bool(info["collision"]), "road_speed": road_speed,
               "agents": styles}
    atomic.write_json(out / "styles" / f"{scene}.json", sidecar, indent=1)
    write_label_file(label, rows.table())  # last: its presence marks the episode done
    return sidecar


def run(args) -> int:
    scenarios = args.scenarios or list(BACKENDS[args.backend])
    for name in scenarios:
        if name not in BACKENDS[args.backend]:
            raise InputError(f"--scenarios: {name!r} is not a {args.backend} scenario "
                             f"(expected {', '.join(BACKENDS[args.backend])})")
    if args.episodes < 1:
        raise InputError(f"--episodes: must be >= 1, got {args.episodes}")
    splits = _splits(args.episodes, args.split, args.seed)
    done = 0
    for i in tqdm(range(args.episodes), desc=f"recording {args.backend}", unit="episode"):
        scenario = scenarios[i % len(scenarios)]
        scene = f"{scenario}-{args.seed + i:05d}"
        if (args.out / "label" / splits[i] / f"{scene}.txt").exists():
            continue
        record_episode(scenario, args.seed + i, args.out, scene, splits[i], args)
        done += 1
    print(f"recorded {done} episode(s) ({args.episodes - done} already present) into {args.out}")
    return 0
