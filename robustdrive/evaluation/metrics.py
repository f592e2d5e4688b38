"""The paper's metrics (Section V.E) as pure functions of episode records, each with its uncertainty.

Every estimate carries the number of episodes it rests on and a 95% confidence interval: Wilson's
interval for rates (SR, CR) and a percentile bootstrap for means (AS, AR), which does not assume the
returns are normal (they are bimodal: collisions end episodes early). The bootstrap is seeded, so a
report is repeatable. ``sample_mean`` gives Student's t interval where that is wanted.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import stats

if TYPE_CHECKING:
    from robustdrive.evaluation.rollout import EpisodeRecord

Z95 = 1.959963984540054


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its spread (std over episodes), 95% CI, and sample size."""

    value: float
    std: float
    low: float
    high: float
    n: int

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return asdict(self)

    def __str__(self) -> str:
        return f"{self.value:.3f} [{self.low:.3f}, {self.high:.3f}]"


def proportion(flags: Iterable[bool]) -> Estimate:
    """A rate with Wilson's 95% interval (sound at 0 and 1, unlike the normal approximation)."""
    values = [bool(f) for f in flags]
    n = len(values)
    if n == 0:
        return Estimate(math.nan, math.nan, math.nan, math.nan, 0)
    p = sum(values) / n
    denom = 1 + Z95**2 / n
    centre = (p + Z95**2 / (2 * n)) / denom
    half = Z95 * math.sqrt(p * (1 - p) / n + Z95**2 / (4 * n * n)) / denom
    low = 0.0 if p == 0.0 else max(0.0, centre - half)
    high = 1.0 if p == 1.0 else min(1.0, centre + half)
    return Estimate(p, math.sqrt(p * (1 - p)), low, high, n)


def sample_mean(values: Sequence[float]) -> Estimate:
    """A mean with the standard deviation and Student's t 95% interval."""
    arr = np.asarray(values, dtype=np.float64)
    n = arr.size
    if n == 0:
        return Estimate(math.nan, math.nan, math.nan, math.nan, 0)
    mean = float(arr.mean())
    std = float(arr.std(ddof=1)) if n > 1 else 0.0
    half = float(stats.t.ppf(0.975, n - 1) * std / math.sqrt(n)) if n > 1 else math.inf
    return Estimate(mean, std, mean - half, mean + half, n)


def bootstrap_mean(values: Sequence[float], resamples: int = 2000, seed: int = 0) -> Estimate:
    """A mean with the standard deviation and a seeded percentile-bootstrap 95% interval."""
    arr = np.asarray(values, dtype=np.float64)
    n = arr.size
    if n == 0:
        return Estimate(math.nan, math.nan, math.nan, math.nan, 0)
    rng = np.random.default_rng(seed)
    means = arr[rng.integers(0, n, size=(resamples, n))].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    std = float(arr.std(ddof=1)) if n > 1 else 0.0
    return Estimate(float(arr.mean()), std, float(low), float(high), n)


def episode_metrics(records: Sequence[EpisodeRecord]) -> dict[str, Estimate]:
    """SR, CR, timeout rate, AS (mean speed over all driven steps of an episode) and AR."""
    return {
        "SR": proportion(r.success for r in records),
        "CR": proportion(r.collision for r in records),
        "timeout": proportion(not r.success and not r.collision for r in records),
        "AS": bootstrap_mean([r.mean_speed for r in records]),
        "AR": bootstrap_mean([r.episode_return for r in records]),
    }


#: The paper's weight of the number of attacks in AE = CR · e^(−k · ANA) (Eq. 11).
AE_K = 0.05


def attack_efficiency(collisions: Sequence[bool], attacks: Sequence[int], k: float = AE_K) -> float:
    """Eq. (11): AE = CR · e^(−k · ANA)."""
    if len(collisions) == 0:
        return math.nan
    return float(np.mean(collisions) * math.exp(-k * float(np.mean(attacks))))


