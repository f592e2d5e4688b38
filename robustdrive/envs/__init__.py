"""The SUMO unprotected-left-turn environment, its scenarios, scripted drivers and vectorisation."""

from __future__ import annotations

import gymnasium as gym

from robustdrive.envs.left_turn import EgoInsertionError, EnvConfig, LeftTurnEnv
from robustdrive.envs.scenario import PRESETS, ScenarioConfig, VehicleType, load_scenario
from robustdrive.envs.sumo import SumoError, SumoNotFoundError
from robustdrive.envs.vec_env import make_vec_env

ENV_IDS = {
    "robustdrive/LeftTurn-v0": "paper",
    "robustdrive/LeftTurn-v1": "extended",
    "robustdrive/LeftTurn-v2": "extended2",
}


def register_envs() -> None:
    """Register the gymnasium ids (idempotent); ``import robustdrive`` calls it."""
    for env_id, obs in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="robustdrive.envs.left_turn:LeftTurnEnv",
                kwargs={"observation": obs},
                max_episode_steps=None,  # the env truncates at T itself
                disable_env_checker=False,
            )


__all__ = [
    "ENV_IDS",
    "PRESETS",
    "EgoInsertionError",
    "EnvConfig",
    "LeftTurnEnv",
    "ScenarioConfig",
    "SumoError",
    "SumoNotFoundError",
    "VehicleType",
    "load_scenario",
    "make_vec_env",
    "register_envs",
]
