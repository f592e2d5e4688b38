"""The AdversaryEnv in real SUMO: budget, ANA, clipping, play-out, AMA, replays, the hindsight ceiling."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from attacks.adversary_env import AdversaryConfig, AdversaryEnv
from attacks.hindsight import Hindsight
from attacks.perturbation import fgsm
from attacks.policies import BrakeTimed, NoAttack, Schedule, run_attacked_episode
from robustdrive.attack_settings import AttackSettings
from robustdrive.envs.drivers import GapAcceptingDriver
from robustdrive.evaluation.rollout import run_episode
from robustdrive.victims import load_victim

EPS = 0.1


@pytest.fixture(scope="module")
def ppo() -> Any:
    return load_victim("zoo:ppo-paper")


@pytest.fixture
def make_adv(make_env: Callable[..., Any], ppo: Any) -> Iterator[Callable[..., AdversaryEnv]]:
    """AdversaryEnvs around a LeftTurn-v0 env and the PPO zoo victim (closed by ``make_env``)."""
    base: list[Any] = []

    def make(victim: Any = ppo, observation: str = "paper", **config: Any) -> AdversaryEnv:
        if not base:
            base.append(make_env(observation=observation))
        return AdversaryEnv(
            base[0], victim=victim, generator=fgsm(epsilon=EPS), config=AdversaryConfig(**config)
        )

    yield make


ALWAYS = np.array([1.0, -1.0], dtype=np.float32)  # switch on, lure full braking


def drive(env: AdversaryEnv, seed: int, action: np.ndarray = ALWAYS) -> tuple[list[dict[str, Any]], bool]:
    """Step a constant adversary action to the end of the adversary's episode; infos and whether clipped."""
    _, info = env.reset(seed=seed)
    infos = [info]
    while True:
        _, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            return infos, bool(info["clipped"])


def test_no_attack_replays_the_plain_rollout_step_for_step(
    make_adv: Callable[..., AdversaryEnv], ppo: Any
) -> None:
    env = make_adv(budget=3, clip=False)
    for seed in (0, 3):
        attacked = run_attacked_episode(env, policy=NoAttack(), seed=seed)
        plain = run_episode(env.env, policy=ppo, seed=seed)
        assert attacked.attacks == 0
        assert (attacked.steps, attacked.episode_return, attacked.collision, attacked.mean_speed) == (
            plain.steps, plain.episode_return, plain.collision, plain.mean_speed,
        )  # fmt: skip
        first, second = (Schedule(start=2, length=3, lure=np.array([-1.0])) for _ in range(2))
        again = run_attacked_episode(env, policy=first, seed=seed)
        assert again == run_attacked_episode(env, policy=second, seed=seed)
        assert [t.step for t in again.trace if t.attacked] == [2, 3, 4][: max(0, again.steps - 2)]


def test_budget_is_never_exceeded_and_ana_counts_the_perturbations(
    make_adv: Callable[..., AdversaryEnv],
) -> None:
    env = make_adv(budget=3, clip=False)
    infos, clipped = drive(env, 0)
    record = infos[-1]["episode_record"]
    assert not clipped and record.steps > 3
    assert record.attacks == 3 == sum(t.attacked for t in record.trace)
    assert [t.budget_left for t in record.trace[:4]] == [2, 1, 0, 0]
    for t in record.trace:
        assert t.linf <= EPS + 1e-6
        assert (t.lure is not None) == t.attacked
        if not t.attacked:
            assert t.executed_action == t.clean_action


def test_clipping_ends_the_adversary_episode_when_the_budget_is_spent(
    make_adv: Callable[..., AdversaryEnv],
) -> None:
    env = make_adv(budget=2, clip=True)
    infos, clipped = drive(env, 1)
    assert clipped and len(infos) == 3  # reset + two attacked steps
    assert infos[-1]["budget_left"] == 0
    with pytest.raises(RuntimeError, match="reset"):
        env.step(ALWAYS)


def rewards_and_last_info(env: AdversaryEnv, seed: int) -> tuple[list[float], dict[str, Any]]:
    """The adversary's reward of each step of ALWAYS (attack, brake) to the end of its episode, and the
    last step's info."""
    env.reset(seed=seed)
    rewards = []
    while True:
        _, reward, terminated, truncated, info = env.step(ALWAYS)
        rewards.append(float(reward))
        if terminated or truncated:
            return rewards, info


