"""TD3+BC's behaviour term added to SB3's SAC and TD3 actor updates through the optimiser's pre-step hook."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch
from danger_env import DangerEnv
from stable_baselines3 import SAC, TD3

from robustdrive.victims.behaviour import BehaviourTerm, sample_demonstrations


def _model(algo: type[SAC] | type[TD3], **changes: Any) -> SAC | TD3:
    """A small model on DangerEnv (fresh settings each time: SB3 writes into policy_kwargs)."""
    return algo("MlpPolicy", DangerEnv(), seed=0, device="cpu", learning_starts=50,
                policy_kwargs={"net_arch": [32, 32]}, **changes)  # fmt: skip


def _demos(n: int = 200, action: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    obs = np.random.default_rng(0).uniform(0, 1, (n, 3)).astype(np.float32)
    return obs, np.full((n, 1), action, dtype=np.float32)


def _mean(model: SAC | TD3, obs: torch.Tensor) -> torch.Tensor:
    return model.actor(obs, deterministic=True) if isinstance(model, SAC) else model.actor(obs)


@pytest.mark.parametrize("algo", [SAC, TD3])
def test_the_hook_adds_exactly_the_weighted_behaviour_gradient(algo: type[SAC] | type[TD3]) -> None:
    """Before the actor's step, its gradients gain w·mean|Q₁(s_D, μ(s_D))|·∇mean‖μ(s_D) − a_D‖² on a
    minibatch, and nothing else (the critic's scale carries no gradient)."""
    torch.set_num_threads(1)
    model = _model(algo, batch_size=64)
    term = BehaviourTerm(model, weight=2.0)
    term.set_demonstrations(*_demos())
    optimizer, params = model.actor.optimizer, list(model.actor.parameters())
    optimizer.zero_grad()
    torch.manual_seed(1)
    term._before_step(optimizer, (), {})
    hooked = [torch.zeros_like(p) if p.grad is None else p.grad.clone() for p in params]
    torch.manual_seed(1)
    assert term.demonstrations is not None
    obs, actions = sample_demonstrations(term.demonstrations, 64)
    mean = _mean(model, obs)
    scale = model.critic.q1_forward(obs, mean).abs().mean().detach()
    loss = 2.0 * scale * (mean - actions).square().mean()
    expected = torch.autograd.grad(loss, params, allow_unused=True)  # SAC's log-std head is not in μ
    for p, got, want in zip(params, hooked, expected, strict=True):
        torch.testing.assert_close(got, torch.zeros_like(p) if want is None else want, rtol=1e-5, atol=1e-7)
    assert any(g.any() for g in hooked)
    assert all(p.grad is None or not p.grad.any() for p in model.critic.parameters())
    assert len(term.losses) == 1


def test_no_pull_where_the_actor_already_acts_as_demonstrated_or_is_frozen() -> None:
    torch.set_num_threads(1)
    model = _model(TD3)
    term = BehaviourTerm(model, weight=5.0)
    obs = _demos()[0]
    with torch.no_grad():
        own = model.actor(torch.as_tensor(obs)).numpy()
    term.set_demonstrations(obs, own)
    before = [p.detach().clone() for p in model.actor.parameters()]
    model.actor.optimizer.zero_grad()
    model.actor.optimizer.step()  # only the hook's gradient, which is 0 here: Adam moves nothing
    for p, q in zip(model.actor.parameters(), before, strict=True):
        torch.testing.assert_close(p.detach(), q)
    term.set_demonstrations(*_demos(action=-0.9))
    model.actor.requires_grad_(False)  # FrozenActor's warm-up
    model.actor.optimizer.step()
    assert all(p.grad is None or not p.grad.any() for p in model.actor.parameters())
    term.close()
    model.actor.requires_grad_(True)
    model.actor.optimizer.zero_grad()
    model.actor.optimizer.step()  # removed: nothing pulls any more
    for p, q in zip(model.actor.parameters(), before, strict=True):
        torch.testing.assert_close(p.detach(), q)


@pytest.mark.parametrize("algo", [SAC, TD3])
def test_the_term_holds_the_actor_near_its_demonstrations_in_learning(algo: type[SAC] | type[TD3]) -> None:
    """Left alone on DangerEnv the actor leaves −0.5 (TD3 goes to +1); with the term, through SB3's own
    train(), it stays near the demonstrated −0.5 while the critic learns, in every actor update."""
    torch.set_num_threads(1)
    obs, actions = _demos(500, action=-0.5)
    states = torch.as_tensor(obs)
    free = _model(algo).learn(400)
    anchored = _model(algo)
    term = BehaviourTerm(anchored, weight=5.0)
    term.set_demonstrations(obs, actions)
    anchored.learn(400)
    with torch.no_grad():
        free_gap = abs(float(_mean(free, states).mean()) + 0.5)
        anchored_gap = abs(float(_mean(anchored, states).mean()) + 0.5)
    assert anchored_gap < 0.15 and anchored_gap < free_gap / 2
    assert len(term.losses) == anchored._n_updates // getattr(anchored, "policy_delay", 1) > 0


def test_bad_uses_are_one_line_errors() -> None:
    model = _model(TD3)
    with pytest.raises(ValueError, match="weight > 0"):
        BehaviourTerm(model, weight=0.0)
    term = BehaviourTerm(model, weight=1.0)
    with pytest.raises(ValueError, match="needs demonstrations before the first update"):
        model.actor.optimizer.step()
    with pytest.raises(ValueError, match="one action per observation: 200, 3"):
        term.set_demonstrations(_demos()[0], np.zeros((3, 1)))
