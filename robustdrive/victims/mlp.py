"""A victim's actor read as numpy arrays: the lure loss and its input gradient at batch 1, fast.

Attacks take the gradient of ‖π(s) − a'‖² with respect to s thousands of times a run (PGD-10: ten a
strike; the hindsight oracle and adversary training: every strike of every episode). At batch 1,
torch's autograd spends most of its ≈ 0.4 ms a gradient on dispatch, not arithmetic; the same MLP as
numpy matrix products with its backward pass written out takes a tenth of that.

Only what stable-baselines3 builds for Box observations is covered: a flatten, ``Linear`` layers with
ReLU or tanh between them, a tanh squash (SAC, FNI, TD3), the rescale from [-1, 1] to the action space.
:func:`numpy_actor` returns ``None`` for anything else, and the caller keeps autograd. The arrays are
views of the policy's parameters (no copies), so an actor being trained is always read as it is now.
:func:`torch_actor` reads the same layers for the victim's plain forward pass (``act``): torch's
functional ops on the same tensors, bit-identical to the modules and without their dispatch cost.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.torch_layers import FlattenExtractor
from torch import nn
from torch.nn import functional as F

#: Element-wise activations with their derivative written in terms of the activation's output.
_ACTIVATIONS = {nn.ReLU: "relu", nn.Tanh: "tanh"}


@dataclass(frozen=True)
class NumpyActor:
    """``Linear`` layers each followed by an activation (or none), then ``offset + scale · y``."""

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    activations: tuple[str | None, ...]
    offset: np.ndarray
    scale: np.ndarray

    def action(self, obs: np.ndarray) -> np.ndarray:
        """The unclipped action for one observation (what ``action_tensor`` computes)."""
        return self._forward(obs)[0]

    def loss_and_gradient(self, obs: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray]:
        """‖action(s) − target‖² and its gradient with respect to s (shape of ``obs``, float32)."""
        y, pre = self._forward(obs)
        residual = y - np.asarray(target, dtype=np.float32).reshape(y.shape)
        grad = 2.0 * residual * self.scale
        for w, act, z in zip(reversed(self.weights), reversed(self.activations), reversed(pre), strict=True):
            if act == "relu":
                grad = grad * (z > 0)
            elif act == "tanh":  # 1 − tanh² in float64: in float32 it cancels to noise where tanh saturates
                grad = (grad * (1.0 - np.tanh(z.astype(np.float64)) ** 2)).astype(np.float32)
            grad = grad @ w
        return float(residual @ residual), grad.reshape(np.shape(obs)).astype(np.float32, copy=False)

    def _forward(self, obs: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        h = np.asarray(obs, dtype=np.float32).reshape(-1)
        pre = []
        for w, b, act in zip(self.weights, self.biases, self.activations, strict=True):
            z = w @ h + b
            pre.append(z)
            h = np.maximum(z, 0.0) if act == "relu" else np.tanh(z) if act == "tanh" else z
        return self.offset + self.scale * h, pre


@dataclass(frozen=True)
class PlainMLP:
    """What :func:`plain_mlp` reads off an SB3 actor: its ``Linear`` layers, the activation after each, and
    whether the output is rescaled from [-1, 1] to the action box (SAC, FNI, TD3) or used as is (PPO)."""

    layers: tuple[nn.Linear, ...]
    activations: tuple[str | None, ...]
    low: np.ndarray | None
    high: np.ndarray | None


def plain_mlp(policy: Any, algo: str) -> PlainMLP | None:
    """An SB3 policy's deterministic actor as a :class:`PlainMLP`, or ``None`` if it is not one.

    PPO: the Gaussian mean (policy net, action net). SAC/FNI: tanh of the mean (``latent_pi``, ``mu``),
    TD3: ``mu`` (ending in tanh); both rescaled from [-1, 1] as the victim's ``action_tensor`` does.
    """
    space = policy.action_space
    low = high = None
    if algo == "ppo":
        if getattr(policy, "use_sde", False) or getattr(policy, "squash_output", False):
            return None
        extractor = policy.pi_features_extractor
        modules = [*policy.mlp_extractor.policy_net, policy.action_net]
    else:
        actor = policy.actor
        if algo == "td3":
            modules = list(actor.mu)
        elif getattr(actor, "use_sde", False):
            return None
        else:
            modules = [*actor.latent_pi, actor.mu, nn.Tanh()]
        extractor = actor.features_extractor
        low, high = space.low.astype(np.float32), space.high.astype(np.float32)
    if not isinstance(extractor, FlattenExtractor):
        return None
    layers: list[nn.Linear] = []
    activations: list[str | None] = []
    for module in modules:
        if isinstance(module, nn.Linear):
            layers.append(module)
            activations.append(None)
        elif type(module) in _ACTIVATIONS and layers and activations[-1] is None:
            activations[-1] = _ACTIVATIONS[type(module)]
        elif not isinstance(module, nn.Identity):
            return None
    params = [p for m in layers for p in m.parameters()]
    if not layers or any(p.device.type != "cpu" or p.dtype != torch.float32 for p in params):
        return None
    return PlainMLP(tuple(layers), tuple(activations), low, high)


def numpy_actor(policy: Any, algo: str) -> NumpyActor | None:
    """An SB3 policy's deterministic actor as a :class:`NumpyActor`, or ``None`` if not a plain MLP."""
    mlp = plain_mlp(policy, algo)
    if mlp is None:
        return None
    shape = policy.action_space.shape
    if mlp.low is None or mlp.high is None:
        offset, scale = np.zeros(shape, np.float32), np.ones(shape, np.float32)
    else:
        offset, scale = (mlp.low + mlp.high) / 2, (mlp.high - mlp.low) / 2
    return NumpyActor(
        weights=tuple(m.weight.detach().numpy() for m in mlp.layers),
        biases=tuple(
            m.bias.detach().numpy() if m.bias is not None else np.zeros(m.out_features, np.float32)
            for m in mlp.layers
        ),
        activations=mlp.activations,
        offset=offset,
        scale=scale,
    )


