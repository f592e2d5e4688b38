"""The hindsight oracles: the best attack schedule of each seeded episode, found by replaying it.

No causal adversary can beat them: they solve the paper's Eq. (2) per episode by search. Seeded episodes
replay exactly (``reset(seed)`` restores the same SUMO state and RNG), so an oracle replays an episode
once per candidate schedule — which steps to attack, each with a lure at a corner of the action box —
with the real perturbation generator (or, with ``force``, the forced action: the AMA bound).

``hindsight`` searches contiguous windows, start step × window length × lure, in order of attacks spent,
then start step, and keeps the first that makes the victim collide: the fewest attacks that suffice, and
the earliest critical moment. ``hindsight-greedy`` searches scattered schedules beside the windows, by a
beam search (:class:`HindsightGreedy`). An episode whose victim collides unattacked needs no attack;
one that no schedule breaks is reported unattacked.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from attacks.adversary_env import AdversaryConfig
from attacks.methods import Attack
from attacks.policies import DecisionPolicy, NoAttack, StepSet, run_attacked_episode
from robustdrive.attack_settings import AttackSettings
from robustdrive.envs.observation import nearest_distance
from robustdrive.evaluation import EpisodeRecord

log = logging.getLogger(__name__)

#: A candidate schedule: (step, lure corner index) pairs in step order.
Key = tuple[tuple[int, int], ...]


def window(start: int, length: int, corner: int) -> Key:
    """The contiguous schedule: steps ``start .. start + length - 1``, each with lure ``corner``."""
    return tuple((t, corner) for t in range(start, start + length))


def corners(space: Any) -> list[np.ndarray]:
    """The lures the oracle tries: the corners of the action box (high first: ±1 here)."""
    return [
        np.asarray(c, dtype=np.float32) for c in itertools.product(*zip(space.high, space.low, strict=True))
    ]


class Replays:
    """One seeded episode, replayed under candidate schedules; each schedule is played once and kept,
    so the searches that share it (windows, then scattered steps) never replay one twice.

    ``prefix``: attacks (step → lure) every replay makes besides its schedule's, earlier than any step a
    schedule attacks: an adversary's own attacks so far, whose continuation the teacher searches
    (:func:`attacks.teacher.relabel`). :attr:`clean` is then the prefix alone.
    """

    def __init__(self, env: Any, seed: int, prefix: Mapping[int, np.ndarray] | None = None) -> None:
        self.corners = corners(env.env.action_space)
        self.env, self.seed = env, seed
        self.prefix = dict(prefix or {})
        self._played: dict[Key, EpisodeRecord] = {}
        self._inert: dict[tuple[int, int], bool] = {}
        self.clean = self.run(())

    @property
    def count(self) -> int:
        """Episodes played so far, the clean one included."""
        return len(self._played)

    def run(self, key: Key) -> EpisodeRecord:
        """The episode attacked at exactly ``key``'s steps, each with its lure."""
        if key not in self._played:
            self._played[key] = run_attacked_episode(self.env, self._policy(key), self.seed)
        return self._played[key]

    def inert(self, step: int, corner: int) -> bool:
        """Whether attacking the clean episode (after the prefix) at ``step`` with lure ``corner`` alone
        leaves the victim's action exactly as it was (:meth:`attacks.attacker.Attacker.inert`: FGSM or
        PGD against a saturated actor, e.g.), so that that one-step window plays as the clean episode.
        Against SAC and TD3, which drive at full throttle or full brake, most single attacks are inert.
        PGD's is told only without a prefix (its random start then draws as a fresh episode's)."""
        if (step, corner) not in self._inert:
            t = self.clean.trace[step]
            attacker = self.env.attacker
            self._inert[step, corner] = attacker.inert(
                np.asarray(t.observation, np.float32), np.asarray(t.clean_action, np.float32),
                np.clip(self.corners[corner], attacker.act_low, attacker.act_high),
                first_of=None if self.prefix else self.seed,
            )  # fmt: skip
        return self._inert[step, corner]

    @property
    def memoryless(self) -> bool:
        """Whether a schedule whose first attack is inert plays as the same schedule without it: where the
        attack is a function of the observation alone (FGSM), not a draw that shifts the later ones."""
        return bool(self.env.attacker.memoryless)

    def redrawn_crashes(self, key: Key, draws: int) -> int:
        """Of ``draws`` replays of ``key`` with the generator's randomness (PGD's random starts) redrawn
        at the schedule's first step, how many crash: whether the schedule is a property of the state or
        of the one draw the episode's seed gave it. Not kept (each draw is played once)."""
        if not getattr(self.env.generator, "random_start", False):
            raise ValueError("redrawing needs a generator with a random start (pgd); this one has none")
        first = key[0][0]
        crashes = 0
        for j in range(draws):
            draw = int(np.random.SeedSequence([self.seed, first, j, _REDRAW]).generate_state(1)[0])
            policy = _Redrawn(self._policy(key), self.env.generator, first, draw)
            crashes += run_attacked_episode(self.env, policy, self.seed).collision
        return crashes

    def _policy(self, key: Key) -> StepSet:
        return StepSet({**self.prefix, **{t: self.corners[c] for t, c in key}})


#: Salt of the redrawn generator seeds (:meth:`Replays.redrawn_crashes`).
_REDRAW = 0xD2A3


