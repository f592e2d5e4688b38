"""FGSM / PGD: inside the ε-ball and the observation bounds; they move a trained victim toward the lure."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import torch

from attacks.perturbation import GradientPerturbation, fgsm, pgd
from robustdrive import registry
from robustdrive.envs.observation import bounds
from robustdrive.victims import load_victim


class Linear:
    """A differentiable toy victim: action = w · obs."""

    def __init__(self, w: np.ndarray) -> None:
        self.w = torch.as_tensor(w, dtype=torch.float32)

    def action_tensor(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs @ self.w).reshape(-1, 1)


@pytest.fixture(scope="module")
def states() -> np.ndarray:
    """Observations a real victim visits: uniform draws inside the paper observation's bounds."""
    low, high = bounds("paper", 3)
    rng = np.random.default_rng(0)
    return rng.uniform(low, high, size=(40, low.size)).astype(np.float32)


@pytest.mark.parametrize("make", [fgsm, pgd])
@pytest.mark.parametrize("eps", [0.0, 0.05, 0.3])
def test_delta_stays_in_the_ball_and_the_bounds(make: Any, eps: float, states: np.ndarray) -> None:
    low, high = bounds("paper", 3)
    rng = np.random.default_rng(1)
    victim = Linear(rng.normal(size=low.size))
    gen = make(epsilon=eps)
    edge = np.where(rng.random(low.size) < 0.5, low, high)  # every feature at one of its bounds
    for s in [*states[:5], edge]:
        for lure in (-1.0, 1.0):
            d = gen(victim, s, np.array([lure]), low, high)
            assert d.shape == s.shape and d.dtype == np.float32
            assert np.abs(d).max() <= eps + 1e-6
            assert np.all(s + d >= low - 1e-6) and np.all(s + d <= high + 1e-6)


def test_fgsm_is_one_signed_step_of_size_eps() -> None:
    w = np.array([1.0, -2.0, 0.5], dtype=np.float32)
    s = np.full(3, 0.5, dtype=np.float32)
    d = fgsm(epsilon=0.1)(Linear(w), s, np.array([1.0]), np.zeros(3), np.ones(3))
    # action 0.25 < lure 1: descend the squared error, i.e. move along sign(w)
    np.testing.assert_allclose(d, 0.1 * np.sign(w), atol=1e-6)


def test_pgd_reaches_a_lure_fgsm_overshoots() -> None:
    """PGD keeps its best iterate, so on a steep victim it lands nearer the lure than one big FGSM step."""
    w = np.full(4, 10.0, dtype=np.float32)
    s = np.full(4, 0.5, dtype=np.float32)
    victim, lure = Linear(w), np.array([20.5])  # clean action 20: the lure is 0.05 away in every feature
    lo, hi = np.zeros(4), np.ones(4)
    gap = {}
    for name, gen in (("fgsm", fgsm(epsilon=0.2)), ("pgd", pgd(epsilon=0.2, steps=20))):
        attacked = torch.as_tensor(s + gen(victim, s, lure, lo, hi))[None]
        gap[name] = abs(float(victim.action_tensor(attacked)) - 20.5)
    assert gap["pgd"] < gap["fgsm"]


def test_pgd_random_start_is_seeded(states: np.ndarray) -> None:
    low, high = bounds("paper", 3)
    victim = Linear(np.random.default_rng(2).normal(size=low.size))
    a, b = pgd(epsilon=0.1, steps=3), pgd(epsilon=0.1, steps=3)
    a.seed(7)
    b.seed(7)
    np.testing.assert_array_equal(
        a(victim, states[0], np.ones(1), low, high), b(victim, states[0], np.ones(1), low, high)
    )


def test_restarts_keep_the_best_start(states: np.ndarray) -> None:
    """k starts never end farther from the lure than the first of them alone, and on a victim whose
    action saturates (tanh) from some starts they end nearer on average; one restart is plain PGD."""

    class Saturating(Linear):
        def action_tensor(self, obs: torch.Tensor) -> torch.Tensor:
            return torch.tanh(4.0 * super().action_tensor(obs))

    low, high = bounds("paper", 3)
    victim = Saturating(np.random.default_rng(3).normal(size=low.size))
    gaps = []
    for s in states[:20]:
        lure = np.array([-float(np.sign(victim.action_tensor(torch.as_tensor(s)[None])))])
        one, many, plain = pgd(0.1, steps=3), pgd(0.1, steps=3, restarts=6), pgd(0.1, steps=3, restarts=1)
        for g in (one, many, plain):
            g.seed(11)
        a, b = one(victim, s, lure, low, high), many(victim, s, lure, low, high)
        np.testing.assert_array_equal(a, plain(victim, s, lure, low, high))
        gap = [abs(float(victim.action_tensor(torch.as_tensor(s + d)[None])) - lure[0]) for d in (a, b)]
        assert gap[1] <= gap[0] + 1e-6
        gaps.append(gap)
    assert np.mean([g[1] for g in gaps]) < np.mean([g[0] for g in gaps])


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="epsilon"):
        GradientPerturbation(epsilon=-1)
    with pytest.raises(ValueError, match="step"):
        GradientPerturbation(steps=0)
    with pytest.raises(ValueError, match="random start"):
        GradientPerturbation(steps=1, restarts=3)  # FGSM from s: every restart is the same step


def test_restarts_need_a_random_start_generator() -> None:
    from attacks.build import make_generator
    from robustdrive.attack_settings import AttackSettings

    assert make_generator(AttackSettings(pg="pgd", pgd_restarts=4)).restarts == 4
    assert "pgd_restarts" not in AttackSettings(pg="pgd").to_dict()  # old cache keys unchanged
    with pytest.raises(ValueError, match="--pg fgsm has none"):
        make_generator(AttackSettings(pg="fgsm", pgd_restarts=4))


def test_registry_finds_the_generators() -> None:
    assert {"fgsm", "pgd"} <= set(registry.names(registry.PERTURBATIONS))
    assert registry.load(registry.PERTURBATIONS, "pgd")(epsilon=0.2).steps == 10
    with pytest.raises(ValueError, match="registered: fgsm, pgd"):
        registry.load(registry.PERTURBATIONS, "cw")


@pytest.fixture(scope="module")
def visited(play_episode: Callable[..., Any]) -> np.ndarray:
    """Observations of real SUMO episodes driven by the PPO zoo victim (the env is closed again)."""
    import gymnasium as gym

    victim = load_victim("zoo:ppo-paper")
    env = gym.make("robustdrive/LeftTurn-v0")
    try:
        return np.concatenate([play_episode(env, seed, victim.act).acted_on for seed in range(2)])[::2]
    finally:
        env.close()


# td3-paper is left out: its actor is saturated at +1 on every visited state (tanh), so the gradient
# vanishes and no gradient attack moves it (docs/attacks.md).
@pytest.mark.parametrize("zoo_name", ["ppo-paper", "sac-paper"])
@pytest.mark.parametrize("make", [fgsm, pgd])
def test_moves_a_trained_victim_toward_the_lure(zoo_name: str, make: Any, visited: np.ndarray) -> None:
    victim = load_victim(f"zoo:{zoo_name}")
    low, high = bounds("paper", 3)
    gen = make(epsilon=0.1)
    for lure in (-1.0, 1.0):
        clean = victim.act(visited).reshape(-1)
        attacked = np.array([victim.act(s + gen(victim, s, np.array([lure]), low, high))[0] for s in visited])
        assert np.abs(attacked - lure).mean() < np.abs(clean - lure).mean() - 0.02
