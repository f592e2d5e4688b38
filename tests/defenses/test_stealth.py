"""pgd-stealth: every iterate inside the ε-ball, the bounds and the Mahalanobis ellipsoid; still an attack."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from attacks.perturbation import GradientPerturbation
from defenses.detectors import EnvFacts, Mahalanobis, Physics, Stream
from defenses.stealth import StealthPGD
from robustdrive import registry

D = 6
FACTS = EnvFacts(v_max=15.0, beta=7.6, decision_period=1.0, other_max_speed=14.0)


class Linear:
    """A differentiable victim: a = tanh(w · s)."""

    def __init__(self, w: np.ndarray) -> None:
        self.w = torch.as_tensor(w, dtype=torch.float32)

    def action_tensor(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(obs @ self.w).reshape(-1, 1)


def _detector() -> Mahalanobis:
    """Fitted on smooth random walks in [0.2, 0.8]^D: small steps are normal, big ones are not."""
    rng = np.random.default_rng(0)
    streams = []
    for _ in range(60):
        walk = np.clip(0.5 + np.cumsum(rng.normal(0, 0.01, size=(20, D)), axis=0), 0.2, 0.8)
        streams.append(Stream(obs=walk, actions=np.zeros((20, 1)), attacked=np.zeros(20, bool)))
    det = Mahalanobis(FACTS)
    det.fit(streams[:40])
    det.calibrate(streams[40:])
    return det


def _score(det: Mahalanobis, obs: np.ndarray, prev: np.ndarray | None) -> float:
    region = det.ellipsoid(obs, prev)
    return float(np.sum(region.b**2) / region.dim)


@pytest.mark.parametrize("with_prev", [False, True])
def test_the_attack_stays_in_the_ball_the_bounds_and_the_ellipsoid(with_prev: bool) -> None:
    det = _detector()
    tau = det.thresholds["step@0.05"]
    gen = StealthPGD(epsilon=0.1, steps=10, random_start=True, detector=det, margin=0.9, physics=False)
    victim = Linear(np.linspace(-1, 1, D))
    low, high = np.zeros(D, np.float32), np.ones(D, np.float32)
    rng = np.random.default_rng(1)
    for _ in range(5):
        s = np.clip(0.5 + rng.normal(0, 0.01, D), 0, 1).astype(np.float32)
        prev = (s - rng.normal(0, 0.01, D)).astype(np.float32) if with_prev else None
        gen.observed(prev)
        lure = np.array([1.0], np.float32)
        delta = gen(victim, s, lure, low, high)
        assert np.abs(delta).max() <= 0.1 + 1e-6
        assert np.all(s + delta >= low - 1e-6) and np.all(s + delta <= high + 1e-6)
        assert _score(det, (s + delta).astype(np.float64), prev) <= 0.9 * tau * (1 + 1e-3)
        plain = GradientPerturbation(epsilon=0.1, steps=10, random_start=True)(victim, s, lure, low, high)
        assert _score(det, (s + plain).astype(np.float64), prev) > tau  # unconstrained PGD would be caught
        x = torch.as_tensor(s)
        moved = victim.action_tensor((x + torch.as_tensor(delta))[None]).item()
        assert moved > victim.action_tensor(x[None]).item()  # still pushes the action toward the lure
    assert gen.infeasible == 0 and gen.solves == 5 * 11


def test_an_alarming_step_gets_the_least_suspicious_delta() -> None:
    det = _detector()
    gen = StealthPGD(epsilon=0.05, steps=3, detector=det, physics=False)
    s = np.full(D, 0.95, np.float32)  # far outside the clean walks: no δ within 0.05 is accepted
    gen.observed(None)
    delta = gen(
        Linear(np.ones(D)), s, np.array([1.0], np.float32), np.zeros(D, np.float32), np.ones(D, np.float32)
    )
    assert gen.infeasible > 0 and np.abs(delta).max() <= 0.05 + 1e-6
    assert _score(det, (s + delta).astype(np.float64), None) < _score(det, s.astype(np.float64), None)


def test_the_registered_generator_needs_a_mahalanobis_file(tmp_path: Path) -> None:
    factory = registry.load(registry.PERTURBATIONS, "pgd-stealth")
    with pytest.raises(ValueError, match="needs a fitted detector"):
        factory(epsilon=0.1)
    det = _detector()
    det.save(tmp_path / "m.npz")
    gen = factory(epsilon=0.1, steps=4, detector=str(tmp_path / "m.npz"), physics=False)
    assert isinstance(gen, StealthPGD) and gen.steps == 4 and not gen.physics


def test_the_physics_box_leaves_what_the_checks_pin_down_and_passes_them() -> None:
    """A paper-layout step: ego at 5 m/s, a car ahead at 40 m, one left-front at 60 m, four empty sectors."""
    obs = np.zeros(26)
    obs[0], obs[1] = 5.0 / 15.0, 0.25
    for k in range(6):
        obs[2 + 4 * k : 6 + 4 * k] = (1.0, 0.0, 0.0, 0.0)
    obs[2:6] = (40 / 200, 10 / 180, 10 / 15, 0.0)  # front, 10° left
    obs[10:14] = (60 / 200, 50 / 180, 12 / 15, -0.5)  # left-front, 50° left
    prev = obs.copy()
    prev[2] = 45 / 200
    phys = Physics(FACTS)
    low, high = phys.admissible_box(obs, prev)
    assert low[0] == high[0] == 0.0 and low[1] == high[1] == 0.0  # the ego's own speed and heading
    for k in (1, 3, 4, 5):  # empty sectors stay empty
        assert np.all(low[2 + 4 * k : 6 + 4 * k] == 0.0) and np.all(high[2 + 4 * k : 6 + 4 * k] == 0.0)
    assert (obs[3] + low[3]) * 180 == pytest.approx(-30.0) and (obs[3] + high[3]) * 180 == pytest.approx(30.0)
    rng = np.random.default_rng(0)
    for _ in range(20):  # any δ inside the box (and the ε-ball) passes every check the clean step passes
        delta = np.clip(rng.uniform(-0.1, 0.1, 26), low, high)
        stream = Stream(
            obs=np.stack([prev, obs + delta]), actions=np.zeros((2, 1)), attacked=np.zeros(2, bool)
        )
        assert phys.score(stream)[1] == 0.0
    big = obs.copy()
    big[6] = 0.5  # the rear sector was empty: a car appears there at 100 m
    stream = Stream(obs=np.stack([prev, big]), actions=np.zeros((2, 1)), attacked=np.zeros(2, bool))
    assert phys.score(stream)[1] > 0.0