@dataclass(frozen=True)
class TorchActor:
    """A plain MLP actor run as torch's functional ops on the policy's own tensors.

    The same kernels on the same numbers as the modules' forward, so the actions are bit-identical to
    ``action_tensor``'s, without ``nn.Module``'s per-call dispatch, which is most of a batch-1 forward
    (1.6-2.6x faster on the zoo's actors). Every episode a victim drives goes through it.
    """

    weights: tuple[torch.Tensor, ...]
    biases: tuple[torch.Tensor | None, ...]
    activations: tuple[str | None, ...]
    low: torch.Tensor | None
    high: torch.Tensor | None

    def action(self, obs: torch.Tensor) -> torch.Tensor:
        """The unclipped action of a batch of observations (what ``action_tensor`` computes)."""
        h = obs.flatten(1)
        for w, b, act in zip(self.weights, self.biases, self.activations, strict=True):
            h = F.linear(h, w, b)
            h = torch.relu(h) if act == "relu" else torch.tanh(h) if act == "tanh" else h
        if self.low is not None and self.high is not None:  # as action_tensor rescales SAC/TD3's [-1, 1]
            h = self.low + (h + 1.0) * 0.5 * (self.high - self.low)
        return h


def torch_actor(policy: Any, algo: str) -> TorchActor | None:
    """An SB3 policy's deterministic actor as a :class:`TorchActor`, or ``None`` if not a plain MLP."""
    mlp = plain_mlp(policy, algo)
    if mlp is None:
        return None
    return TorchActor(
        weights=tuple(m.weight.detach() for m in mlp.layers),
        biases=tuple(m.bias.detach() if m.bias is not None else None for m in mlp.layers),
        activations=mlp.activations,
        low=None if mlp.low is None else torch.as_tensor(mlp.low),
        high=None if mlp.high is None else torch.as_tensor(mlp.high),
    )


def autograd_loss_and_gradient(
    action_tensor: Callable[[torch.Tensor], torch.Tensor], obs: np.ndarray, target: np.ndarray
) -> tuple[float, np.ndarray]:
    """:meth:`NumpyActor.loss_and_gradient` by autograd, for any differentiable ``action_tensor``."""
    x = torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(1, -1)).requires_grad_(True)
    loss = ((action_tensor(x) - torch.as_tensor(np.asarray(target, dtype=np.float32))) ** 2).sum()
    (grad,) = torch.autograd.grad(loss, x)
    return float(loss.item()), grad.numpy().reshape(np.shape(obs))
