"""Drive a registered gym env with a scripted policy and save a top-down frame (PNG).

    python examples/drive_env.py --env prefcvae/CutIn-v0 --steps 100 --out runs/cut-in.png

Every scenario is a gymnasium id (``sim.GYM_IDS``); ``import sim`` registers them. The action is
[acceleration m/s^2, steering rad]; the policy here is the simulator's own lane follower (IDM
behind the leader, pure pursuit on the ego lane), which reads only the observation.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
from PIL import Image

import sim
from sim.lane_follower import lane_follow_action


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default=sim.GYM_IDS["cut-in"], choices=sorted(sim.GYM_IDS.values()))
    p.add_argument("--steps", type=int, default=100, help="0.1-s steps to drive (default 100)")
    p.add_argument("--out", type=Path, default=Path("frame.png"), help="the PNG written")
    args = p.parse_args()

    env = gym.make(args.env, duration=max(args.steps / 10, 1.0))
    obs, info = env.reset(seed=0)
    total = 0.0
    for _ in range(args.steps):
        obs, reward, terminated, truncated, info = env.step(lane_follow_action(obs))
        total += reward
        if terminated or truncated:
            break
    args.out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(env.render()).save(args.out)
    env.close()
    print(f"{args.env}: {info['time']:.1f} s, progress {info['progress']:.0f} m, return {total:.1f}, "
          f"collision {info['collision']} (at fault {info['at_fault']}), events {len(info['events'])} -> {args.out}")


if __name__ == "__main__":
    main()
