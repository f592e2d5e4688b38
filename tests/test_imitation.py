"""DAgger from the privileged gap-accepting driver into an SB3 policy (tiny budget)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from robustdrive.envs import LeftTurnEnv
from robustdrive.imitation import DaggerConfig, dagger, deterministic_action, fit


@pytest.fixture
def policy():
    from stable_baselines3 import PPO

    env = LeftTurnEnv(observation="extended")
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [32, 32]}, seed=0, device="cpu")
    return env, model.policy


def test_fit_regresses_the_deterministic_action_on_labels(policy) -> None:
    env, pol = policy
    rng = np.random.default_rng(0)
    obs = rng.uniform(0, 1, (512, 33)).astype(np.float32)
    labels = np.where(obs[:, 26:27] > 0.5, 1.0, -1.0).astype(np.float32)  # a rule the net can learn
    first = fit(pol, obs, labels, DaggerConfig(epochs=1), rng)
    last = fit(pol, obs, labels, DaggerConfig(epochs=40), rng)
    assert last < first / 2
    with torch.no_grad():
        pred = deterministic_action(pol, torch.as_tensor(obs)).numpy()
    assert np.mean(np.sign(pred) == labels) > 0.9
    env.close()


def test_dagger_aggregates_labels_over_rounds(policy) -> None:
    env, pol = policy
    config = DaggerConfig(rounds=1, episodes_per_round=2, epochs=2, check_episodes=1)
    try:
        history = dagger(env, pol, config)
    finally:
        env.close()
    assert [h["round"] for h in history] == [0, 1]
    assert history[0]["beta"] == 1.0 and history[1]["beta"] == 0.5
    assert history[1]["samples"] > history[0]["samples"] > 0
    assert all(np.isfinite(h["loss"]) for h in history)
