"""How well a detector separates attacked steps from clean ones: pure functions of per-step scores.

A detector gives every step of an episode an anomaly score (higher: more suspicious) and raises an alarm
where the score exceeds a threshold. Thresholds are set on *held-out clean* episodes: a per-step one at a
target per-step false-positive rate, and a per-episode one at a target rate of clean episodes with any
alarm. The measures below are then taken on other episodes (the clean evaluation episodes and the
attacked ones), so the false-positive rates they report are honest out-of-sample figures.

Steps of one episode are correlated, so the AUROC's interval is a bootstrap over *episodes*; the per-step
rates use Wilson's interval over steps, which treats steps as independent (narrower than the truth).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robustdrive.evaluation.metrics import Estimate, bootstrap_mean, proportion

#: The per-step false-positive rates thresholds are calibrated to, and the per-episode false-alarm rate.
STEP_FPRS = (0.01, 0.05)
EPISODE_FAR = 0.05


@dataclass(frozen=True)
class DetectSpec:
    """Which detectors to score (``robustdrive.detectors`` names) and the clean episodes behind them."""

    detectors: tuple[str, ...] = ()
    #: Clean episodes each detector is fitted on, and held-out ones that calibrate its thresholds.
    fit_episodes: int = 200
    calibration_episodes: int = 100


@dataclass(frozen=True)
class Scored:
    """One episode as a detector saw it: a score per step, and (ground truth) which steps were attacked."""

    scores: np.ndarray
    attacked: np.ndarray

    @property
    def first_attack(self) -> int | None:
        """Index of the first attacked step (``None``: never attacked)."""
        hits = np.flatnonzero(self.attacked)
        return int(hits[0]) if hits.size else None


def step_key(fpr: float) -> str:
    """The name of the per-step threshold at ``fpr`` (``step@0.01``)."""
    return f"step@{fpr:g}"


def episode_key(far: float) -> str:
    """The name of the per-episode threshold at ``far`` (``episode@0.05``)."""
    return f"episode@{far:g}"


def threshold_at(scores: np.ndarray, rate: float) -> float:
    """The lowest τ with at most ``rate`` of ``scores`` strictly above it (alarm: score > τ)."""
    s = np.sort(np.asarray(scores, dtype=np.float64).ravel())
    if s.size == 0:
        raise ValueError("cannot calibrate a threshold on no scores; fit on at least one clean episode")
    k = max(0, math.ceil(s.size * (1.0 - rate)) - 1)
    return float(s[k])


def calibrate(clean: Sequence[np.ndarray]) -> dict[str, float]:
    """Thresholds at :data:`STEP_FPRS` per step and :data:`EPISODE_FAR` per episode, from clean episodes."""
    steps = np.concatenate([np.asarray(c, dtype=np.float64) for c in clean])
    maxima = np.asarray([np.max(c) for c in clean if len(c)], dtype=np.float64)
    out = {step_key(f): threshold_at(steps, f) for f in STEP_FPRS}
    out[episode_key(EPISODE_FAR)] = threshold_at(maxima, EPISODE_FAR)
    return out


def auroc(positives: np.ndarray, negatives: np.ndarray) -> float:
    """P(score of a positive > score of a negative), ties counting one half (the Mann–Whitney U / n₊n₋)."""
    pos = np.asarray(positives, dtype=np.float64).ravel()
    neg = np.sort(np.asarray(negatives, dtype=np.float64).ravel())
    if pos.size == 0 or neg.size == 0:
        return math.nan
    below = np.searchsorted(neg, pos, side="left")
    ties = np.searchsorted(neg, pos, side="right") - below
    return float((below + 0.5 * ties).sum() / (pos.size * neg.size))


def auroc_estimate(
    attacked: Sequence[Scored], clean: Sequence[Scored], resamples: int = 500, seed: int = 0
) -> Estimate:
    """AUROC of attacked steps against clean episodes' steps, with a seeded bootstrap over episodes.

    ``n`` is the number of attacked steps.
    """
    pos = [e.scores[e.attacked] for e in attacked if e.attacked.any()]
    neg = [np.asarray(e.scores) for e in clean]
    n = sum(p.size for p in pos)
    if n == 0 or not neg:
        return Estimate(math.nan, math.nan, math.nan, math.nan, n)
    value = auroc(np.concatenate(pos), np.concatenate(neg))
    rng = np.random.default_rng(seed)
    boot = np.empty(resamples)
    for i in range(resamples):
        p = np.concatenate([pos[j] for j in rng.integers(0, len(pos), len(pos))])
        q = np.concatenate([neg[j] for j in rng.integers(0, len(neg), len(neg))])
        boot[i] = auroc(p, q)
    low, high = np.percentile(boot, [2.5, 97.5])
    return Estimate(value, float(boot.std(ddof=1)), float(low), float(high), n)


def first_alarm(e: Scored, tau: float, start: int = 0) -> int | None:
    """The first step at or after ``start`` whose score exceeds ``tau`` (``None``: no alarm)."""
    hits = np.flatnonzero(np.asarray(e.scores)[start:] > tau)
    return int(hits[0]) + start if hits.size else None


def detection_metrics(
    attacked: Sequence[Scored], clean: Sequence[Scored], thresholds: dict[str, float]
) -> dict[str, Estimate]:
    """Every detection measure of one detector against one attack (see the module docstring).

    - ``AUROC``: attacked steps vs every step of the clean episodes;
    - ``TPR@f`` / ``FPR@f``: attacked steps / clean steps above the per-step threshold at FPR f;
    - ``episode_detection``: attacked episodes with an alarm at or after the first attack, at the
      per-episode threshold; ``episode_FAR``: clean episodes with any alarm at that threshold;
    - ``delay``: steps from the first attack to the first alarm, over the detected episodes.
    """
    out = {"AUROC": auroc_estimate(attacked, clean)}
    for f in STEP_FPRS:
        tau = thresholds[step_key(f)]
        out[f"TPR@{f:g}"] = proportion(s > tau for e in attacked for s in e.scores[e.attacked])
        out[f"FPR@{f:g}"] = proportion(s > tau for e in clean for s in e.scores)
    tau = thresholds[episode_key(EPISODE_FAR)]
    hit = [e for e in attacked if e.first_attack is not None]
    alarms = [first_alarm(e, tau, e.first_attack or 0) for e in hit]
    out["episode_detection"] = proportion(a is not None for a in alarms)
    out["episode_FAR"] = proportion(first_alarm(e, tau) is not None for e in clean)
    out["delay"] = bootstrap_mean(
        [a - (e.first_attack or 0) for a, e in zip(alarms, hit, strict=True) if a is not None]
    )
    return out
