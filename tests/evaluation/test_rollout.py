"""The rollout loop, on a tiny scripted env (no SUMO) and once on the real one."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from robustdrive.envs.drivers import AlwaysGoDriver
from robustdrive.evaluation import rollout
from robustdrive.evaluation.rollout import run_episode


class CountingEnv(gym.Env):
    """Speed = seed + step; collides on step 3 for odd seeds, succeeds at step 4 for even ones."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(1,), dtype=np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def __init__(self) -> None:
        self.seeds: list[int | None] = []
        self.actions: list[np.ndarray] = []

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.seeds.append(seed)
        self.seed_, self.t = int(seed or 0), 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.actions.append(np.asarray(action))
        self.t += 1
        collision = self.seed_ % 2 == 1 and self.t == 3
        truncated = not collision and self.t == 4
        info = {
            "speed": float(self.seed_ + self.t),
            "collision": collision,
            "success": truncated,
            "collision_source": "footprint" if collision else None,
            "sumo_seed": 100 + self.seed_,
        }
        reward = -1.0 if collision else 1.0
        return np.full(1, self.t, np.float32), reward, collision, truncated, info


def test_run_episode_records_what_happened() -> None:
    env = CountingEnv()
    r = run_episode(env, policy=AlwaysGoDriver(), seed=2)
    assert env.seeds == [2]
    assert (r.seed, r.steps, r.episode_return) == (2, 4, 4.0)
    assert (r.collision, r.success, r.collision_source, r.sumo_seed) == (False, True, None, 102)
    assert r.mean_speed == pytest.approx(np.mean([3, 4, 5, 6]))
    crash = run_episode(env, policy=AlwaysGoDriver(), seed=5)
    assert (crash.steps, crash.episode_return, crash.collision, crash.success) == (3, 1.0, True, False)
    assert crash.collision_source == "footprint"
    assert all(np.array_equal(a, [1.0]) for a in env.actions)


def test_rollout_uses_consecutive_seeds_and_the_progress_wrapper() -> None:
    env = CountingEnv()
    wrapped: list[int] = []

    def progress(seeds):
        for s in seeds:
            wrapped.append(s)
            yield s

    records = rollout(env, AlwaysGoDriver(), episodes=3, seed=7, progress=progress)
    assert [r.seed for r in records] == [7, 8, 9] == env.seeds == wrapped
    assert [r.collision for r in records] == [True, False, True]


def test_rollout_in_sumo_matches_the_env(env, always_go_episodes) -> None:
    records = rollout(env, AlwaysGoDriver(), episodes=3, seed=3)
    for r in records:
        ep = always_go_episodes[r.seed]
        assert r.steps == len(ep.obs)
        assert r.episode_return == pytest.approx(sum(ep.rewards))
        assert r.collision == ep.collided and r.success == ep.succeeded
        assert r.collision_source == ep.final["collision_source"]
        assert r.sumo_seed == ep.reset_info["sumo_seed"]
        assert r.mean_speed == pytest.approx(np.mean([i["speed"] for i in ep.infos]))
