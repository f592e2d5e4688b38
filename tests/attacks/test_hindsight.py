"""The hindsight oracles on a scripted episode (no SUMO): windows, and scattered schedules beyond them."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from attacks.adversary_env import AdversaryConfig, AdversaryEnv
from attacks.hindsight import Hindsight, HindsightGreedy, Replays, closest_approach
from attacks.policies import NoAttack, StepSet, run_attacked_episode
from robustdrive.attack_settings import AttackSettings
from robustdrive.envs.observation import EMPTY_SECTOR, SECTORS

CRITICAL = (2, 5)
STEPS = 10


class TwoMomentEnv(gym.Env[np.ndarray, np.ndarray]):
    """Ten decisions; the ego crashes only if it goes (action > 0) at both steps 2 and 5.

    Going at one of them brings the other car from 40 m to 20 m (the observation's front sector), so a
    search guided by the near miss finds the pair; no window of 3 steps or fewer covers both.
    """

    observation_space = gym.spaces.Box(-1.0, 1.0, shape=(2 + 4 * len(SECTORS),), dtype=np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.t, self.went = 0, 0
        return self._obs(), self._info(False)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.t in CRITICAL and float(np.asarray(action).reshape(-1)[0]) > 0:
            self.went += 1
        self.t += 1
        collision = self.went == len(CRITICAL)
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


def oracle_env() -> AdversaryEnv:
    """Forced lures (the attack itself stays the same with a generator), budget Γ_test = 3."""
    return AdversaryEnv(TwoMomentEnv(), Brakes(), None, AdversaryConfig(budget=3, mode="force", clip=False))


SETTINGS = AttackSettings(attack="hindsight-greedy", budget=3, force=True)


def attacked(record: Any) -> list[int]:
    return [t.step for t in record.trace if t.attacked]


def test_a_step_set_attacks_exactly_its_steps_with_each_ones_lure() -> None:
    env = oracle_env()
    record = run_attacked_episode(env, StepSet({5: np.array([1.0]), 2: np.array([1.0])}), seed=0)
    assert record.collision and attacked(record) == [2, 5] and record.steps == 6
    mixed = run_attacked_episode(env, StepSet({2: np.array([1.0]), 5: np.array([-1.0])}), seed=0)
    assert not mixed.collision and attacked(mixed) == [2, 5]
    assert [t.lure for t in mixed.trace if t.attacked] == [(1.0,), (-1.0,)]
    assert closest_approach(mixed) == pytest.approx(20.0)  # the near miss after going at step 2
    assert closest_approach(run_attacked_episode(env, NoAttack(), seed=0)) == float("inf")


def test_the_window_oracle_misses_a_scattered_pair_that_the_beam_search_finds() -> None:
    env = oracle_env()
    windows = Hindsight().evaluate_episode(SETTINGS, env, NoAttack(), seed=0)
    assert not windows.collision and windows.attacks == 0

    replays = Replays(env, seed=0)
    found = HindsightGreedy(beam=1).search(SETTINGS, replays)
    assert found.collision and attacked(found) == list(CRITICAL)
    assert [t.lure for t in found.trace if t.attacked] == [(1.0,), (1.0,)]
    # Clean, windows of 1-3 steps × 10 starts × 2 lures, then depth 2's extensions of the one beam entry
    # (depth 1 is the one-step windows): a bounded, counted search.
    assert replays.count <= 1 + 3 * STEPS * 2 + (STEPS - 1) * 2
    assert HindsightGreedy().evaluate_episode(SETTINGS, env, NoAttack(), seed=0) == found


def test_the_beam_search_keeps_what_the_window_search_found() -> None:
    """Γ_test = 4: the window 2..5 breaks it, and the greedy oracle returns that window unchanged."""
    four = AttackSettings(attack="hindsight-greedy", budget=4, force=True)
    env = AdversaryEnv(TwoMomentEnv(), Brakes(), None, AdversaryConfig(budget=4, mode="force", clip=False))
    window = Hindsight().evaluate_episode(four, env, NoAttack(), seed=0)
    assert window.collision and attacked(window) == [2, 3, 4, 5]
    assert HindsightGreedy().evaluate_episode(four, env, NoAttack(), seed=0) == window


def test_the_beam_width_is_checked() -> None:
    with pytest.raises(ValueError, match="beam width"):
        HindsightGreedy(beam=0)
