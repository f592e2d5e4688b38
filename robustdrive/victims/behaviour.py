"""TD3+BC's behaviour term (Fujimoto & Gu, 2021) in every actor update, for SB3's SAC and TD3 too.

``bc_weight · mean|Q| · mean‖μ(s_D) − a_D‖²`` on a minibatch of demonstration pairs (s_D, a_D): added to
the actor's loss, it keeps a fine-tuned actor near what it demonstrated while the critic's gradient
improves on it, instead of climbing a fresh critic's extrapolation off those actions. The ``mean|Q|``
factor is TD3+BC's normalisation, so a weight means the same whatever the reward scale.

Our FNI has the term in its own update (``FNI(bc_weight=...)``). SB3's SAC and TD3 do not, and copying
their ``train()`` to add one line would fork SB3; :class:`BehaviourTerm` adds the term's gradient to the
actor's gradients just before each of the actor optimiser's steps (a step pre-hook), which is the same
update: SB3 zeroes the actor's gradients, back-propagates its actor loss, then steps.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from stable_baselines3 import SAC, TD3

#: The algorithms whose actor updates :class:`BehaviourTerm` extends (FNI has the term built in).
ADDED_TO = ("sac", "td3")

Demonstrations = tuple[torch.Tensor, torch.Tensor]


def as_demonstrations(obs: np.ndarray, actions: np.ndarray, device: Any = "cpu") -> Demonstrations:
    """(observation, action) pairs as tensors, one action row per observation."""
    if len(obs) != len(actions) or len(obs) == 0:
        raise ValueError(f"demonstrations need one action per observation: {len(obs)}, {len(actions)}")
    x = torch.as_tensor(np.asarray(obs), dtype=torch.float32, device=device)
    y = torch.as_tensor(np.asarray(actions), dtype=torch.float32, device=device)
    return x, y.reshape(len(x), -1)


def sample_demonstrations(demonstrations: Demonstrations, batch_size: int) -> Demonstrations:
    """A minibatch of demonstration pairs, drawn with replacement from torch's generator."""
    obs, actions = demonstrations
    idx = torch.randint(len(obs), (batch_size,), device=obs.device)
    return obs[idx], actions[idx]


def behaviour_loss(mean: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Mean squared gap between the actor's mean actions and the demonstrated ones."""
    return (mean - actions).square().mean()


class BehaviourTerm:
    """The behaviour term in every actor update of an SB3 SAC or TD3 model, from :meth:`set_demonstrations`
    on; :meth:`close` removes it. While the actor is frozen (a fresh critic's warm-up) it adds nothing."""

    def __init__(self, model: SAC | TD3, weight: float) -> None:
        if not isinstance(model, (SAC, TD3)) or weight <= 0:
            raise ValueError(
                f"the behaviour term is for SAC and TD3 with a weight > 0, got {type(model).__name__}"
            )
        self.model, self.weight = model, weight
        self.demonstrations: Demonstrations | None = None
        #: The behaviour loss of each actor update (for logs and tests).
        self.losses: list[float] = []
        self._handle = model.actor.optimizer.register_step_pre_hook(self._before_step)

    def set_demonstrations(self, obs: np.ndarray, actions: np.ndarray) -> None:
        """The (observation, action) pairs the actor's mean is kept near (actions in the actor's range)."""
        self.demonstrations = as_demonstrations(obs, actions, self.model.device)

    def close(self) -> None:
        """Remove the term from the actor's updates."""
        self._handle.remove()

    def _mean(self) -> Callable[[torch.Tensor], torch.Tensor]:
        actor = self.model.actor
        return (lambda o: actor(o, deterministic=True)) if isinstance(self.model, SAC) else actor

    def _before_step(self, optimizer: torch.optim.Optimizer, args: Any, kwargs: Any) -> None:
        if not any(p.requires_grad for group in optimizer.param_groups for p in group["params"]):
            return
        if self.demonstrations is None:
            raise ValueError("the behaviour term (bc_weight) needs demonstrations before the first update")
        with torch.enable_grad():
            obs, actions = sample_demonstrations(self.demonstrations, self.model.batch_size)
            mean = self._mean()(obs)
            with torch.no_grad():
                q_scale = self.model.critic.q1_forward(obs, mean).abs().mean()
            bc = behaviour_loss(mean, actions)
            (self.weight * q_scale * bc).backward()
        self.losses.append(float(bc.detach()))
