"""DAgger from the gap-accepting driver into SB3 PPO, SAC and TD3 policies (tiny budgets)."""

from __future__ import annotations

import inspect

import numpy as np
import pytest
import torch

from robustdrive.envs import LeftTurnEnv
from robustdrive.victims.imitation import DaggerConfig, dagger, fit, jitter, learner


def _model(algo: str, env: LeftTurnEnv):
    from stable_baselines3 import PPO, SAC, TD3

    cls = {"ppo": PPO, "sac": SAC, "td3": TD3}[algo]
    return cls("MlpPolicy", env, policy_kwargs={"net_arch": [32, 32]}, seed=0, device="cpu")


@pytest.fixture
def env():
    env = LeftTurnEnv(observation="extended")
    yield env
    env.close()


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_fit_regresses_the_deterministic_action_on_labels(env: LeftTurnEnv, algo: str) -> None:
    model = _model(algo, env)
    rng = np.random.default_rng(0)
    obs = rng.uniform(0, 1, (512, 33)).astype(np.float32)
    labels = np.where(obs[:, 26:27] > 0.5, 0.9, -0.9).astype(np.float32)  # a rule the net can learn
    first = fit(model.policy, obs=obs, actions=labels, config=DaggerConfig(gradient_steps=1), rng=rng)
    last = fit(model.policy, obs=obs, actions=labels, config=DaggerConfig(gradient_steps=600), rng=rng)
    assert last < first / 2
    with torch.no_grad():
        pred = learner(model.policy).action_tensor(torch.as_tensor(obs)).numpy()
    assert np.mean(np.sign(pred) == np.sign(labels)) > 0.9
    if algo == "td3":  # fine-tuning starts from the clone: the target actor is the fitted one
        for p, q in zip(model.policy.actor.parameters(), model.policy.actor_target.parameters(), strict=True):
            assert torch.equal(p, q)


def test_learner_refuses_a_policy_it_cannot_act_for() -> None:
    with pytest.raises(ValueError, match="cannot imitate into a Linear"):
        learner(torch.nn.Linear(2, 1))


def test_jitter_moves_only_what_the_expert_reads_and_keeps_empty_lanes_empty() -> None:
    rng = np.random.default_rng(0)
    obs = np.full(39, 0.5, dtype=np.float32)
    obs[27 + 4 :] = 1.0  # lanes 1 and 2 empty
    obs[27], obs[28] = 50 / 200, (50 / 10) / 20  # lane 0, car 0: 50 m at 10 m/s
    obs[29], obs[30] = 1.0, 1.0  # lane 0, car 1: none
    for _ in range(50):
        near = jitter(obs, rng, lanes=3, cars=2, v_max=15.0)
        np.testing.assert_array_equal(near[1:26], obs[1:26])  # the paper features are not the expert's
        np.testing.assert_array_equal(near[29:], obs[29:])  # empty slots stay empty
        assert abs(near[0] - obs[0]) <= 3 / 15 + 1e-6 and abs(near[26] - obs[26]) <= 10 / 200 + 1e-6
        d, tta = near[27] * 200, near[28] * 20
        assert abs(d - 50) <= 10 + 1e-4 and 8 - 1e-3 <= d / tta <= 12 + 1e-3  # speed ± 2 m/s, consistent


def test_dagger_aggregates_labels_over_rounds(env: LeftTurnEnv) -> None:
    model = _model("ppo", env)
    config = DaggerConfig(rounds=1, episodes_per_round=2, gradient_steps=20, check_episodes=1)
    history, observations, actions = dagger(env, model.policy, config=config)
    assert [h["round"] for h in history] == [0, 1]
    assert history[0]["beta"] == 1.0 and history[1]["beta"] == 0.5
    assert history[1]["samples"] > history[0]["samples"] > 0
    assert all(np.isfinite(h["loss"]) for h in history)
    assert len(observations) == len(actions) == history[-1]["samples"]  # every label, for a later BC term


def test_only_the_last_round_fits_for_final_gradient_steps(env: LeftTurnEnv, monkeypatch) -> None:
    from robustdrive.victims import imitation

    steps: list[int] = []
    real = imitation.fit

    def recording(*args, **kwargs):
        call = inspect.signature(real).bind(*args, **kwargs)  # however the library passes them
        call.apply_defaults()
        steps.append(call.arguments["steps"])
        return real(*args, **kwargs)

    monkeypatch.setattr(imitation, "fit", recording)
    config = DaggerConfig(rounds=2, episodes_per_round=1, gradient_steps=3, final_gradient_steps=7,
                          check_episodes=1)  # fmt: skip
    dagger(env, _model("td3", env).policy, config=config)
    assert steps == [3, 3, 7]


def test_augmented_dagger_labels_jittered_copies_with_the_unprivileged_expert(env: LeftTurnEnv) -> None:
    model = _model("sac", env)
    small = {"rounds": 0, "episodes_per_round": 1, "gradient_steps": 5, "check_episodes": 1}
    plain = dagger(env, model.policy, config=DaggerConfig(**small, privileged=False)).history
    augmented = dagger(env, model.policy, config=DaggerConfig(**small, privileged=False, augment=3)).history
    assert augmented[0]["samples"] == 4 * plain[0]["samples"]  # same seeded episode, 3 copies a state
    with pytest.raises(ValueError, match="augment needs the unprivileged expert"):
        dagger(env, model.policy, config=DaggerConfig(**small, augment=1))
