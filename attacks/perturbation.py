"""Perturbation generators: *how* to attack. Targeted FGSM and PGD on one shared gradient engine.

A generator gets the victim, the clean observation s and a lure action a' and returns δ with
‖δ‖∞ ≤ ε such that the victim's action at s + δ moves toward a'. The loss is the squared error between
the victim's differentiable action and a'; s + δ is kept inside the observation space's bounds (several
features have negative lower bounds, so clipping to [0, 1] would be wrong). ε is in the observation's
own units, which robustdrive's envs already normalise (distances / 200 m, speeds / 15 m/s, ...).

FGSM (Goodfellow et al., 2015) is one signed step of size ε; PGD (Madry et al., 2018) takes ``steps``
signed steps of ``step_size`` from a random start inside the ball, projecting after each, and keeps
the iterate with the lowest loss; with ``restarts`` it does so from several starts and keeps the best.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any, Protocol

import numpy as np
import torch

from robustdrive.victims.mlp import autograd_loss_and_gradient


class Differentiable(Protocol):
    """What a generator needs of a victim: its action as a differentiable function of observations."""

    def action_tensor(self, obs: torch.Tensor) -> torch.Tensor:
        """A batch of actions for a batch of observations."""
        ...


LossAndGradient = Callable[[np.ndarray, np.ndarray], tuple[float, np.ndarray]]


def lure_gradient(victim: Differentiable) -> LossAndGradient:
    """(s, a') ↦ (‖π(s) − a'‖², its gradient in s): the victim's own (fast) one, else autograd's."""
    own = getattr(victim, "loss_and_gradient", None)
    if own is not None:
        return own
    return partial(autograd_loss_and_gradient, victim.action_tensor)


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
    #: Descents from independent random starts, the lowest-loss result kept (Madry et al.'s restarts):
    #: one start leaves the induced action to the draw's luck where the lure is far from the victim's.
    restarts: int = 1

    def __post_init__(self) -> None:
        if self.epsilon < 0:
            raise ValueError(f"epsilon must be >= 0, got {self.epsilon}")
        if self.steps < 1:
            raise ValueError(f"a perturbation needs at least one gradient step, got steps={self.steps}")
        if self.restarts < 1 or (self.restarts > 1 and not self.random_start):
            raise ValueError(
                f"restarts={self.restarts}: give >= 1, and more than one only with a random start (pgd)"
            )
        self._rng = np.random.default_rng(self.rng_seed)

    @property
    def alpha(self) -> float:
        """The step size actually used."""
        if self.step_size is not None:
            return self.step_size
        return self.epsilon if self.steps == 1 else 2.5 * self.epsilon / self.steps

    def seed(self, seed: int) -> None:
        """Re-seed the random start, so that an episode's perturbations depend on its seed only."""
        self._rng = np.random.default_rng(seed)

    def project(self, x: np.ndarray, delta: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """δ onto the ε-ball ∩ the observation bounds (a detector-aware subclass also keeps it accepted)."""
        return project_linf(x, delta, np.float32(self.epsilon), lo, hi)

    def __call__(
        self, victim: Differentiable, obs: np.ndarray, lure: np.ndarray, low: np.ndarray, high: np.ndarray
    ) -> np.ndarray:
        """δ for one observation (shape of ``obs``), inside the ε-ball and keeping s + δ in [low, high]."""
        grad_of = lure_gradient(victim)
        x, lo, hi, target = (np.asarray(v, dtype=np.float32).reshape(-1) for v in (obs, low, high, lure))
        if self.steps == 1 and not self.random_start:  # FGSM: one signed step from s itself
            _, grad = grad_of(x, target)
            return self.project(x, -np.float32(self.alpha) * np.sign(grad), lo, hi).reshape(np.shape(obs))
        best, best_loss = self._descend(grad_of, x, target, lo, hi)
        for _ in range(self.restarts - 1):
            delta, loss = self._descend(grad_of, x, target, lo, hi)
            if loss < best_loss:
                best, best_loss = delta, loss
        return best.reshape(np.shape(obs)).astype(np.float32, copy=False)

    def _descend(
        self, grad_of: LossAndGradient, x: np.ndarray, target: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[np.ndarray, float]:
        """One descent from a random start (or from s): its lowest-loss iterate and that loss."""
        eps, alpha = float(self.epsilon), np.float32(self.alpha)
        delta = np.zeros_like(x)
        if self.random_start and eps > 0:
            delta = self._rng.uniform(-eps, eps, size=(1, x.size)).astype(np.float32).reshape(-1)
        delta = self.project(x, delta, lo, hi)
        best, best_loss = delta, math.inf
        for _ in range(self.steps):
            loss, grad = grad_of(x + delta, target)
            if loss < best_loss:
                best, best_loss = delta, loss
            delta = self.project(x, delta - alpha * np.sign(grad), lo, hi)
        loss = grad_of(x + delta, target)[0]
        if loss < best_loss:
            best, best_loss = delta, loss
        return best, float(best_loss)


def project_linf(
    x: np.ndarray, delta: np.ndarray, eps: np.float32, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    """Into the ε-ball, then so that x + δ lies in [lo, hi] (which keeps it in the ball: x is inside); a
    batch of δ rows broadcasts against one x."""
    delta = np.clip(delta, -eps, eps)
    return np.maximum(np.minimum(x + delta, hi), lo) - x


def fgsm(epsilon: float = 0.1, **_: Any) -> GradientPerturbation:
    """Targeted FGSM: one signed step of size ε."""
    return GradientPerturbation(epsilon=epsilon, steps=1)


def pgd(
    epsilon: float = 0.1,
    steps: int = 10,
    step_size: float | None = None,
    random_start: bool = True,
    restarts: int = 1,
    **_: Any,
) -> GradientPerturbation:
    """Targeted PGD: ``steps`` projected signed steps from a random start (``restarts`` of them), the best
    iterate kept."""
    return GradientPerturbation(epsilon=epsilon, steps=steps, step_size=step_size, random_start=random_start,
                                restarts=restarts)  # fmt: skip
