"""The FNI-style safe agent: its cost labels, its fear model, and its checkpoint as a safely loaded victim."""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path
from typing import Any

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
import torch
from danger_env import DangerEnv

from robustdrive.victims import SB3Victim, load_victim
from robustdrive.victims.fni import FNI, CostReplayBuffer

#: (danger, go), (safe, go), (danger, brake), (safe, brake)
PROBE_OBS = torch.tensor([[1, 0.5, 0.5], [0, 0.5, 0.5], [1, 0.5, 0.5], [0, 0.5, 0.5]])
PROBE_ACTIONS = torch.tensor([[1.0], [1.0], [-1.0], [-1.0]])


@pytest.fixture(scope="module")
def agent() -> FNI:
    """400 steps on DangerEnv, the ensemble refitted every 100 steps, a fast-moving β."""
    torch.set_num_threads(1)
    model = FNI("MlpPolicy", DangerEnv(), seed=0, device="cpu", learning_starts=50, model_train_freq=100,
                model_gradient_steps=200, beta_lr=0.05, horizon=2, model_hidden=64,
                policy_kwargs={"net_arch": [64, 64]})  # fmt: skip
    return model.learn(400)


def test_cost_buffer_labels_each_transition_from_its_info() -> None:
    space = gym.spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)
    buffer = CostReplayBuffer(
        buffer_size=50, observation_space=space, action_space=DangerEnv.action_space, device="cpu"
    )
    for i in range(30):
        obs = np.full((1, 2), i / 30, dtype=np.float32)
        buffer.add(obs=obs, next_obs=obs, action=np.zeros((1, 1)), reward=np.array([i]),
                   done=np.array([i % 3 == 0]), infos=[{"collision": i % 3 == 0}])  # fmt: skip
    batch = buffer.sample_costs(64)
    np.testing.assert_array_equal(batch.costs.numpy(), (batch.rewards.numpy() % 3 == 0).astype(np.float32))
    assert batch.costs.sum() > 0


def test_cost_head_learns_the_collision_rule_and_beta_moves(agent: FNI) -> None:
    history = agent.fit_history
    assert [row["timesteps"] for row in history] == [100, 200, 300, 400]
    assert history[-1]["cost_loss"] < 0.25 * history[0]["cost_loss"], history
    with torch.no_grad():
        _, p_collision, _ = agent.dynamics.imagine(PROBE_OBS, PROBE_ACTIONS)
        fear = agent.fear(PROBE_OBS, PROBE_ACTIONS)
    assert p_collision[0] > 0.5 and (p_collision[1:] < 0.1).all(), p_collision
    assert fear[0] > 5 * fear[1:].max(), fear
    assert abs(np.log(agent.beta)) > 0.1, agent.beta  # the multiplier left its initial value of 1


def test_checkpoint_loads_as_a_victim_without_unpickling(
    agent: FNI, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "fni.zip"
    agent.save(path)
    with zipfile.ZipFile(path) as zf:
        assert {"policy.pth", "dynamics.pth", "pytorch_variables.pth"} <= set(zf.namelist())

    def refuse(*_args: Any, **_kwargs: Any) -> Any:
        raise AssertionError("the victim loader unpickled something")

    with monkeypatch.context() as patch:
        for module in (pickle, cloudpickle):
            patch.setattr(module, "loads", refuse)
            patch.setattr(module, "load", refuse)
        victim = load_victim(path)
    assert isinstance(victim, SB3Victim) and victim.algo == "fni"
    obs = np.random.default_rng(0).uniform(0, 1, (16, 3)).astype(np.float32)
    np.testing.assert_array_equal(victim.act(obs), agent.predict(obs, deterministic=True)[0])
    x = torch.tensor(obs, requires_grad=True)
    victim.action_tensor(x).sum().backward()
    assert x.grad is not None and torch.count_nonzero(x.grad) > 0


def test_trusted_reload_restores_the_fear_model_and_multiplier(agent: FNI, tmp_path: Path) -> None:
    """What resuming needs: SB3's loader brings back the ensemble, its normaliser and β."""
    agent.save(tmp_path / "fni.zip")
    again = FNI.load(tmp_path / "fni.zip", env=DangerEnv(), device="cpu")
    assert again.beta == agent.beta and again.horizon == 2 and bool(again.dynamics.fitted)
    restored = again.dynamics.state_dict()
    for name, tensor in agent.dynamics.state_dict().items():
        assert torch.equal(tensor, restored[name]), name
    fears = []
    for model in (agent, again):
        torch.manual_seed(0)  # the imagined steps sample the actor's actions
        with torch.no_grad():
            fears.append(model.fear(PROBE_OBS, PROBE_ACTIONS))
    torch.testing.assert_close(*fears)


def test_bad_settings_are_refused_with_the_fix() -> None:
    from stable_baselines3.common.buffers import ReplayBuffer

    with pytest.raises(ValueError, match="drop replay_buffer_class"):
        FNI("MlpPolicy", DangerEnv(), replay_buffer_class=ReplayBuffer)
    with pytest.raises(ValueError, match="must be >= 1"):
        FNI("MlpPolicy", DangerEnv(), horizon=0)


def _safe_mean_action(model: FNI) -> float:
    with torch.no_grad():
        return float(model.actor(PROBE_OBS[1:2], deterministic=True))


@pytest.mark.slow  # learning: two FNI trainings (~8 s)
def test_the_behaviour_term_keeps_the_actor_near_its_demonstrations() -> None:
    """Alone, this FNI ends far from the demonstrated +0.5 on a safe state (its fear of the unknown brakes
    it); the behaviour term holds the actor near the demonstrations while the critics and the fear learn."""
    torch.set_num_threads(1)
    settings = {"seed": 0, "device": "cpu", "learning_starts": 50, "model_train_freq": 100,
                "model_gradient_steps": 50, "horizon": 2, "model_hidden": 32,
                "policy_kwargs": {"net_arch": [32, 32]}}  # fmt: skip
    free = FNI("MlpPolicy", DangerEnv(), **settings).learn(400)
    anchored = FNI("MlpPolicy", DangerEnv(), bc_weight=5.0, **settings)
    demo_obs = np.random.default_rng(0).uniform(0, 1, (500, 3)).astype(np.float32)
    anchored.set_demonstrations(demo_obs, np.full((500, 1), 0.5, dtype=np.float32))
    anchored.learn(400)
    assert abs(_safe_mean_action(free) - 0.5) > 0.5
    assert abs(_safe_mean_action(anchored) - 0.5) < 0.3
    assert anchored.fit_history and anchored.logger.name_to_value["fni/bc_loss"] < 0.05
    with pytest.raises(ValueError, match="bc_weight needs demonstrations: add an imitation: section"):
        FNI("MlpPolicy", DangerEnv(), bc_weight=1.0, **settings).learn(60)
    with pytest.raises(ValueError, match="one action per observation: 500, 3"):
        anchored.set_demonstrations(demo_obs, np.zeros((3, 1)))