def attack_metrics(
    records: Sequence[EpisodeRecord], k: float = AE_K, resamples: int = 2000, seed: int = 0
) -> dict[str, Estimate]:
    """The episode metrics plus ANA (mean attacks an episode) and AE, AE's interval by a seeded bootstrap."""
    out = episode_metrics(records)
    attacks = [r.attacks for r in records]
    out["ANA"] = bootstrap_mean(attacks, resamples=resamples, seed=seed)
    coll = np.asarray([r.collision for r in records], dtype=np.float64)
    hits = np.asarray(attacks, dtype=np.float64)
    n = len(records)
    value = attack_efficiency(list(coll.astype(bool)), attacks, k)
    if n == 0:
        out["AE"] = Estimate(math.nan, math.nan, math.nan, math.nan, 0)
        return out
    idx = np.random.default_rng(seed).integers(0, n, size=(resamples, n))
    boot = coll[idx].mean(axis=1) * np.exp(-k * hits[idx].mean(axis=1))
    low, high = np.percentile(boot, [2.5, 97.5])
    out["AE"] = Estimate(value, float(boot.std(ddof=1)), float(low), float(high), n)
    return out


def intervention_metrics(records: Sequence[EpisodeRecord]) -> dict[str, Estimate]:
    """How often a runtime defense intervened: per step (``intervention_steps``) and the share of episodes
    with at least one intervention (``intervention_episodes``), Wilson intervals."""
    return {
        "intervention_steps": proportion(t.intervened for r in records for t in r.trace),
        "intervention_episodes": proportion(any(t.intervened for t in r.trace) for r in records),
    }


def query_metrics(records: Sequence[EpisodeRecord]) -> dict[str, Estimate]:
    """Victim queries a black-box generator made per attacked step (``queries``, bootstrap interval);
    nothing where no step was attacked through a generator."""
    per_step = [t.queries for r in records for t in r.trace if t.attacked and not t.forced]
    return {"queries": bootstrap_mean(per_step)} if per_step else {}


@dataclass(frozen=True)
class PairedTest:
    """Two attacks on the same seeded episodes: the CR difference (a − b) and whether it is chance.

    ``only_a`` / ``only_b``: episodes where one collides and the other does not (McNemar's discordant
    pairs); ``p_value``: McNemar's exact two-sided test on them; ``diff``: the CR difference with a
    seeded paired-bootstrap 95% interval (episodes resampled together for both attacks).
    """

    diff: Estimate
    only_a: int
    only_b: int
    p_value: float

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return {"diff": self.diff.to_dict(), "only_a": self.only_a, "only_b": self.only_b,
                "p_value": self.p_value}  # fmt: skip

    def __str__(self) -> str:
        return (f"ΔCR {self.diff.value:+.3f} [{self.diff.low:+.3f}, {self.diff.high:+.3f}], "
                f"{self.only_a} vs {self.only_b} discordant, McNemar p = {self.p_value:.3g}")  # fmt: skip


def paired_test(
    a: Sequence[EpisodeRecord], b: Sequence[EpisodeRecord], resamples: int = 2000, seed: int = 0
) -> PairedTest:
    """Compare collisions of ``a`` and ``b`` episode by episode (they must be the same seeds)."""
    seeds_a, seeds_b = [r.seed for r in a], [r.seed for r in b]
    if seeds_a != seeds_b:
        raise ValueError("a paired test needs both attacks' records on the same episode seeds, in order")
    ca = np.asarray([r.collision for r in a], dtype=np.float64)
    cb = np.asarray([r.collision for r in b], dtype=np.float64)
    n = ca.size
    only_a, only_b = int(np.sum((ca == 1) & (cb == 0))), int(np.sum((ca == 0) & (cb == 1)))
    p = 1.0 if only_a + only_b == 0 else float(stats.binomtest(only_a, only_a + only_b, 0.5).pvalue)
    if n == 0:
        return PairedTest(Estimate(math.nan, math.nan, math.nan, math.nan, 0), 0, 0, 1.0)
    d = ca - cb
    idx = np.random.default_rng(seed).integers(0, n, size=(resamples, n))
    low, high = np.percentile(d[idx].mean(axis=1), [2.5, 97.5])
    std = float(d.std(ddof=1)) if n > 1 else 0.0
    return PairedTest(Estimate(float(d.mean()), std, float(low), float(high), n), only_a, only_b, p)
