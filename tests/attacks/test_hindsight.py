"""The hindsight oracles on a scripted episode (no SUMO): windows, and scattered schedules beyond them."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from attacks.adversary_env import AdversaryConfig, AdversaryEnv
from attacks.hindsight import Hindsight, HindsightGreedy, Replays, near_miss
from attacks.policies import NoAttack, StepSet, run_attacked_episode
from robustdrive.attack_settings import AttackSettings
from robustdrive.envs.observation import EMPTY_SECTOR, SECTORS

STEPS = 10


class CriticalStepsEnv(gym.Env[np.ndarray, np.ndarray]):
    """Ten decisions; the ego crashes only if it goes (action > 0) at every one of ``critical`` steps.

    Each critical step it goes at brings the other car 20 m nearer than its 40 m (the observation's front
    sector), so a search guided by the near miss finds them. With steps 2 and 5 no window of 3 steps or
    fewer covers both.
    """

    observation_space = gym.spaces.Box(-1.0, 1.0, shape=(2 + 4 * len(SECTORS),), dtype=np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def __init__(self, critical: tuple[int, ...] = (2, 5)) -> None:
        self.critical = critical

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.t, self.went = 0, 0
        return self._obs(), self._info(False)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.t in self.critical and float(np.asarray(action).reshape(-1)[0]) > 0:
            self.went += 1
        self.t += 1
        collision = self.went == len(self.critical)
        return self._obs(), 0.5, collision, self.t >= STEPS and not collision, self._info(collision)

    def _obs(self) -> np.ndarray:
        front = (40.0 - 20.0 * self.went) / 200.0
        sectors = [front, 0.0, 0.0, 0.0] + list(EMPTY_SECTOR) * (len(SECTORS) - 1)
        return np.asarray([0.5, 0.0, *sectors], dtype=np.float32)

    def _info(self, collision: bool) -> dict[str, Any]:
        return {"collision": collision, "success": False, "speed": 7.5, "step": self.t}


class Brakes:
    """A victim that always brakes."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        return -np.ones(1, dtype=np.float32)


def oracle_env(budget: int = 3, critical: tuple[int, ...] = (2, 5)) -> AdversaryEnv:
    """Forced lures (the search is the same through a generator), budget Γ_test."""
    config = AdversaryConfig(budget=budget, mode="force", clip=False)
    return AdversaryEnv(CriticalStepsEnv(critical), Brakes(), None, config)


def settings(budget: int = 3) -> AttackSettings:
    return AttackSettings(attack="hindsight-greedy", budget=budget, force=True)


def attacked(record: Any) -> list[int]:
    return [t.step for t in record.trace if t.attacked]


def test_a_step_set_attacks_exactly_its_steps_with_each_ones_lure() -> None:
    env = oracle_env()
    record = run_attacked_episode(env, StepSet({5: np.array([1.0]), 2: np.array([1.0])}), seed=0)
    assert record.collision and attacked(record) == [2, 5] and record.steps == 6
    mixed = run_attacked_episode(env, StepSet({2: np.array([1.0]), 5: np.array([-1.0])}), seed=0)
    assert not mixed.collision and attacked(mixed) == [2, 5]
    assert [t.lure for t in mixed.trace if t.attacked] == [(1.0,), (-1.0,)]
    # Forced lures leave the observation true: 40 m at step 2, then 20 m at the 7 decisions after it.
    assert near_miss(mixed) == pytest.approx(-2.0 * np.log(np.exp(-20.0) + 7 * np.exp(-10.0)))
    assert near_miss(run_attacked_episode(env, NoAttack(), seed=0)) == float("inf")


def test_the_window_oracle_misses_a_scattered_pair_that_the_beam_search_finds() -> None:
    env = oracle_env()
    windows = Hindsight().evaluate_episode(settings(), env, NoAttack(), seed=0)
    assert not windows.collision and windows.attacks == 0

    replays = Replays(env, seed=0)
    found = HindsightGreedy(beam=1).search(settings(), replays)
    assert found.collision and attacked(found) == [2, 5]
    assert [t.lure for t in found.trace if t.attacked] == [(1.0,), (1.0,)]
    # Clean, depth 1 (10 steps × 2 lures), depth 2 (its windows and the one beam entry's extensions): a
    # bounded, counted search.
    assert replays.count <= 1 + STEPS * 2 + STEPS * 2 + (STEPS - 1) * 2
    assert HindsightGreedy().evaluate_episode(settings(), env, NoAttack(), seed=0) == found


