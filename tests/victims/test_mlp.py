"""The numpy actor: the same lure loss, gradient and FGSM step as autograd, and always the current weights;
the torch actor: the same actions as the modules, bit for bit."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common import policies
from torch import nn

from attacks.perturbation import GradientPerturbation, fgsm, pgd
from robustdrive.victims import load_victim
from robustdrive.victims.mlp import autograd_loss_and_gradient, numpy_actor, torch_actor
from robustdrive.victims.sb3 import SB3Victim

ZOO = ["zoo:ppo", "zoo:sac", "zoo:td3", "zoo:fni", "zoo:ppo-paper"]


def _states(victim: SB3Victim, n: int = 200) -> np.ndarray:
    space = victim.observation_space
    return (
        np.random.default_rng(0).uniform(space.low, space.high, size=(n, space.shape[0])).astype(np.float32)
    )


@pytest.mark.parametrize("name", ZOO)
def test_gradient_and_fgsm_equal_autograd(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """As close to the exact gradient (autograd in float64) as autograd in float32 is, and the same FGSM."""
    monkeypatch.setattr(policies, "preprocess_obs", lambda obs, *_, **__: obs)  # it casts to float32
    victim = load_victim(name)
    assert isinstance(victim, SB3Victim)
    actor = numpy_actor(victim.policy, victim.algo)
    assert actor is not None  # every zoo victim is a plain MLP: the fast path is the one attacks take
    exact = SB3Victim(copy.deepcopy(victim.policy).double(), victim.algo)
    low, high = victim.observation_space.low, victim.observation_space.high
    for s in _states(victim):
        for lure in (np.array([1.0], np.float32), np.array([-1.0], np.float32)):
            loss, grad = autograd_loss_and_gradient(victim.action_tensor, s, lure)  # float32
            x = torch.as_tensor(s[None], dtype=torch.float64).requires_grad_(True)
            exact_loss = ((exact.action_tensor(x) - torch.as_tensor(lure, dtype=torch.float64)) ** 2).sum()
            (exact_grad,) = torch.autograd.grad(exact_loss, x)
            g = exact_grad.numpy()[0]
            fast_loss, fast_grad = victim.loss_and_gradient(s, lure)
            scale = 1.0 + float(np.abs(g).max())
            # float32 both: sums over 256 units round differently, a few 1e-6 of the gradient's scale
            assert abs(fast_loss - exact_loss.item()) <= 1e-5 * (1.0 + loss)
            assert np.abs(fast_grad - g).max() <= max(1e-5 * scale, 2 * np.abs(grad - g).max())
            action = victim.action_tensor(torch.as_tensor(s[None]))[0].detach().numpy()
            np.testing.assert_allclose(actor.action(s), action, rtol=1e-5, atol=1e-5)
            # FGSM's step is the gradient's sign: equal wherever rounding cannot flip it
            step = fgsm(0.1)(victim, s, lure, low, high)
            reference = GradientPerturbation(0.1).project(s, -0.1 * np.sign(g).astype(np.float32), low, high)
            clear = np.abs(g) > 1e-5 * scale
            np.testing.assert_array_equal(step[clear], reference[clear])


def test_pgd_through_the_fast_path_equals_pgd_through_autograd() -> None:
    victim = load_victim("zoo:ppo")
    slow = type("Autograd", (), {"action_tensor": staticmethod(victim.action_tensor)})()  # no fast gradient
    low, high = victim.observation_space.low, victim.observation_space.high
    same = 0
    states = _states(victim, 50)
    for s in states:
        a, b = pgd(0.1, steps=10), pgd(0.1, steps=10)
        a.seed(3), b.seed(3)
        same += np.array_equal(a(victim, s, np.ones(1, np.float32), low, high),
                               b(slow, s, np.ones(1, np.float32), low, high))  # fmt: skip
    assert same >= 0.9 * len(states)  # a sign lost in rounding may, rarely, change one iterate


def test_the_numpy_actor_reads_the_weights_as_they_are_now() -> None:
    model = PPO("MlpPolicy", "Pendulum-v1", seed=0, device="cpu", policy_kwargs={"net_arch": [16, 16]})
    victim = SB3Victim(model.policy, "ppo")
    s, lure = np.zeros(3, np.float32) + 0.3, np.ones(1, np.float32)
    before = victim.loss_and_gradient(s, lure)[1].copy()
    with torch.no_grad():
        for p in model.policy.mlp_extractor.policy_net.parameters():
            p.mul_(-2.0)  # in place, as an optimiser step or load_state_dict writes
    after = victim.loss_and_gradient(s, lure)
    reference = autograd_loss_and_gradient(victim.action_tensor, s, lure)[1]
    np.testing.assert_allclose(after[1], reference, rtol=1e-5, atol=1e-6)
    assert not np.allclose(after[1], before)


def test_other_architectures_fall_back_to_autograd() -> None:
    model = PPO("MlpPolicy", "Pendulum-v1", seed=0, device="cpu",
                policy_kwargs={"net_arch": [8], "activation_fn": nn.ELU})  # fmt: skip
    victim = SB3Victim(model.policy, "ppo")
    assert numpy_actor(model.policy, "ppo") is None and torch_actor(model.policy, "ppo") is None
    s, lure = np.full(3, 0.2, np.float32), np.ones(1, np.float32)
    loss, grad = victim.loss_and_gradient(s, lure)
    ref_loss, ref_grad = autograd_loss_and_gradient(victim.action_tensor, s, lure)
    assert loss == ref_loss
    np.testing.assert_array_equal(grad, ref_grad)


@pytest.mark.parametrize("name", ZOO)
def test_act_through_the_torch_actor_is_bit_identical_to_the_modules(name: str) -> None:
    """``act`` skips nn.Module's dispatch on plain MLPs: the same actions to the last bit, one or a batch."""
    victim = load_victim(name)
    assert isinstance(victim, SB3Victim)
    assert torch_actor(victim.policy, victim.algo) is not None
    states = _states(victim)
    with torch.no_grad():
        reference = victim._clip(victim.action_tensor(torch.as_tensor(states)))
        singles = [victim._clip(victim.action_tensor(torch.as_tensor(s[None])))[0] for s in states]
    np.testing.assert_array_equal(victim.act(states), reference)
    for s, expected in zip(states, singles, strict=True):  # batch 1 rounds differently from a batch
        np.testing.assert_array_equal(victim.act(s), expected)


def test_the_torch_actor_reads_the_weights_as_they_are_now() -> None:
    model = PPO("MlpPolicy", "Pendulum-v1", seed=0, device="cpu", policy_kwargs={"net_arch": [16, 16]})
    victim = SB3Victim(model.policy, "ppo")
    s = np.full(3, 0.3, np.float32)
    before = victim.act(s).copy()
    with torch.no_grad():
        model.policy.action_net.weight.mul_(-2.0)
        expected = victim._clip(victim.action_tensor(torch.as_tensor(s[None])))[0]
    np.testing.assert_array_equal(victim.act(s), expected)
    assert not np.array_equal(victim.act(s), before)
