"""Every range of episode seeds robustdrive draws from, in one table of disjoint ranges.

An episode is a function of its seed, so two uses of one seed are one and the same traffic: a victim
scored on seeds it was trained or imitated on, or detectors calibrated on the episodes they are tested
on, would be measured on data they have seen. Each use below owns a range of its own, and
``tests/test_seeds.py`` checks that no two ranges meet and that a benchmark with any replicate count the
CLI accepts stays inside :data:`EVALUATION`.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SeedRange:
    """Seeds ``start .. stop - 1``, reserved for one purpose."""

    name: str
    start: int
    stop: int
    purpose: str

    @property
    def size(self) -> int:
        """How many seeds the range holds."""
        return self.stop - self.start

    def at(self, offset: int, count: int = 1) -> int:
        """The seed ``offset`` into the range, refusing a block of ``count`` seeds that would leave it."""
        if offset < 0 or offset + count > self.size:
            raise ValueError(
                f"seeds {self.start + offset}..{self.start + offset + count - 1} leave the {self.name} range "
                f"{self.start}..{self.stop - 1} ({self.purpose}); use fewer episodes or a smaller offset"
            )
        return self.start + offset

    def overlaps(self, other: SeedRange) -> bool:
        """Whether the two ranges share a seed."""
        return self.start < other.stop and other.start < self.stop


#: Evaluation episodes of every reported metric (``evaluate``, ``attack``, the benchmark's cells).
EVALUATION = SeedRange("evaluation", 0, 100_000, "test episodes of every report")
#: Learning-curve checks while a victim trains.
CURVE = SeedRange("curve", 100_000, 200_000, "victims' learning-curve points")
#: DAgger's rollouts (``DaggerConfig.seed`` is the first, 200,000 by default).
IMITATION = SeedRange("imitation", 200_000, 300_000, "DAgger rollouts")
#: DAgger's quick check after each round (round k: ``+ k * IMITATION_ROUND_STRIDE``).
IMITATION_CHECK = SeedRange("imitation-check", 300_000, 400_000, "DAgger's per-round checks")
#: The adversary's PPO model and training env (``start + the run's seed``).
ADVERSARY_TRAINING = SeedRange("adversary-training", 1_000_000, 2_000_000, "adversary training")
#: Clean episodes the anomaly detectors are fitted on, and the held-out ones that set their thresholds.
DETECTOR_FIT = SeedRange("detector-fit", 2_000_000, 2_100_000, "detector fitting")
DETECTOR_CALIBRATION = SeedRange("detector-calibration", 2_100_000, 2_200_000, "detector thresholds")
#: A victim's RL training env (``start + the run's seed + the step it resumes at``).
VICTIM_TRAINING = SeedRange("victim-training", 3_000_000, 4_000_000, "victim RL training")

#: Episodes the hindsight oracle labels as demonstrations for an adversary's teacher (``teacher_seed ..``).
TEACHER = SeedRange("teacher", 4_000_000, 5_000_000, "oracle demonstrations for adversaries")

#: The hardened victim's fine-tuning env in adversarial training (``start + 1000·seed + round``).
HARDENING = SeedRange("hardening", 5_000_000, 6_000_000, "victim fine-tuning under attack")

#: The rollouts on which a black-box attacker queries the victim to fit its surrogate (``attacks.blackbox``).
SURROGATE = SeedRange("surrogate", 6_000_000, 7_000_000, "victim queries for black-box surrogates")

#: The adversary's own episodes that the oracle relabels, DAgger-style (``attacks.teacher.dagger``; round k:
#: ``+ k * DAGGER_ROUND_STRIDE``).
ADVERSARY_DAGGER = SeedRange("adversary-dagger", 7_000_000, 8_000_000, "the teacher's relabelled rollouts")

#: The episodes a trained adversary's switch threshold is chosen on (``attacks.calibration``).
ADVERSARY_CALIBRATION = SeedRange("adversary-calibration", 8_000_000, 9_000_000, "the switch's threshold")

#: Episodes the hindsight oracle breaks for a victim's hardening, its critical moments joining the
#: consistency term (``defenses.adversarial``: ``start + 1000·(100·seed + round)``).
HARDENING_ORACLE = SeedRange("hardening-oracle", 9_000_000, 10_000_000, "the oracle's moments for hardening")

TABLE = (
    EVALUATION, CURVE, IMITATION, IMITATION_CHECK, ADVERSARY_TRAINING, DETECTOR_FIT, DETECTOR_CALIBRATION,
    VICTIM_TRAINING, TEACHER, HARDENING, SURROGATE, ADVERSARY_DAGGER, ADVERSARY_CALIBRATION,
    HARDENING_ORACLE,
)  # fmt: skip

#: Replicate k of a benchmark evaluates on ``k * REPLICATE_STRIDE ..``: blocks of at most this many episodes.
REPLICATE_STRIDE = 10_000
#: The most replicates a benchmark may have: their evaluation blocks must fit in :data:`EVALUATION`.
MAX_REPLICATES = EVALUATION.size // REPLICATE_STRIDE
#: Seeds between two rounds' checks in :data:`IMITATION_CHECK`.
IMITATION_ROUND_STRIDE = 1_000
#: Seeds between two DAgger rounds' rollouts in :data:`ADVERSARY_DAGGER`.
DAGGER_ROUND_STRIDE = 100_000


def replicate_block(replicate: int, first: int, episodes: int) -> int:
    """The first evaluation seed of ``replicate`` whose cell asks for seeds ``first .. first + episodes``."""
    if not 0 <= replicate < MAX_REPLICATES:
        raise ValueError(f"a benchmark has 1..{MAX_REPLICATES} replicates (--seeds), not {replicate + 1}")
    if first < 0 or first + episodes > REPLICATE_STRIDE:
        raise ValueError(
            f"a benchmark cell evaluates at most {REPLICATE_STRIDE} episodes from eval_seed 0..; "
            f"eval_seed {first} with {episodes} episodes would reach into the next replicate's seeds"
        )
    return EVALUATION.at(replicate * REPLICATE_STRIDE + first, episodes)


__all__ = [
    "ADVERSARY_DAGGER",
    "ADVERSARY_TRAINING",
    "CURVE",
    "DAGGER_ROUND_STRIDE",
    "DETECTOR_CALIBRATION",
    "DETECTOR_FIT",
    "EVALUATION",
    "IMITATION",
    "IMITATION_CHECK",
    "IMITATION_ROUND_STRIDE",
    "MAX_REPLICATES",
    "REPLICATE_STRIDE",
    "SURROGATE",
    "TABLE",
    "VICTIM_TRAINING",
    "SeedRange",
    "replicate_block",
]
