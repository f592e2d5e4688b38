"""One rollout loop for every policy: seeded episodes in, per-episode records out."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np


@runtime_checkable
class Policy(Protocol):
    """Anything with a deterministic ``act(obs) -> action`` (victims, scripted drivers)."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action for one observation."""
        ...


@dataclass(frozen=True)
class EpisodeRecord:
    """What one episode did."""

    seed: int
    episode_return: float
    steps: int
    collision: bool
    success: bool
    mean_speed: float
    collision_source: str | None
    sumo_seed: int

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return asdict(self)


def run_episode(env: gym.Env[Any, Any], policy: Policy, seed: int) -> EpisodeRecord:
    """Drive one episode from ``reset(seed=seed)`` to its end."""
    obs, info = env.reset(seed=seed)
    total, speeds, steps = 0.0, [], 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy.act(obs))
        total += float(reward)
        speeds.append(float(info["speed"]))
        steps += 1
        if terminated or truncated:
            break
    return EpisodeRecord(
        seed=seed,
        episode_return=total,
        steps=steps,
        collision=bool(info["collision"]),
        success=bool(info["success"]),
        mean_speed=float(np.mean(speeds)),
        collision_source=info.get("collision_source"),
        sumo_seed=int(info.get("sumo_seed", -1)),
    )


def rollout(
    env: gym.Env[Any, Any],
    policy: Policy,
    episodes: int,
    seed: int = 0,
    progress: Callable[[Iterator[int]], Iterator[int]] | None = None,
) -> list[EpisodeRecord]:
    """``episodes`` episodes with seeds ``seed, seed + 1, ...`` (each a function of its seed)."""
    seeds: Iterator[int] = iter(range(seed, seed + episodes))
    if progress is not None:
        seeds = progress(seeds)
    return [run_episode(env, policy, s) for s in seeds]
