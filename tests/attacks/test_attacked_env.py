"""AttackedEnv in real SUMO: the victim's side of the attacked step, against the adversary's env."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from attacks.adversary_env import AdversaryConfig, AdversaryEnv
from attacks.attacked_env import AttackedEnv
from attacks.attacker import AttackerConfig
from attacks.perturbation import fgsm, pgd
from attacks.policies import Schedule, run_attacked_episode
from robustdrive.victims import SB3Victim, load_victim

LURE = np.array([1.0], dtype=np.float32)


class Recording:
    """The victim under test: acts like ``victim`` and keeps every observation it was shown."""

    def __init__(self, victim: Any) -> None:
        self.victim = victim
        self.seen: list[np.ndarray] = []

    def act(self, obs: np.ndarray) -> np.ndarray:
        self.seen.append(np.array(obs, copy=True))
        return np.asarray(self.victim.act(obs))


def _play(env: AttackedEnv, policy: Recording, seed: int) -> Any:
    obs, _ = env.reset(seed=seed)
    while True:
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        if terminated or truncated:
            return info["episode_record"]


@pytest.mark.parametrize("generator", [fgsm, pgd], ids=["fgsm", "pgd"])
def test_the_wrapped_policy_sees_the_perturbation_exactly_at_the_scheduled_steps(
    make_env: Callable[..., Any], generator: Callable[..., Any]
) -> None:
    victim = load_victim("zoo:ppo")
    env = make_env(observation="extended2")
    start, length, budget = 3, 4, 2
    attacked = AttackedEnv(env, victim, Schedule(start, length, LURE), generator(epsilon=0.1),
                           AttackerConfig(budget=budget))  # fmt: skip
    policy = Recording(victim)
    record = _play(attacked, policy, seed=5)
    hits = [t.step for t in record.trace if t.attacked]
    assert hits == list(range(start, start + budget))  # the window is longer than the budget: Γ cuts it
    assert record.attacks == budget
    low, high = env.observation_space.low, env.observation_space.high
    for t, seen in zip(record.trace, policy.seen, strict=True):
        assert np.array_equal(np.asarray(t.observation, dtype=np.float32), seen)
        assert t.executed_action == tuple(float(x) for x in victim.act(seen))
        if t.attacked:
            assert 0.0 < t.linf <= 0.1 + 1e-6 and np.all(seen >= low - 1e-6) and np.all(seen <= high + 1e-6)
            assert t.executed_action[0] > t.clean_action[0]  # pushed toward the full-throttle lure
        else:
            assert t.linf == 0.0 and t.executed_action == t.clean_action
    # Unattacked steps show the clean observation: the one the clean action was computed from.
    assert all(victim.act(np.asarray(t.observation, dtype=np.float32))[0] == t.clean_action[0]
               for t in record.trace if not t.attacked)  # fmt: skip


@pytest.mark.parametrize("mode", ["perturb", "force"])
def test_traces_equal_the_adversary_envs_on_the_same_seed_and_schedule(
    make_env: Callable[..., Any], mode: str
) -> None:
    victim = load_victim("zoo:ppo")
    env = make_env(observation="extended2")
    schedule = Schedule(2, 3, LURE if mode == "perturb" else np.array([-1.0], dtype=np.float32))
    adversary = AdversaryEnv(env, victim, fgsm(epsilon=0.1), AdversaryConfig(budget=3, mode=mode, clip=False))
    wrapped = AttackedEnv(env, victim, schedule, fgsm(epsilon=0.1), AttackerConfig(budget=3, mode=mode))
    for seed in (0, 7):
        theirs = run_attacked_episode(adversary, schedule, seed)
        ours = _play(wrapped, Recording(victim), seed)
        assert ours == theirs
        assert ours.attacks == 3


def test_the_attacker_uses_the_victims_current_weights(make_env: Callable[..., Any]) -> None:
    """A victim being trained changes between episodes: the clean action and δ come from its new network."""
    import torch

    victim = load_victim("zoo:ppo")
    assert isinstance(victim, SB3Victim)
    env = make_env(observation="extended2")
    wrapped = AttackedEnv(env, victim, Schedule(0, 1, LURE), fgsm(epsilon=0.1), AttackerConfig(budget=1))
    first = _play(wrapped, Recording(victim), seed=1)
    with torch.no_grad():
        victim.policy.action_net.bias += 0.3  # type: ignore[operator]
    second = _play(wrapped, Recording(victim), seed=1)
    step0 = [r.trace[0] for r in (first, second)]
    assert step0[1].clean_action[0] != step0[0].clean_action[0]
    shown = np.asarray(step0[1].observation, dtype=np.float32)
    assert step0[1].executed_action == tuple(float(x) for x in victim.act(shown))


def test_an_sb3_ppo_victim_learns_through_the_wrapper(make_env: Callable[..., Any]) -> None:
    """SB3's learn() drives the wrapper; the attacks hit the network being trained and stay in budget."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    env = make_env(observation="extended2")
    model = PPO("MlpPolicy", DummyVecEnv([lambda: env]), n_steps=64, batch_size=32, n_epochs=1, seed=0,
                device="cpu")  # fmt: skip
    wrapped = AttackedEnv(env, SB3Victim(model.policy, "ppo"), Schedule(1, 2, LURE), fgsm(epsilon=0.1),
                          AttackerConfig(budget=2))  # fmt: skip
    vec = DummyVecEnv([lambda: wrapped])
    vec.seed(0)
    model.set_env(vec)
    before = [p.detach().clone() for p in model.policy.parameters()]
    records: list[Any] = []

    class Collect(BaseCallback):
        def _on_step(self) -> bool:
            records.extend(i["episode_record"] for i in self.locals["infos"] if "episode_record" in i)
            return True

    model.learn(total_timesteps=192, callback=Collect())
    assert any(not torch.equal(a, b) for a, b in zip(before, model.policy.parameters(), strict=True))
    assert records, "no episode finished in 192 steps"
    for record in records:
        assert [t.step for t in record.trace if t.attacked] == [s for s in (1, 2) if s < record.steps]
        assert all(t.linf > 0 for t in record.trace if t.attacked)
        assert [t.budget_left for t in record.trace][:3] == [2, 1, 0][: record.steps]
