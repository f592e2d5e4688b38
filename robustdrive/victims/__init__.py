"""Victims: driving policies under attack, behind one small protocol.

A victim is anything with a deterministic ``act(obs) -> action`` and a differentiable
``action_tensor(obs_tensor) -> action_tensor`` that gradient-based perturbation generators use.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np
import torch

from robustdrive import zoo
from robustdrive.envs import ENV_IDS
from robustdrive.envs.observation import bounds
from robustdrive.victims.sb3 import SB3Victim, UnsafeCheckpointError, inspect_sb3, load_sb3


@runtime_checkable
class Victim(Protocol):
    """A driving policy that can be attacked."""

    observation_space: gym.spaces.Box
    action_space: gym.spaces.Box

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic action (clipped to the action space) for an observation or a batch."""
        ...

    def action_tensor(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic action as a differentiable function of a batch of observations."""
        ...


#: ``driver:NAME`` victims: scripted drivers (:mod:`robustdrive.envs.drivers`), attackable by forced actions.
DRIVER_PREFIX = "driver:"


def checkpoint_path(spec: str | Path) -> Path:
    """The checkpoint file of ``zoo:NAME`` or a path, or a one-line error naming the fix."""
    path = zoo.resolve(str(spec)) if str(spec).startswith(zoo.PREFIX) else Path(spec)
    if not path.is_file():
        raise FileNotFoundError(
            f"victim checkpoint {str(spec)!r} does not exist; pass a model .zip or zoo:NAME"
        )
    return path


def victim_root(root: Path, victim: str) -> Path:
    """One victim's folder in a store of things fitted to it (detectors, surrogates):
    ``zoo:ppo-paper`` → ``root/ppo-paper``."""
    return root / Path(victim.split(":", 1)[-1]).stem


def victim_digest(victim: str) -> str:
    """A hash of the victim checkpoint's bytes (``driver:NAME`` itself): what cached results built
    against a victim are keyed by, so a retrained zoo invalidates them."""
    if victim.startswith(DRIVER_PREFIX):
        return victim
    return hashlib.sha256(checkpoint_path(victim).read_bytes()).hexdigest()[:16]


def load_victim(spec: str | Path, trust: bool = False) -> Victim:
    """A victim from ``zoo:NAME`` or a checkpoint path (an SB3 PPO/SAC/TD3 or our FNI ``.zip``)."""
    return load_sb3(checkpoint_path(spec), trust=trust)


def victim_env(spec: str, env: str | None = None, trust: bool = False) -> str:
    """The env id a victim (``zoo:NAME``, a checkpoint or ``driver:NAME``) runs on: ``env`` if given."""
    if spec.startswith(DRIVER_PREFIX):
        if not env:
            raise ValueError(f"a scripted victim ({spec}) needs --env (e.g. robustdrive/LeftTurn-v2)")
        return env
    return env_for_checkpoint(checkpoint_path(spec), env, trust)


def env_for_checkpoint(victim_path: str | Path, env: str | None = None, trust: bool = False) -> str:
    """The env id to run a checkpoint on: ``env`` if given, else the LeftTurn env of its observation size."""
    if env:
        return env
    try:
        shape = inspect_sb3(victim_path)["observation_space"].shape
    except ValueError:
        if trust:
            return "robustdrive/LeftTurn-v0"
        raise
    by_size = {bounds(obs, 3)[0].shape: env_id for env_id, obs in ENV_IDS.items()}
    if shape not in by_size:
        raise ValueError(
            f"{victim_path} expects observations of shape {shape}; no LeftTurn env has it, pass --env"
        )
    return by_size[shape]


def check_spaces(victim: Victim, env: gym.Env[Any, Any], name: str = "the victim") -> None:
    """Refuse a victim whose spaces do not match the env's, naming both shapes."""
    pairs = (("observation", victim.observation_space, env.observation_space),
             ("action", victim.action_space, env.action_space))  # fmt: skip
    for what, theirs, ours in pairs:
        if theirs.shape != ours.shape:
            hint = (
                " (LeftTurn-v0 has 26 features, LeftTurn-v1 33: pick the matching --env)"
                if what == "observation"
                else ""
            )
            raise ValueError(
                f"{name} expects {what}s of shape {theirs.shape} but the env gives {ours.shape}{hint}"
            )


__all__ = [
    "DRIVER_PREFIX",
    "SB3Victim",
    "UnsafeCheckpointError",
    "Victim",
    "check_spaces",
    "checkpoint_path",
    "env_for_checkpoint",
    "inspect_sb3",
    "load_sb3",
    "load_victim",
    "victim_env",
]