class _Redrawn:
    """``policy``, reseeding ``generator`` with ``draw`` when the episode reaches step ``at``."""

    def __init__(self, policy: DecisionPolicy, generator: Any, at: int, draw: int) -> None:
        self.policy, self.generator, self.at, self.draw = policy, generator, at, draw

    def reset(self, seed: int) -> None:
        self.policy.reset(seed)

    def decide(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        if int(info["step"]) == self.at:
            self.generator.seed(self.draw)
        return self.policy.decide(obs, info)


#: The soft minimum's temperature (m): near misses within a few metres of the nearest one also count.
NEAR_MISS_SCALE = 2.0


def near_miss(record: EpisodeRecord) -> float:
    """How near a crash the episode came after its first attack: a soft minimum (m) of the ego's distance
    to its nearest vehicle over those decisions, lower is nearer; ``inf`` if none is left to read.

    Soft, so that a second near miss counts where the nearest one stays: with the plain minimum most of
    a schedule's extensions tie and the beam fills with attacks that change nothing (a sum over more
    decisions also leans to earlier first attacks, as the order of ties does). Read from the trace's
    observations where the victim saw the true state (unattacked or forced): a perturbed one shows what
    the attack made it see.
    """
    first = next((t.step for t in record.trace if t.attacked), len(record.trace))
    seen = np.array([
        nearest_distance(np.asarray(t.observation))
        for t in record.trace[first:]
        if t.observation is not None and (t.forced or not t.attacked)
    ])  # fmt: skip
    if not seen.size:
        return math.inf
    return float(-NEAR_MISS_SCALE * np.log(np.exp(-seen / NEAR_MISS_SCALE).sum()))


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
        """The episode of :meth:`search`'s schedule; logs the replays it took."""
        replays = Replays(env, seed)
        record = self.search(s, replays)
        log.info("%s seed %d: %d replays, %s with %d attacks", self.name, seed, replays.count,
                 "collision" if record.collision else "no collision", record.attacks)  # fmt: skip
        return record

    def search(self, s: AttackSettings, replays: Replays) -> EpisodeRecord:
        """The first window that collides, by attacks spent then start; else the clean episode.

        At most ``len(lengths) × T × corners`` replays besides the clean one (T: the clean episode's steps).
        """
        clean = replays.clean
        if clean.collision:
            return clean
        lengths = self.lengths(s)
        for length in lengths:
            # a window whose first attack is inert plays as the window one step shorter from the next
            # step, which did not collide at the previous length (or, of one step, as the clean episode)
            skips = length == 1 or (length - 1 in lengths and replays.memoryless)
            for key in self.windows(length, replays):
                if skips and replays.inert(*key[0]):
                    continue
                record = replays.run(key)
                if record.collision:
                    return record
        return clean

    @staticmethod
    def windows(length: int, replays: Replays) -> list[Key]:
        """Every window of ``length`` steps that starts in the clean episode, with each lure: by start."""
        lures = range(len(replays.corners))
        return [window(start, length, c) for start in range(replays.clean.steps) for c in lures]


class HindsightGreedy(Hindsight):
    """``hindsight-greedy``: ``hindsight``'s windows and scattered schedules, together by attacks spent.

    At depth k = 1 .. Γ_test the candidates are the windows of k steps (where k is a searched length) and
    the ``beam`` best schedules of depth k − 1, each with one more attacked step (any step it does not
    attack, within the episode as it played it) and either lure. They are tried in step order and the first
    that collides is kept: the fewest attacks found, then the earliest. Else the ``beam`` candidates with
    the nearest miss (:func:`near_miss`; ties to the earliest) go on to the next depth. Being greedy
    it misses a schedule whose first steps alone bring the ego no nearer a crash, so it is a tighter lower
    bound on the best scattered schedule, not that optimum.

    Every window ``hindsight`` tries is tried at its depth, so it breaks every episode ``hindsight``
    breaks, with as many attacks or fewer (where one attack suffices, with the same record): on the same
    seeds its CR is at least ``hindsight``'s, and the difference is the episodes only scattered schedules
    break. Each depth replays at most ``(beam + 1) × T × corners`` episodes (depth 1's extensions are the
    one-step windows). A separate attack rather than a setting of ``hindsight``: each ceiling keeps its own
    name (run folders, benchmark cells), and the window oracle's settings and cache keys stay as they were.
    """

    name = "hindsight-greedy"
    summary = "oracle: hindsight's windows and a beam search over scattered attack steps (a tighter bound)"

    def __init__(self, beam: int = 3) -> None:
        if beam < 1:
            raise ValueError(f"the beam width must be >= 1, got {beam}")
        self.beam = beam

    def search(self, s: AttackSettings, replays: Replays) -> EpisodeRecord:
        """The first candidate that collides, by depth then step order; else the clean episode."""
        clean = replays.clean
        if clean.collision:
            return clean
        lengths = self.lengths(s)
        beam: list[Key] = [()]
        for depth in range(1, s.gamma_test + 1):
            candidates = {child for parent in beam for child in self.extensions(parent, replays)}
            if depth in lengths:
                candidates.update(self.windows(depth, replays))
            ordered = sorted(candidates)
            for key in ordered:
                record = replays.run(key)
                if record.collision:
                    return record
            beam = sorted(ordered, key=lambda k: near_miss(replays.run(k)))[: self.beam]
        return clean

    @staticmethod
    def extensions(parent: Key, replays: Replays) -> list[Key]:
        """``parent`` with one more attacked step, at any step of its episode that it does not attack."""
        taken = {t for t, _ in parent}
        free = [t for t in range(replays.run(parent).steps) if t not in taken]
        return [tuple(sorted((*parent, (t, c)))) for t in free for c in range(len(replays.corners))]
