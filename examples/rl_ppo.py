"""Train stable-baselines3 PPO (MultiInputPolicy) on a registered gym id for a few hundred steps.

    pip install 'prefcvae[rl]'          # stable-baselines3
    python examples/rl_ppo.py --env prefcvae/Highway-v0 --steps 512

Two standard wrappers adapt the env to what SB3 expects: gymnasium's ``RescaleAction`` maps
[-1, 1]^2 onto the physical action box ([acceleration m/s^2, steering rad]), and ``FlatEntries``
(below) gives each entry of the Dict observation as a 1-D float32 vector (SB3 would read a 3-D
box such as ``lanes`` [L, P, 2] as an image). SB3's own env checker then passes without a warning.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import RescaleAction
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env

import sim


class FlatEntries(gym.ObservationWrapper):
    """Each entry of the Dict observation as a 1-D float32 vector, with the same bounds."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.observation_space = spaces.Dict({
            key: spaces.Box(box.low.reshape(-1).astype(np.float32), box.high.reshape(-1).astype(np.float32),
                            dtype=np.float32)
            for key, box in env.observation_space.items()})

    def observation(self, obs: dict) -> dict:
        return {key: np.asarray(value, np.float32).reshape(-1) for key, value in obs.items()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default=sim.GYM_IDS["highway"], choices=sorted(sim.GYM_IDS.values()))
    p.add_argument("--steps", type=int, default=512, help="environment steps of training (default 512)")
    p.add_argument("--duration", type=float, default=10.0, help="episode length in s (default 10)")
    args = p.parse_args()

    unit = np.ones(2, np.float32)  # float32 bounds: float64 ones would make gymnasium warn of a cast
    env = FlatEntries(RescaleAction(gym.make(args.env, duration=args.duration), -unit, unit))
    check_env(env)  # SB3's checker: the spaces, reset/step and the observations' bounds
    n_steps = min(args.steps, 256)
    model = PPO("MultiInputPolicy", env, n_steps=n_steps, batch_size=min(64, n_steps), n_epochs=4, seed=0,
                verbose=0, device="cpu")
    model.learn(total_timesteps=args.steps)

    obs, info = env.reset(seed=1)
    total, done = 0.0, False
    while not done:  # one episode with the trained policy
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        done = terminated or truncated
    env.close()
    print(f"{args.env}: PPO after {args.steps} steps: return {total:.1f} over {info['time']:.1f} s, "
          f"progress {info['progress']:.0f} m, collision {info['collision']}, off-road {info['offroad']}")


if __name__ == "__main__":
    main()
