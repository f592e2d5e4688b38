"""robustdrive: sparse, stealthy adversarial attacks on deep-RL driving policies, and defenses.

Importing the package registers the gymnasium ids ``robustdrive/LeftTurn-v0`` (the paper's
observation) and ``robustdrive/LeftTurn-v1`` (the extended one).
"""

from __future__ import annotations

import warnings

from robustdrive.envs import EnvConfig, LeftTurnEnv, ScenarioConfig, register_envs

__version__ = "0.1.0"

register_envs()
# gymnasium reads -v0/-v1 beside -v2 as outdated versions; here they are observations of one scenario.
warnings.filterwarnings("ignore", message=r".*robustdrive/LeftTurn-v[01] is out of date")

__all__ = ["EnvConfig", "LeftTurnEnv", "ScenarioConfig", "__version__"]
