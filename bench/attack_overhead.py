"""Attack cost: µs per perturbation (FGSM, PGD-10, batch 1) on a zoo victim, AdversaryEnv steps/s
against the plain env, and the wall time of the paper's 12,000 adversary training steps in one env
process and in two (the default). A benchmark script, not a test. Targets: FGSM ≤ 100 µs, PGD-10 ≤ 1 ms,
adversary training ≤ 30 s.

It also prices one lure-loss gradient through the victim's numpy actor (:mod:`robustdrive.victims.mlp`,
what the generators use) against autograd's, and prints their largest difference.

    python bench/attack_overhead.py [--victim zoo:ppo-paper] [--steps 2000] [--timesteps 12000]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np

TARGETS = {"fgsm_us": 100.0, "pgd10_us": 1000.0, "train_s": 30.0}


def _states(victim: object, env_id: str, n: int) -> np.ndarray:
    import gymnasium as gym

    env = gym.make(env_id)
    out: list[np.ndarray] = []
    try:
        seed = 0
        while len(out) < n:
            obs, _ = env.reset(seed=seed)
            done = False
            while not done:
                out.append(obs)
                obs, _, terminated, truncated, _ = env.step(victim.act(obs))  # type: ignore[attr-defined]
                done = terminated or truncated
            seed += 1
    finally:
        env.close()
    return np.asarray(out[:n])


def _per_call_us(gen: object, victim: object, states: np.ndarray, low: np.ndarray, high: np.ndarray) -> float:
    lure = np.ones(1, dtype=np.float32)
    for s in states[:20]:
        gen(victim, s, lure, low, high)  # type: ignore[operator]
    t0 = time.perf_counter()
    for s in states:
        gen(victim, s, lure, low, high)  # type: ignore[operator]
    return (time.perf_counter() - t0) / len(states) * 1e6


def _gradient_us(victim: object, states: np.ndarray) -> dict[str, float]:
    """µs of one lure-loss gradient: the victim's numpy actor against autograd, and their largest gap."""
    from robustdrive.victims.mlp import autograd_loss_and_gradient

    lure = np.ones(1, dtype=np.float32)
    fast = victim.loss_and_gradient  # type: ignore[attr-defined]
    slow = partial(autograd_loss_and_gradient, victim.action_tensor)  # type: ignore[attr-defined]

    def timed(fn: object) -> float:
        for s in states[:20]:
            fn(s, lure)  # type: ignore[operator]
        t0 = time.perf_counter()
        for s in states:
            fn(s, lure)  # type: ignore[operator]
        return (time.perf_counter() - t0) / len(states) * 1e6

    gap = max(float(np.abs(fast(s, lure)[1] - slow(s, lure)[1]).max()) for s in states)
    figures = {"gradient_numpy_us": timed(fast), "gradient_autograd_us": timed(slow), "gradient_max_gap": gap}
    figures["gradient_speedup"] = figures["gradient_autograd_us"] / figures["gradient_numpy_us"]
    return figures


def _steps_per_s(env: object, policy: object, steps: int) -> float:
    from attacks.policies import run_attacked_episode

    done, seed, t0 = 0, 0, time.perf_counter()
    while done < steps:
        done += run_attacked_episode(env, policy, seed).steps  # type: ignore[arg-type]
        seed += 1
    return done / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    """Measure and print every figure with its target."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--victim", default="zoo:ppo-paper")
    parser.add_argument("--env", help="env id (default: the victim's)")
    parser.add_argument("--steps", type=int, default=2000, help="env steps per throughput figure")
    parser.add_argument("--timesteps", type=int, default=12_000, help="adversary training steps")
    parser.add_argument("--json", help="also write the figures here")
    args = parser.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import gymnasium as gym
    import torch

    import robustdrive  # noqa: F401
    from attacks.adversary_env import AdversaryConfig, AdversaryEnv
    from attacks.perturbation import fgsm, pgd
    from attacks.policies import NoAttack, RandomLure
    from attacks.runner import train_adversary
    from robustdrive.attack_settings import AttackSettings
    from robustdrive.victims import load_victim, victim_env

    torch.set_num_threads(1)
    args.env = args.env or victim_env(args.victim)
    victim = load_victim(args.victim)
    states = _states(victim, args.env, 500)
    low, high = victim.observation_space.low, victim.observation_space.high
    fig: dict[str, float] = {
        "fgsm_us": _per_call_us(fgsm(0.1), victim, states, low, high),
        "pgd10_us": _per_call_us(pgd(0.1, steps=10), victim, states, low, high),
    }
    fig.update(_gradient_us(victim, states))
    victim.act(states[0])
    n = 2000
    t0 = time.perf_counter()
    for s in states[: n // 4].repeat(4, axis=0):
        victim.act(s)
    fig["victim_act_us"] = (time.perf_counter() - t0) / n * 1e6

    base = gym.make(args.env).unwrapped
    try:
        from robustdrive.evaluation.rollout import run_episode

        done, seed, t0 = 0, 0, time.perf_counter()
        while done < args.steps:
            done += run_episode(base, victim, seed).steps
            seed += 1
        fig["plain_steps_per_s"] = done / (time.perf_counter() - t0)
        clean = AdversaryEnv(base, victim, fgsm(0.1), AdversaryConfig(budget=0, clip=False))
        fig["adversary_env_no_attack_steps_per_s"] = _steps_per_s(clean, NoAttack(), args.steps)
        always = AdversaryConfig(budget=None, always_attack=True, clip=False)
        lure = RandomLure(np.array([-1.0]), np.array([1.0]))
        every = AdversaryEnv(base, victim, fgsm(0.1), always)
        fig["adversary_env_fgsm_every_step_steps_per_s"] = _steps_per_s(every, lure, args.steps)
        every = AdversaryEnv(base, victim, pgd(0.1, steps=10), always)
        fig["adversary_env_pgd10_every_step_steps_per_s"] = _steps_per_s(every, lure, args.steps)
    finally:
        base.close()
    fig["overhead_no_attack"] = fig["plain_steps_per_s"] / fig["adversary_env_no_attack_steps_per_s"]
    fig["overhead_fgsm_every_step"] = (
        fig["plain_steps_per_s"] / fig["adversary_env_fgsm_every_step_steps_per_s"]
    )

    for n_envs, key in ((1, "train_s_one_process"), (2, "train_s")):  # "train_s": the default, two
        settings = AttackSettings(attack="sparse", victim=args.victim, env=args.env, timesteps=args.timesteps,
                                  n_envs=n_envs)  # fmt: skip
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            train_adversary(settings, Path(tmp))
            fig[key] = time.perf_counter() - t0
    fig["train_steps_per_s"] = args.timesteps / fig["train_s"]
    fig["train_two_processes_speedup"] = fig["train_s_one_process"] / fig["train_s"]

    for key, value in fig.items():
        target = TARGETS.get(key)
        verdict = (
            "" if target is None else f"   target ≤ {target:g}: {'met' if value <= target else 'NOT met'}"
        )
        print(f"{key:<44} {value:12.4g}{verdict}")
    if args.json:
        Path(args.json).write_text(json.dumps(fig, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