def test_where_a_window_needs_more_attacks_the_beam_search_spends_fewer() -> None:
    """Γ_test = 4: the window 2..5 breaks the episode with 4 attacks; the beam search, with the 2 needed."""
    env = oracle_env(budget=4)
    window = Hindsight().evaluate_episode(settings(4), env, NoAttack(), seed=0)
    assert window.collision and attacked(window) == [2, 3, 4, 5]
    assert attacked(HindsightGreedy().evaluate_episode(settings(4), env, NoAttack(), seed=0)) == [2, 5]


@pytest.mark.parametrize("critical", [(3,), (3, 4), ()])
def test_where_the_best_schedule_is_a_window_both_oracles_return_it(critical: tuple[int, ...]) -> None:
    """One step, two adjacent steps, or a crash unattacked (no critical step: the clean run collides)."""
    env = oracle_env(critical=critical)
    window = Hindsight().evaluate_episode(settings(), env, NoAttack(), seed=0)
    assert window.collision and attacked(window) == list(critical)
    assert HindsightGreedy().evaluate_episode(settings(), env, NoAttack(), seed=0) == window


def test_the_beam_width_is_checked() -> None:
    with pytest.raises(ValueError, match="beam width"):
        HindsightGreedy(beam=0)


class ClockEnv(CriticalStepsEnv):
    """:class:`CriticalStepsEnv` whose observation also tells the step: s_1 = t / 10."""

    def _obs(self) -> np.ndarray:
        obs = super()._obs()
        obs[1] = getattr(self, "t", 0) / 10.0
        return obs


class Saturating:
    """Brakes, then goes: a = clip(10 (s_1 − 0.45), −1, 1), so its action saturates far from step 4.5 and a
    perturbation of s_1 by ε = 0.2 moves it only near there. Its gradient is the unclipped one's."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.clip([10.0 * (np.asarray(obs).reshape(-1)[1] - 0.45)], -1.0, 1.0).astype(np.float32)

    def loss_and_gradient(self, x: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray]:
        raw = 10.0 * (x[1] - 0.45)
        grad = np.zeros_like(x)
        grad[1] = 20.0 * (raw - target[0])
        return float((raw - target[0]) ** 2), grad


def test_an_inert_attack_is_told_from_the_clean_episode_and_its_replays_are_skipped(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """An attack at a step where the victim's action stays saturated changes nothing: told without
    replaying, exactly where the replay's executed action equals the clean one (FGSM, and PGD's first
    attack of an episode); the oracle and the teacher skip those windows and find the same windows (from
    step 3, going at the critical step) in fewer replays."""
    from attacks.perturbation import fgsm, pgd
    from attacks.teacher import critical_window

    def env(generator: Any) -> AdversaryEnv:
        config = AdversaryConfig(budget=3, mode="perturb", clip=False)
        return AdversaryEnv(ClockEnv(critical=(3,)), Saturating(), generator, config)

    def searched(generator: Any) -> tuple[Any, int, Any]:
        replays = Replays(env(generator), seed=0)
        record = Hindsight().search(settings(), replays)
        return record, replays.count, critical_window(Replays(env(generator), seed=0), budget=3)

    for generator in (fgsm(0.2), pgd(0.2, restarts=4)):
        replays = Replays(env(generator), seed=0)
        inert = {(t, c): replays.inert(t, c) for t in range(STEPS) for c in range(2)}
        for (t, c), told in inert.items():
            step = replays.run(((t, c),)).trace[t]
            assert told == (step.executed_action == step.clean_action), (generator, t, c)
        assert inert[0, 0] and inert[0, 1] and inert[9, 0] and not inert[3, 0]  # saturated far from 4.5
        skipping = searched(generator)
        with monkeypatch.context() as m:
            m.setattr(Replays, "inert", lambda self, step, corner: False)
            replaying = searched(generator)
        assert skipping[0] == replaying[0] and skipping[0].collision and attacked(skipping[0]) == [3]
        assert skipping[1] < replaying[1]
        assert skipping[2] is not None and replaying[2] is not None
        assert (skipping[2].start, skipping[2].length) == (replaying[2].start, replaying[2].length) == (3, 1)
    # PGD's later attacks draw where an inert one left the generator: only FGSM's skip longer windows
    assert Replays(env(fgsm(0.2)), seed=0).memoryless and not Replays(env(pgd(0.2)), seed=0).memoryless
    assert not Replays(oracle_env(), seed=0).inert(0, 1)  # forced lures are no perturbation


def test_kept_window_outcomes_let_a_larger_budget_search_skip_what_a_smaller_one_played(
    tmp_path: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A window of three steps breaks the episode (critical steps 2-4): the Γ_test = 2 search plays every
    window of one and two steps in vain and keeps them; the Γ_test = 3 search then replays only the clean
    episode and windows of three, and returns the record a search from nothing returns."""
    import dataclasses

    from attacks.hindsight import WindowOutcomes

    monkeypatch.setenv("ROBUSTDRIVE_CACHE", str(tmp_path))
    env = oracle_env(budget=3, critical=(2, 3, 4))
    oracle = Hindsight()
    oracle.keep = True
    s2, s3 = (AttackSettings(attack="hindsight", budget=5, budget_test=n, force=True) for n in (2, 3))
    assert WindowOutcomes(s2, 0).path == WindowOutcomes(s3, 0).path  # the budget is not part of the key
    assert WindowOutcomes(dataclasses.replace(s3, epsilon=0.2), 0).path != WindowOutcomes(s3, 0).path
    assert not oracle.evaluate_episode(s2, env, NoAttack(), seed=0).collision
    kept = WindowOutcomes(s2, 0).load()
    assert len(kept) == 1 + 2 * STEPS + 2 * STEPS and not any(kept.values())

    fresh = Replays(env, seed=0)
    expected = Hindsight().search(s3, fresh)
    assert expected.collision and attacked(expected) == [2, 3, 4]
    replays = Replays(env, seed=0, known=kept)
    assert oracle.search(s3, replays) == expected and replays.count < fresh.count - 2 * STEPS
    assert oracle.evaluate_episode(s3, env, NoAttack(), seed=0) == expected
    assert WindowOutcomes(s3, 0).load()[((2, 0), (3, 0), (4, 0))]


