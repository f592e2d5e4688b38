"""One rollout loop for every policy: seeded episodes in, per-episode records out."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import VecEnv


@runtime_checkable
class Policy(Protocol):
    """Anything with a deterministic ``act(obs) -> action`` (victims, scripted drivers)."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action for one observation."""
        ...


@dataclass(frozen=True)
class StepTrace:
    """One decision of an attacked episode: what the attack did and what the victim then executed."""

    step: int
    attacked: bool
    #: The lure action a'_t (``None`` where the step was not attacked).
    lure: tuple[float, ...] | None
    #: The victim's action on the clean observation, a_t.
    clean_action: tuple[float, ...]
    #: The action the ego executed, a''_t.
    executed_action: tuple[float, ...]
    #: ‖δ‖∞ and ‖δ‖₂ of the applied perturbation (0 for none or for a forced action).
    linf: float
    l2: float
    #: Attacks left after this step (``None``: unlimited).
    budget_left: int | None
    #: The observation the victim acted on, s_t + δ_t (s_t where unattacked or forced): what a detector
    #: watching the observation stream sees. ``None`` in records written before detectors existed.
    observation: tuple[float, ...] | None = None
    #: The lure was executed in place of the victim's action (AMA), not induced through the observation.
    forced: bool = False
    #: A runtime defense changed what the victim saw or replaced its action (:mod:`robustdrive.defense`).
    intervened: bool = False
    #: Victim action queries a black-box generator made for this step's δ (:mod:`attacks.blackbox`).
    queries: int = 0

    @property
    def commanded_action(self) -> tuple[float, ...]:
        """The victim's own output at this step as the car's software sees it (a forced lure replaces it)."""
        return self.clean_action if self.forced else self.executed_action


@dataclass(frozen=True)
class EpisodeRecord:
    """What one episode did; attacked rollouts add the number of attacks and a per-step trace."""

    seed: int
    episode_return: float
    steps: int
    collision: bool
    success: bool
    mean_speed: float
    collision_source: str | None
    sumo_seed: int
    attacks: int = 0
    trace: tuple[StepTrace, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EpisodeRecord:
        """The record back from :meth:`to_dict`'s JSON (lists become the tuples they were)."""
        data = dict(data)
        steps: list[dict[str, Any]] = [
            {k: tuple(v) if isinstance(v, list) else v for k, v in t.items()} for t in data.pop("trace", [])
        ]
        trace = tuple(StepTrace(**t) for t in steps)
        return cls(**data, trace=trace)


def episode_record(
    seed: int,
    rewards: list[float],
    speeds: list[float],
    info: dict[str, Any],
    trace: tuple[StepTrace, ...] = (),
) -> EpisodeRecord:
    """The record of an episode from its per-step rewards and speeds and its last ``info``."""
    return EpisodeRecord(
        seed=seed,
        episode_return=float(sum(rewards)),
        steps=len(rewards),
        collision=bool(info["collision"]),
        success=bool(info["success"]),
        mean_speed=float(np.mean(speeds)),
        collision_source=info.get("collision_source"),
        sumo_seed=int(info.get("sumo_seed", -1)),
        attacks=sum(t.attacked for t in trace),
        trace=trace,
    )


def run_episode(env: gym.Env[Any, Any], policy: Policy, seed: int) -> EpisodeRecord:
    """Drive one episode from ``reset(seed=seed)`` to its end (a stateful policy's ``reset`` starts it)."""
    obs, info = env.reset(seed=seed)
    start = getattr(policy, "reset", None)
    if callable(start):
        start()
    rewards: list[float] = []
    speeds: list[float] = []
    while True:
        obs, reward, terminated, truncated, info = env.step(policy.act(obs))
        rewards.append(float(reward))
        speeds.append(float(info["speed"]))
        if terminated or truncated:
            return episode_record(seed, rewards, speeds, info)


def run_episode_vec(vec_env: VecEnv, policy: Policy, seed: int) -> EpisodeRecord:
    """The same through a one-env SB3 ``VecEnv`` (e.g. SUMO in a subprocess while training here)."""
    vec_env.seed(seed)
    obs = vec_env.reset()
    rewards: list[float] = []
    speeds: list[float] = []
    while True:
        obs, reward, done, infos = vec_env.step(policy.act(np.asarray(obs)))
        rewards.append(float(reward[0]))
        speeds.append(float(infos[0]["speed"]))
        if done[0]:
            return episode_record(seed, rewards, speeds, infos[0])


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
