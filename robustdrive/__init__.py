"""robustdrive: sparse, stealthy adversarial attacks on deep-RL driving policies, and defenses.

Importing the package registers the gymnasium ids ``robustdrive/LeftTurn-v0`` (the paper's
observation) and ``robustdrive/LeftTurn-v1`` (the extended one).
"""

from __future__ import annotations

from robustdrive.envs import EnvConfig, LeftTurnEnv, ScenarioConfig, register_envs

__version__ = "0.1.0"

register_envs()

__all__ = ["EnvConfig", "LeftTurnEnv", "ScenarioConfig", "__version__"]
