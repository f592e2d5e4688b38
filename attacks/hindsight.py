"""The hindsight oracle: the best attack schedule of each seeded episode, found by replaying it.

No causal adversary can beat it: it solves the paper's Eq. (2) per episode by search. Seeded episodes
replay exactly (``reset(seed)`` restores the same SUMO state and RNG), so the oracle replays an episode
once per candidate schedule — start step × window length × lure (the corners of the action box) — with
the real perturbation generator (or, with ``force``, the forced action: the AMA bound).
Candidates are tried in order of attacks spent, then start step, and the first that makes the victim
collide is kept: the fewest attacks that suffice, and the earliest critical moment. An episode whose
victim collides unattacked needs no attack; one that no schedule breaks is reported unattacked.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from attacks.adversary_env import AdversaryConfig
from attacks.methods import Attack
from attacks.policies import DecisionPolicy, NoAttack, Schedule, run_attacked_episode
from robustdrive.attack_settings import AttackSettings
from robustdrive.evaluation import EpisodeRecord


def corners(space: Any) -> list[np.ndarray]:
    """The lures the oracle tries: the corners of the action box (high first: ±1 here)."""
    return [
        np.asarray(c, dtype=np.float32) for c in itertools.product(*zip(space.high, space.low, strict=True))
    ]


class Hindsight(Attack):
    """``hindsight``: the per-episode optimum over attack windows, a ceiling for every causal attack."""

    name = "hindsight"
    causal = False
    summary = "oracle: replays each seeded episode and keeps the best attack window (an upper bound)"

    def lengths(self, s: AttackSettings) -> tuple[int, ...]:
        """Window lengths searched, each at most Γ_test."""
        lengths = s.hindsight_lengths or tuple(range(1, s.gamma_test + 1))
        return tuple(sorted({w for w in lengths if 1 <= w <= s.gamma_test}))

    def eval_config(self, s: AttackSettings) -> AdversaryConfig:
        """Unclipped, budget Γ_test; perturbations, or forced actions for the AMA bound."""
        return AdversaryConfig(budget=s.gamma_test, mode="force" if s.force else "perturb", clip=False)

    def policy(self, s: AttackSettings, env: Any, adversary: Any | None) -> DecisionPolicy:
        """The clean run (the search builds its own schedules)."""
        return NoAttack()

    def evaluate_episode(
        self, s: AttackSettings, env: Any, policy: DecisionPolicy, seed: int
    ) -> EpisodeRecord:
        """The best schedule's episode (the first found that collides, by attacks spent then start)."""
        clean = run_attacked_episode(env, NoAttack(), seed)
        if clean.collision:
            return clean
        lures = corners(env.env.action_space)
        for length, start, lure in itertools.product(self.lengths(s), range(clean.steps), lures):
            record = run_attacked_episode(env, Schedule(start, length, lure), seed)
            if record.collision:
                return record
        return clean
