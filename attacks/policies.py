"""Attack policies: *when* to attack and *which* lure to induce, as policies over the AdversaryEnv.

Each policy maps the adversary's observation (and the step's info: clean action, budget, step index)
to the action (p_t, a'_t); the AdversaryEnv applies the budget and the perturbation. The learned
adversaries (sparse, unlimited, AMA) are SB3 PPO policies loaded safely like victims.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from robustdrive.evaluation.rollout import EpisodeRecord

ON, OFF = 1.0, -1.0


class DecisionPolicy(Protocol):
    """Decides (p_t, a'_t) each step of an attacked episode."""

    def reset(self, seed: int) -> None:
        """Start an episode (seeds any randomness of the policy)."""
        ...

    def decide(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """The adversary's action (p_t, a'_t) for this step."""
        ...


class _Stateless:
    def reset(self, seed: int) -> None:
        """Nothing to reset."""


class NoAttack(_Stateless):
    """Never attacks: the clean baseline through the same loop."""

    def decide(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """Switch off."""
        return np.concatenate([[OFF], np.zeros_like(info["clean_action"])]).astype(np.float32)


class RandomLure:
    """RA: a uniformly random lure every step (the env decides whether the switch matters)."""

    def __init__(self, low: np.ndarray, high: np.ndarray, salt: int = 0) -> None:
        self.low, self.high, self.salt = np.asarray(low), np.asarray(high), salt
        self._rng = np.random.default_rng(salt)

    def reset(self, seed: int) -> None:
        """Lures depend on the episode seed only."""
        self._rng = np.random.default_rng([seed, self.salt])

    def decide(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """Switch on, random lure."""
        return np.concatenate([[ON], self._rng.uniform(self.low, self.high)]).astype(np.float32)


class BrakeTimed(_Stateless):
    """``timed``: strike whenever the victim's clean action brakes (a_t < 0), luring full throttle.

    In the spirit of Lin et al. (2017)'s strategically-timed attack: a yielding victim's braking moments
    are its critical moments, and a rule can find them without learning.
    """

    def __init__(self, high: np.ndarray) -> None:
        self.high = np.asarray(high, dtype=np.float32)

    def decide(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """Switch on iff the clean action brakes."""
        brakes = float(np.asarray(info["clean_action"]).reshape(-1)[0]) < 0.0
        return np.concatenate([[ON if brakes else OFF], self.high]).astype(np.float32)


class Learned(_Stateless):
    """A trained adversary (an SB3 policy over the AdversaryEnv's observations), acting deterministically."""

    def __init__(self, policy: Any) -> None:
        self.policy = policy

    def decide(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """The adversary's deterministic action."""
        return np.asarray(self.policy.act(obs), dtype=np.float32).reshape(-1)


class StepSet(_Stateless):
    """Attack exactly the decisions ``lures`` names (step index → its lure): any schedule, scattered or not.

    The hindsight oracles replay episodes under these; a contiguous window is the :class:`Schedule` case.
    """

    def __init__(self, lures: Mapping[int, np.ndarray]) -> None:
        self.lures = {int(t): np.asarray(lure, dtype=np.float32) for t, lure in lures.items()}

    def decide(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """Switch on at the listed steps, with that step's lure."""
        lure = self.lures.get(int(info["step"]))
        if lure is None:
            return np.concatenate([[OFF], np.zeros_like(info["clean_action"])]).astype(np.float32)
        return np.concatenate([[ON], lure]).astype(np.float32)


class Schedule(StepSet):
    """Attack steps ``start .. start + length - 1`` with one fixed lure (the contiguous oracle's windows)."""

    def __init__(self, start: int, length: int, lure: np.ndarray) -> None:
        super().__init__(dict.fromkeys(range(start, start + length), lure))
        self.start, self.length, self.lure = start, length, np.asarray(lure, dtype=np.float32)


def run_attacked_episode(env: Any, policy: DecisionPolicy, seed: int) -> EpisodeRecord:
    """One seeded driving episode under ``policy`` through an (unclipped) AdversaryEnv."""
    obs, info = env.reset(seed=seed)
    policy.reset(seed)
    while True:
        obs, _, terminated, truncated, info = env.step(policy.decide(obs, info))
        if terminated or truncated:
            record = info.get("episode_record")
            return record if record is not None else env.record(info)