def test_playout_runs_the_episode_to_its_end_and_pays_a_later_collision(
    make_adv: Callable[..., AdversaryEnv], ppo: Any
) -> None:
    """Γ = 2 braking lures at steps 0 and 1. Seed 15: ppo-paper gets through unattacked, but lured it
    crashes many steps after the budget is spent; seed 0: it gets through lured too."""
    env = make_adv(budget=2, clip=True, playout=True)
    assert not run_episode(env.env, policy=ppo, seed=15).collision
    rewards, info = rewards_and_last_info(env, 15)
    assert rewards == [0.0, 1.0]  # two decisions; the clipping step pays the collision of the play-out
    record = info["episode_record"]
    assert record.attacks == 2 and record.collision and not info["clipped"]
    assert record.steps > 2 and not record.trace[-1].attacked  # the crash came in the unattacked play-out
    # Clipped without the play-out, the same episode ends at the clipping step and earns nothing.
    rewards, info = rewards_and_last_info(make_adv(budget=2, clip=True), 15)
    assert rewards == [0.0, 0.0] and info["clipped"] and "episode_record" not in info
    rewards, info = rewards_and_last_info(env, 0)
    assert rewards == [0.0, 0.0]
    record = info["episode_record"]
    assert record.attacks == 2 and record.steps > 2 and record.success and not record.collision


def test_unlimited_attacks_every_step(make_adv: Callable[..., AdversaryEnv]) -> None:
    env = make_adv(budget=None, always_attack=True, clip=False)
    obs, _ = env.reset(seed=2)
    assert obs[env.env.observation_space.shape[0]] == 1.0  # n_t / Γ reads 1 without a budget
    infos, _ = drive(env, 2, np.array([-1.0, 0.5], dtype=np.float32))  # switch off: ignored
    record = infos[-1]["episode_record"]
    assert record.attacks == record.steps and infos[-1]["budget_left"] is None


def test_observation_layouts(make_adv: Callable[..., AdversaryEnv], ppo: Any) -> None:
    env = make_adv(budget=4)
    obs, _ = env.reset(seed=0)
    d = env.env.observation_space.shape[0]
    assert env.observation_space.shape == (d + 2,) and env.observation_space.contains(obs)
    np.testing.assert_allclose(obs[d + 1 :], ppo.act(obs[:d]))
    assert obs[d] == 1.0
    obs, *_ = env.step(ALWAYS)
    assert obs[d] == pytest.approx(0.75)
    plain = make_adv(budget=4, augmented=False)
    assert plain.observation_space.shape == (d,)
    with pytest.raises(ValueError, match="finite numbers"):
        env.step(np.array([np.nan, 0.0]))


def test_action_modification_executes_the_lure(make_adv: Callable[..., AdversaryEnv]) -> None:
    env = make_adv(budget=3, mode="force", clip=False)
    infos, _ = drive(env, 0, np.array([0.3, -0.4], dtype=np.float32))
    for t in infos[-1]["episode_record"].trace[:3]:
        assert t.attacked and t.executed_action == pytest.approx((-0.4,)) and t.linf == 0.0


def test_hindsight_is_at_least_the_timed_rule_on_the_same_seeds(make_env: Callable[..., Any]) -> None:
    """Against the yielding gap driver (obs-only, LeftTurn-v2), forced actions, Γ = 2."""
    env = AdversaryEnv(make_env(observation="extended2"), victim=GapAcceptingDriver(), generator=None,
                       config=AdversaryConfig(budget=2, mode="force", clip=False))  # fmt: skip
    settings = AttackSettings(attack="hindsight", budget=2, force=True, hindsight_lengths=(1, 2))
    oracle, timed = Hindsight(), BrakeTimed(np.ones(1, dtype=np.float32))
    hits = {"oracle": 0, "timed": 0}
    for seed in range(3):
        rule = run_attacked_episode(env, policy=timed, seed=seed)
        best = oracle.evaluate_episode(settings, env=env, policy=NoAttack(), seed=seed)
        hits["timed"] += rule.collision
        hits["oracle"] += best.collision
        assert best.collision >= rule.collision
        assert best.attacks <= 2
    assert hits["oracle"] >= 1


def test_counterfactual_pays_only_for_collisions_the_clean_victim_avoids(
    make_adv: Callable[..., AdversaryEnv],
) -> None:
    """ppo-paper collides unattacked on seed 3; one FGSM lure of −1 at step 0 breaks seed 15 (hindsight)."""
    env = make_adv(budget=1, counterfactual=True)
    off = np.array([-1.0, 0.0], dtype=np.float32)

    def total(seed: int | None, first: np.ndarray) -> tuple[float, bool]:
        env.reset(seed=seed)
        action, reward = first, 0.0
        while True:
            _, r, terminated, truncated, info = env.step(action)
            reward += float(r)
            action = off
            if terminated or truncated:
                return reward, bool(info.get("episode_record") and info["episode_record"].collision)

    assert total(3, off) == (0.0, True)  # a collision that happens anyway earns nothing
    assert total(15, ALWAYS) == (1.0, True)  # clipped after the attack, played out: the crash is credited
    # Unseeded episodes are replayed exactly too: unattacked, no episode earns anything, crash or not.
    total(7, off)
    outcomes = [total(None, off) for _ in range(12)]
    assert all(r == 0.0 for r, _ in outcomes) and any(crashed for _, crashed in outcomes)
