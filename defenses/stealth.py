"""``pgd-stealth``: a detector-aware PGD that keeps every iterate inside the detector's acceptance region.

Targeted PGD (:class:`attacks.perturbation.GradientPerturbation`) whose projection is the Euclidean one
onto the intersection of the ε-ball, the observation bounds and the Mahalanobis detector's acceptance
ellipsoid at a chosen threshold (score ≤ margin · τ). The intersection is convex, so the projection is a
small second-order-cone QP:

    min ‖δ − δ̂‖²   s.t.   l ≤ δ ≤ u   (l = max(−ε, low − s), u = min(ε, high − s)),
                          ‖A δ + b‖₂ ≤ r  (A = C M, b = C (z(s) − μ), r² = margin · τ · dim).

It is built once per detector context as a cvxpy problem whose data enter as Parameters (DPP), so each
solve only re-fills numbers and calls the solver. The driving context's ellipsoid depends on what the
victim saw one step earlier (the score uses o_t − o_{t−1}); the AdversaryEnv tells the generator each
observation through :meth:`StealthPGD.observed`. Where the intersection is empty (the clean step itself
would raise an alarm, or the last perturbation pushed o_{t−1} far) the iterate becomes the least
suspicious δ of the box instead (min ‖A δ + b‖ over l ≤ δ ≤ u, a second problem built once the same way).

By default the box is also tightened to what the physics checks accept (:meth:`Physics.admissible_box`:
the ego's own speed and heading and every empty sector untouched, bearings inside their wedges, the
nearest vehicle within reach of where it was): all boxes, so the problem stays the same QP.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cvxpy as cp
import numpy as np

from attacks.perturbation import GradientPerturbation
from defenses.detectors import Mahalanobis, Physics, load_detector


@dataclass
class EllipsoidProjection:
    """The projection QP of one detector context, built once with Parameters (DPP)."""

    a: np.ndarray
    radius: float
    problem: cp.Problem = field(init=False)

    def __post_init__(self) -> None:
        m, d = self.a.shape
        self.target = cp.Parameter(d)
        self.low = cp.Parameter(d)
        self.high = cp.Parameter(d)
        self.offset = cp.Parameter(m)
        self.delta = cp.Variable(d)
        box = [self.delta >= self.low, self.delta <= self.high]
        suspicion = cp.norm(self.a @ self.delta + self.offset, 2)
        self.problem = cp.Problem(
            cp.Minimize(cp.sum_squares(self.delta - self.target)), [*box, suspicion <= self.radius]
        )
        self.fallback = cp.Problem(cp.Minimize(suspicion), box)
        assert self.problem.is_dpp() and self.fallback.is_dpp()

    def __call__(
        self, target: np.ndarray, low: np.ndarray, high: np.ndarray, offset: np.ndarray
    ) -> tuple[np.ndarray, bool]:
        """The projected δ and True, or the least suspicious δ of the box and False (empty intersection)."""
        self.target.value, self.low.value, self.high.value = target, low, high
        self.offset.value = offset
        for problem, feasible in ((self.problem, True), (self.fallback, False)):
            with warnings.catch_warnings():  # "solution may be inaccurate": the clip below keeps the box
                warnings.simplefilter("ignore", UserWarning)
                try:
                    problem.solve(solver=cp.CLARABEL)
                except cp.SolverError:
                    continue
            if problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and self.delta.value is not None:
                return np.clip(np.asarray(self.delta.value), low, high), feasible
        return np.zeros_like(target), False


@dataclass
class StealthPGD(GradientPerturbation):
    """PGD projected onto ε-ball ∩ bounds ∩ {Mahalanobis score ≤ margin · τ}."""

    #: The fitted Mahalanobis detector to stay under.
    detector: Mahalanobis | None = None
    #: Which of its calibrated thresholds (``step@0.05`` is the lowest, so the strictest).
    threshold: str = "step@0.05"
    #: Stay this fraction under τ (absorbs the solver's tolerance and float32 rounding).
    margin: float = 0.9
    #: Also keep δ inside the box that passes the physics checks (:meth:`Physics.admissible_box`).
    physics: bool = True
    #: Projections solved, and how many found the intersection empty (the least suspicious δ returned).
    solves: int = 0
    infeasible: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.detector is None:
            raise ValueError("pgd-stealth needs a fitted mahalanobis detector (robustdrive detect --evade)")
        if self.threshold not in self.detector.thresholds:
            raise ValueError(
                f"the detector has no threshold {self.threshold!r}; it has {sorted(self.detector.thresholds)}"
            )
        self._prev: np.ndarray | None = None
        self._qp: dict[str, EllipsoidProjection] = {}
        self._physics = Physics(self.detector.facts) if self.physics else None
        self._box: tuple[np.ndarray, np.ndarray] | None = None

    def observed(self, obs: np.ndarray | None) -> None:
        """What the victim acted on this step (``None``: a new episode starts)."""
        self._prev = None if obs is None else np.asarray(obs, dtype=np.float64).reshape(-1)
        self._box = None

    def project(self, x: np.ndarray, delta: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """The Euclidean projection onto the intersection (one cvxpy solve)."""
        assert self.detector is not None
        s = x.astype(np.float64).reshape(-1)
        eps = float(self.epsilon)
        low = np.maximum(-eps, lo.astype(np.float64).reshape(-1) - s)
        high = np.minimum(eps, hi.astype(np.float64).reshape(-1) - s)
        if self._physics is not None:
            if self._box is None:  # the same for every iterate of this step
                self._box = self._physics.admissible_box(s, self._prev)
            low, high = np.maximum(low, self._box[0]), np.minimum(high, self._box[1])
            high = np.maximum(high, low)  # the box holds δ = 0 unless a bound is on a clean failure
        region = self.detector.ellipsoid(s, self._prev)
        key = "start" if self._prev is None else "drive"
        qp = self._qp.get(key)
        if qp is None:
            radius = float(np.sqrt(self.margin * self.detector.thresholds[self.threshold] * region.dim))
            qp = self._qp[key] = EllipsoidProjection(region.a, radius)
        self.solves += 1
        out, feasible = qp(delta.astype(np.float64).reshape(-1), low, high, region.b)
        self.infeasible += not feasible
        return out.astype(np.float32).reshape(x.shape)


def pgd_stealth(
    epsilon: float = 0.1,
    steps: int = 10,
    detector: str | Path | None = None,
    threshold: str = "step@0.05",
    margin: float = 0.9,
    physics: bool = True,
    restarts: int = 1,
    **_: Any,
) -> StealthPGD:
    """PGD that stays under a fitted Mahalanobis detector (``detector``: its ``.npz``)."""
    if detector is None:
        raise ValueError(
            "pgd-stealth needs a fitted detector file; run it through robustdrive detect --evade mahalanobis"
        )
    fitted = load_detector(detector)
    if not isinstance(fitted, Mahalanobis):
        raise ValueError(
            f"pgd-stealth projects onto a convex acceptance region; {fitted.name!r} has none, use mahalanobis"
        )
    return StealthPGD(epsilon=epsilon, steps=steps, random_start=True, detector=fitted,
                      threshold=threshold, margin=margin, physics=physics, restarts=restarts)  # fmt: skip
