"""What a shorter oncoming arm would buy: env-steps/s of the default scenario against shorter major arms.

A what-if for issue 15's "why not 2x" (docs/benchmarks.md), not a change the env makes: the default
scenario's oncoming (north) arm and the ego's exit arm are 486.4 m, and most of the traffic SUMO
simulates at every sub-step is on them, out of the ego's reach. Shortening them cuts SUMO's work per
step, but it also changes the episodes (a plain shortening changes the lane shares at the stop line, so
a real change would need lane-weighted insertion too), which is why the env keeps 486.4 m. This script
measures the speed-up alone: in one process, ``--rounds`` rounds alternate the default scenario and each
``--arms`` length, each playing the same ``--episodes`` seeded episodes with the same uniform random
actions, after an untimed pass that builds every warm state. It prints env-steps/s per round and each
length's ratio to the default's.

Usage::

    python bench/arm_length.py                     # 250 m and 300 m, about 2 minutes
    python bench/arm_length.py --arms 200 250 300 400 --episodes 100
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from robustdrive.envs.left_turn import LeftTurnEnv
from robustdrive.envs.scenario import load_scenario


def play(scenario: dict[str, Any], episodes: int, seed: int) -> tuple[int, float]:
    """Env steps and wall seconds of ``episodes`` seeded episodes (seeds 0..) with random actions."""
    rng = np.random.default_rng(seed)
    env = LeftTurnEnv(scenario=scenario)
    try:
        env.reset(seed=10**6)  # starts SUMO outside the timed part
        steps = 0
        start = time.perf_counter()
        for i in range(episodes):
            env.reset(seed=i)
            done = False
            while not done:
                _, _, term, trunc, _ = env.step(rng.uniform(-1.0, 1.0, size=1).astype(np.float32))
                steps += 1
                done = term or trunc
        return steps, time.perf_counter() - start
    finally:
        env.close()


def main(argv: list[str] | None = None) -> int:
    """Alternate the default scenario and the shorter arms; print env-steps/s and the ratios."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--arms", type=float, nargs="+", default=[250.0, 300.0], help="major arm lengths (m)")
    parser.add_argument("--episodes", type=int, default=50, help="seeded episodes per scenario and round")
    parser.add_argument("--rounds", type=int, default=2, help="alternations of the scenarios")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random actions")
    a = parser.parse_args(argv)
    base = load_scenario("default")
    scenarios = {f"{base.major_arm_length:g} m (default)": base.to_dict()}
    scenarios |= {f"{arm:g} m": base.replace(major_arm_length=arm).to_dict() for arm in a.arms}
    for scenario in scenarios.values():  # untimed: builds the warm states of every seed
        play(scenario, a.episodes, a.seed)
    rates: dict[str, list[float]] = {name: [] for name in scenarios}
    for r in range(a.rounds):
        order = list(scenarios) if r % 2 == 0 else list(reversed(scenarios))
        for name in order:
            steps, wall = play(scenarios[name], a.episodes, a.seed)
            rates[name].append(steps / wall)
            print(f"round {r}: {name:>16}  {steps / wall:6.0f} env-steps/s  ({steps} steps)", flush=True)
    default = float(np.mean(rates[next(iter(scenarios))]))
    print("\nmean over rounds, ratio to the default arm:")
    for name, values in rates.items():
        print(f"  {name:>16}  {np.mean(values):6.0f} env-steps/s  {np.mean(values) / default:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
