"""Vectorised env throughput: SB3's ``SubprocVecEnv`` against robustdrive's polling workers
(``robustdrive.envs.subproc.SpinningSubprocVecEnv``) and one env in this process. A benchmark, not a test.

Two workloads, each stepped with random actions by every vectoriser in turn (alternating rounds):

- ``busy``: an env whose step is a ``--busy-ms`` busy loop, the policy a ``--policy-ms`` busy loop in
  this process: what IPC and scheduling cost, with nothing else varying.
- ``adversary``: the sparse adversary's training env (paper recipe, ``--victim``), what
  ``robustdrive attack`` trains in.

Prints env-steps/s per vectoriser and the ratios (two processes over one, polling over SB3's).

    python bench/vec_env.py [--steps 3000] [--rounds 2] [--victim zoo:ppo-paper] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np


def _spin(ms: float) -> None:
    end = time.perf_counter() + ms / 1e3
    while time.perf_counter() < end:
        pass


class BusyEnv(gym.Env[np.ndarray, np.ndarray]):
    """A step that costs ``ms`` of CPU and nothing else."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (43,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def __init__(self, ms: float) -> None:
        self.ms = ms

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        """A zero observation."""
        super().reset(seed=seed)
        return np.zeros(43, np.float32), {}

    def step(self, action: Any) -> Any:
        """Burn ``ms`` of CPU; never ends."""
        _spin(self.ms)
        return np.zeros(43, np.float32), 0.0, False, False, {}


def _adversary_env(victim: str) -> gym.Env[Any, Any]:
    import torch

    import robustdrive  # noqa: F401  (registers the env ids in a fresh worker)
    from attacks.runner import _training_env
    from robustdrive.attack_settings import AttackSettings
    from robustdrive.victims import victim_env

    torch.set_num_threads(1)
    return _training_env(AttackSettings(attack="sparse", victim=victim, env=victim_env(victim)))


def _vectorisers() -> dict[str, Callable[[list[Callable[[], gym.Env[Any, Any]]]], Any]]:
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from robustdrive.envs.subproc import SpinningSubprocVecEnv

    return {
        "1 env, in process": lambda fns: DummyVecEnv(fns[:1]),
        "2 procs, SB3 SubprocVecEnv": lambda fns: SubprocVecEnv(fns, start_method="forkserver"),
        "2 procs, polling workers": SpinningSubprocVecEnv,
    }


def _steps_per_s(venv: Any, steps: int, policy_ms: float) -> float:
    rng = np.random.default_rng(0)
    venv.seed(0)
    venv.reset()
    shape = (venv.num_envs, *venv.action_space.shape)
    for _ in range(50):  # warm up (worker imports, first episodes)
        venv.step(rng.uniform(-1, 1, shape).astype(np.float32))
    n = max(1, steps // venv.num_envs)
    t0 = time.perf_counter()
    for _ in range(n):
        _spin(policy_ms)
        venv.step(rng.uniform(-1, 1, shape).astype(np.float32))
    return n * venv.num_envs / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    """Measure each vectoriser on each workload and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="env steps per measurement")
    parser.add_argument("--rounds", type=int, default=2, help="alternating rounds per vectoriser")
    parser.add_argument("--busy-ms", type=float, default=3.0, help="the busy env's step")
    parser.add_argument("--policy-ms", type=float, default=1.0, help="the busy workload's policy step")
    parser.add_argument("--victim", default="zoo:ppo-paper", help="victim of the adversary workload")
    parser.add_argument("--json", help="also write the figures here")
    args = parser.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    workloads = {
        "busy": ([partial(BusyEnv, args.busy_ms)] * 2, args.policy_ms),
        "adversary": ([partial(_adversary_env, args.victim)] * 2, 0.0),
    }
    figures: dict[str, dict[str, list[float]]] = {}
    for workload, (fns, policy_ms) in workloads.items():
        runs = figures.setdefault(workload, {})
        for _ in range(args.rounds):
            for name, make in _vectorisers().items():
                venv = make(fns)
                try:
                    runs.setdefault(name, []).append(_steps_per_s(venv, args.steps, policy_ms))
                finally:
                    venv.close()
    for workload, runs in figures.items():
        one, sb3, polling = (float(np.median(r)) for r in runs.values())
        print(f"{workload}:")
        for name, rates in runs.items():
            each = ", ".join(f"{r:.0f}" for r in rates)
            print(f"  {name:<28} {np.median(rates):8.0f} env-steps/s   rounds: {each}")
        print(f"  2 procs / 1: SB3 {sb3 / one:.2f}x, polling {polling / one:.2f}x; "
              f"polling / SB3 {polling / sb3:.2f}x")  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
