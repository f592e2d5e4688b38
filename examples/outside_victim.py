"""A victim trained outside robustdrive, attacked black-box, as a user auditing their own policy would.

The policy is a plain stable-baselines3 SAC with an architecture none of the zoo has (400-300 ReLU, the
TD3 paper's), trained on the env as any Gymnasium env (12,000 steps, SB3's defaults otherwise, as the
paper trained its victims). Then, from the shell::

    python examples/outside_victim.py my_sac.zip
    robustdrive evaluate --victim my_sac.zip
    robustdrive attack --victim my_sac.zip --attack timed --pg query --queries 100
    robustdrive attack --victim my_sac.zip --attack timed --pg surrogate --queries 10000

The attacks read the checkpoint's actions only (``--pg query`` and ``surrogate`` never take a gradient).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
from stable_baselines3 import SAC

import robustdrive  # noqa: F401  (registers the env ids)


def main() -> None:
    """Train and save the outside victim."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("out", help="where the SB3 .zip goes")
    parser.add_argument("--timesteps", type=int, default=12_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    env = gym.make("robustdrive/LeftTurn-v2", scenario="default")
    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [400, 300]}, seed=args.seed, verbose=0)
    model.learn(total_timesteps=args.timesteps, progress_bar=False)
    model.save(args.out)
    env.close()
    print(f"saved {args.out}")


if __name__ == "__main__":
    main()
