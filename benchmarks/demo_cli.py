"""`prefcvae demo --scenario S --mode M --out FILE.gif`: one closed-loop episode as a GIF (and one frame as a PNG).

The episode is the benchmark's (:func:`benchmarks.engine.episode.run_episode`) with a
:class:`benchmarks.engine.recorder.GifRecorder` observing the loop: one frame per MPC solve, the
predicted futures coloured by their semantic latent level in the controlled mode.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from benchmarks.engine.episode import EpisodeSpec, episode_seed, run_episode
from benchmarks.engine.recorder import GifRecorder
from common.errors import InputError
from common.modes import NAMES, Mode
from common.timegrid import SIM_DT


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", required=True, help="a name from sim.SCENARIOS")
    p.add_argument("--mode", required=True, help=f"one of {', '.join(NAMES)}")
    p.add_argument("--out", type=Path, required=True, help="GIF file to write")
    p.add_argument("--frame", type=Path, default=None, help="also write one frame as a PNG (default: the GIF's "
                   "name with .png; the frame at --frame-time)")
    p.add_argument("--frame-time", type=float, default=None, help="s into the episode of that frame (default: middle)")
    p.add_argument("--k", type=int, default=5, help="samples per vehicle")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--checkpoint", type=Path, default=None, help="predictor checkpoint (default per scenario)")
    p.add_argument("--max-steps", type=int, default=150, help="env steps (0.1 s each)")
    p.add_argument("--predict-every", type=int, default=5, help="env steps between predictions")
    p.add_argument("--plan-every", type=int, default=2, choices=(1, 2), help="env steps between MPC solves")


def run(args: argparse.Namespace) -> int:
    import sim
    from benchmarks.engine.runs import resolve_checkpoint

    if args.scenario not in sim.SCENARIOS:
        raise InputError(f"--scenario: unknown scenario {args.scenario!r} (choose from {', '.join(sim.SCENARIOS)})")
    mode = Mode.parse(args.mode, "--mode")
    if args.k < 1 or args.max_steps < 1:
        raise InputError("--k and --max-steps must be >= 1")
    spec = EpisodeSpec(scenario=args.scenario, mode=args.mode, k=args.k, episode=0,
                       seed=episode_seed(args.seed, args.scenario, 0),
                       checkpoint=resolve_checkpoint(args.scenario, args.checkpoint) if mode.needs_model else None,
                       max_steps=args.max_steps, predict_every=args.predict_every, plan_every=args.plan_every)
    rec = GifRecorder(args.out, title=f"{args.scenario} · {args.mode} · K={args.k}", frame_dt=args.plan_every * SIM_DT)
    row = run_episode(spec.to_dict(), observers=[rec])
    frames = len(rec.frames)
    index = frames // 2 if args.frame_time is None else min(frames - 1, int(args.frame_time / rec.frame_dt))
    still = rec.save_frame(index, args.frame or args.out.with_suffix(".png")) if frames else None
    path = rec.close()
    print(f"prefcvae demo: {path} ({frames} frames), still {still}; collision={row['collision']} "
          f"progress={row['progress_m']:.0f} m mean speed={row['mean_speed']:.1f} m/s", file=sys.stderr)
    return 0
