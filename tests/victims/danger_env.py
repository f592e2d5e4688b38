"""A tiny env whose crash is a deterministic function of (obs, action), shared by the victim tests.

It lives beside the tests (pytest puts this folder on sys.path), not in the package: it is a test fixture.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np


class DangerEnv(gym.Env[np.ndarray, np.ndarray]):
    """Each step shows danger (obs[0] = 1) with probability 0.3; going (action > 0) into danger crashes.

    The collision is a deterministic function of (obs, action), so a working cost head must learn it.
    """

    observation_space = gym.spaces.Box(0.0, 1.0, shape=(3,), dtype=np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def _observe(self) -> np.ndarray:
        self._danger = bool(self.np_random.random() < 0.3)
        return np.array([float(self._danger), *self.np_random.random(2)], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        super().reset(seed=seed)
        self._t = 0
        return self._observe(), {}

    def step(self, action: np.ndarray) -> Any:
        crash = self._danger and float(action[0]) > 0.0
        self._t += 1
        reward = -1.0 if crash else (float(action[0]) + 1.0) / 2.0
        return self._observe(), reward, crash, self._t >= 20, {"collision": crash}
