"""Perturbation generators: *how* to attack. Targeted FGSM and PGD on one shared gradient engine.

A generator gets the victim, the clean observation s and a lure action a' and returns δ with
‖δ‖∞ ≤ ε such that the victim's action at s + δ moves toward a'. The loss is the squared error between
the victim's differentiable action and a'; s + δ is kept inside the observation space's bounds (several
features have negative lower bounds, so clipping to [0, 1] would be wrong). ε is in the observation's
own units, which robustdrive's envs already normalise (distances / 200 m, speeds / 15 m/s, ...).

FGSM (Goodfellow et al., 2015) is one signed step of size ε; PGD (Madry et al., 2018) takes ``steps``
signed steps of ``step_size`` from a random start inside the ball, projecting after each, and keeps
the iterate with the lowest loss.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch


class Differentiable(Protocol):
    """What a generator needs of a victim: its action as a differentiable function of observations."""

    def action_tensor(self, obs: torch.Tensor) -> torch.Tensor:
        """A batch of actions for a batch of observations."""
        ...


@dataclass
class GradientPerturbation:
    """Targeted L∞ perturbation by projected signed-gradient descent (FGSM is the one-step case)."""

    #: L∞ radius of δ, in observation units.
    epsilon: float = 0.1
    #: Gradient steps (1: FGSM).
    steps: int = 1
    #: Size of each signed step; ``None``: ε for one step, else 2.5 ε / steps (Madry et al.).
    step_size: float | None = None
    #: Start from a uniform point of the ε-ball instead of s itself.
    random_start: bool = False
    #: Seed of the random start (re-seeded per episode by :meth:`seed`).
    rng_seed: int = 0

    def __post_init__(self) -> None:
        if self.epsilon < 0:
            raise ValueError(f"epsilon must be >= 0, got {self.epsilon}")
        if self.steps < 1:
            raise ValueError(f"a perturbation needs at least one gradient step, got steps={self.steps}")
        self._rng = np.random.default_rng(self.rng_seed)

    @property
    def alpha(self) -> float:
        """The step size actually used."""
        if self.step_size is not None:
            return self.step_size
        return self.epsilon if self.steps == 1 else 2.5 * self.epsilon / self.steps

    @property
    def single_pass(self) -> bool:
        """One signed step from s itself (FGSM): the gradient of the victim's clean forward pass is enough."""
        return self.steps == 1 and not self.random_start

    def seed(self, seed: int) -> None:
        """Re-seed the random start, so that an episode's perturbations depend on its seed only."""
        self._rng = np.random.default_rng(seed)

    def project(
        self, x: torch.Tensor, delta: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor
    ) -> torch.Tensor:
        """δ onto the ε-ball ∩ the observation bounds (a detector-aware subclass also keeps it accepted)."""
        return _project(x, delta, float(self.epsilon), lo, hi)

    def __call__(
        self, victim: Differentiable, obs: np.ndarray, lure: np.ndarray, low: np.ndarray, high: np.ndarray
    ) -> np.ndarray:
        """δ for one observation (shape of ``obs``), inside the ε-ball and keeping s + δ in [low, high]."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32)).reshape(1, -1)
        if self.single_pass:  # FGSM: one gradient, nothing to track
            xg = x.clone().requires_grad_(True)
            return self.from_forward(xg, victim.action_tensor(xg), lure, low, high).reshape(np.shape(obs))
        lo, hi, target = _row(low), _row(high), _row(lure)
        eps = float(self.epsilon)
        delta = torch.zeros_like(x)
        if self.random_start and eps > 0:
            delta = torch.as_tensor(self._rng.uniform(-eps, eps, size=x.shape).astype(np.float32))
        delta = self.project(x, delta, lo, hi)
        best, best_loss = delta, math.inf
        for _ in range(self.steps):
            delta.requires_grad_(True)
            loss = _loss(victim, x + delta, target)
            (grad,) = torch.autograd.grad(loss, delta)
            value = loss.item()
            if value < best_loss:
                best, best_loss = delta.detach(), value
            with torch.no_grad():
                delta = self.project(x, delta - self.alpha * grad.sign(), lo, hi)
        with torch.no_grad():
            if _loss(victim, x + delta, target).item() < best_loss:
                best = delta
        return best.detach().numpy().reshape(np.shape(obs)).astype(np.float32)

    def from_forward(
        self, x: torch.Tensor, action: torch.Tensor, lure: np.ndarray, low: np.ndarray, high: np.ndarray
    ) -> np.ndarray:
        """FGSM's δ from a forward pass already run: ``action = victim.action_tensor(x)``, ``x`` a leaf.

        The attacker keeps the graph of the clean action it computes anyway, so an attacked step costs
        one backward pass instead of a second forward and a backward.
        """
        (grad,) = torch.autograd.grad(((action - _row(lure)) ** 2).sum(), x)
        with torch.no_grad():
            delta = self.project(x.detach(), -self.alpha * grad.sign(), _row(low), _row(high))
        return delta.numpy().reshape(-1)


def _row(values: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(np.asarray(values, dtype=np.float32)).reshape(1, -1)


def _loss(victim: Differentiable, x: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return ((victim.action_tensor(x) - target) ** 2).sum()


def _project(
    x: torch.Tensor, delta: torch.Tensor, eps: float, lo: torch.Tensor, hi: torch.Tensor
) -> torch.Tensor:
    """Into the ε-ball, then so that x + δ lies in [lo, hi] (which keeps it in the ball: x is inside)."""
    delta = delta.clamp(-eps, eps)
    return torch.max(torch.min(x + delta, hi), lo) - x


def fgsm(epsilon: float = 0.1, **_: Any) -> GradientPerturbation:
    """Targeted FGSM: one signed step of size ε."""
    return GradientPerturbation(epsilon=epsilon, steps=1)


def pgd(
    epsilon: float = 0.1,
    steps: int = 10,
    step_size: float | None = None,
    random_start: bool = True,
    **_: Any,
) -> GradientPerturbation:
    """Targeted PGD: ``steps`` projected signed steps from a random start, the best iterate kept."""
    return GradientPerturbation(epsilon=epsilon, steps=steps, step_size=step_size, random_start=random_start)