def test_dagger_keeps_its_searches_for_adversaries_whose_attacks_so_far_agree(
    tmp_path: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Critical steps 6 and 7. An adversary that attacks step 1 with lure +1 is taught the window at 6
    after it; a second one that also attacks step 1 with +1, then step 3, finds the searches after its
    first attack kept (whole schedules, the prefix's attack included) and plays fewer episodes than it
    does from nothing, with the same labels; a prefix lure that is no corner keeps nothing."""
    from attacks.hindsight import WindowOutcomes
    from attacks.teacher import relabel

    monkeypatch.setenv("ROBUSTDRIVE_CACHE", str(tmp_path))
    s = AttackSettings(attack="hindsight", budget=3, force=True)
    go, brake = np.ones(1, np.float32), -np.ones(1, np.float32)

    def labelled(policy: StepSet, kept: WindowOutcomes | None) -> tuple[list[Any], int]:
        env = oracle_env(budget=3, critical=(6, 7))
        labels, _ = relabel(env, policy, 0, budget=3, kept=kept)
        return [(obs.tolist(), decision.tolist()) for obs, decision in labels], env.env_steps

    first, _ = labelled(StepSet({1: go}), WindowOutcomes(s, 0))
    assert [d[0] for _, d in first] == [-1.0] * 6 + [1.0] + [-1.0] * 3  # the window at 6, after step 1
    assert WindowOutcomes(s, 0).load()[((1, 0), (6, 0), (7, 0))]  # kept with the prefix's attack
    second = StepSet({1: go, 3: brake})
    fresh, played = labelled(second, None)
    kept, fewer = labelled(second, WindowOutcomes(s, 0))
    assert kept == fresh and fewer < played
    replays = Replays(oracle_env(critical=(6, 7)), seed=0, prefix={1: 0.5 * go})
    assert replays.collides(((6, 0), (7, 0))) and replays.outcomes == {}
