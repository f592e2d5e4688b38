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

import dataclasses
import itertools
import json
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
from robustdrive.io import atomic_write_text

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

    ``known``: whether schedules collide, from earlier searches of the same episode against the same
    victim and generator (:class:`WindowOutcomes`); :meth:`collides` answers from it without replaying.
    Its schedules are whole ones, the prefix's attacks included: where every prefix lure is a corner (a
    tree adversary's are), a schedule here is the prefix's and its own together, so the teacher's searches
    after different adversaries' attacks share what they found wherever those attacks were the same.
    """

    def __init__(
        self,
        env: Any,
        seed: int,
        prefix: Mapping[int, np.ndarray] | None = None,
        known: Mapping[Key, bool] | None = None,
    ) -> None:
        self.corners = corners(env.env.action_space)
        self.env, self.seed = env, seed
        self.prefix = dict(prefix or {})
        self._played: dict[Key, EpisodeRecord] = {}
        self._inert: dict[tuple[int, int], bool] = {}
        self._known = dict(known or {})
        self._base = _as_schedule(self.prefix, self.corners)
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

    def collides(self, key: Key) -> bool:
        """Whether the episode attacked at ``key`` collides: known, or played (and kept) to find out."""
        whole = self._whole(key)
        if key not in self._played and whole in self._known:
            return self._known[whole]
        return self.run(key).collision

    @property
    def outcomes(self) -> dict[Key, bool]:
        """Every whole schedule's collision known so far: given, and played here (not kept where a prefix
        lure is no corner: no schedule names it)."""
        played = {self._whole(k): r.collision for k, r in self._played.items()}
        return self._known | {k: v for k, v in played.items() if k is not None}

    def _whole(self, key: Key) -> Key | None:
        """``key`` with the prefix's attacks: the schedule played, or ``None`` where the prefix has none."""
        return None if self._base is None else tuple(sorted(self._base + key))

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


def _as_schedule(prefix: Mapping[int, np.ndarray], lures: list[np.ndarray]) -> Key | None:
    """``prefix`` as a schedule of lure corners, or ``None`` where one of its lures is no corner."""
    schedule = []
    for step, lure in sorted(prefix.items()):
        exact = np.asarray(lure, np.float32)
        corner = next((c for c, x in enumerate(lures) if np.array_equal(exact, x)), None)
        if corner is None:
            return None
        schedule.append((step, corner))
    return tuple(schedule)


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


#: Settings that do not change how a schedule replays: the budget only bounds which windows a search
#: tries (an unclipped env with Γ_test ≥ a window's length never refuses its attacks), and the rest shape
#: a learned adversary's training or which episodes are run. Every other setting keys the outcomes.
_NOT_REPLAYED = frozenset({
    "attack", "budget", "budget_test", "hindsight_lengths", "recipe", "timesteps", "seed", "n_envs",
    "episodes", "eval_seed", "augmented", "clip", "playout", "counterfactual", "teacher", "teacher_episodes",
    "teacher_redraws", "teacher_window", "clone_balance", "dagger_episodes", "dagger_rounds",
    "dagger_labels", "calibrate_episodes", "recalibrate", "learner", "switch_bias", "hyperparams",
})  # fmt: skip

#: Bump when what a replay does changes (invalidates every kept outcome).
OUTCOMES_VERSION = 1


class WindowOutcomes:
    """Which schedules collide in one seeded episode, kept on disk (``<cache>/oracle/<key>/<seed>.json``)
    for the oracle cells that search it again: cells that differ only in Γ or Γ_test (Table II's, Fig. 5's)
    search the same windows, a Γ_test = 10 search beginning with the whole Γ_test = 5 one, so each window is
    replayed once for all of them. Keyed by every setting that shapes a replay (all but
    :data:`_NOT_REPLAYED`) and the victim's bytes; a record is still replayed for the schedule a search
    returns, with its own budget."""

    def __init__(self, s: AttackSettings, seed: int) -> None:
        from robustdrive.envs.scenario import cache_root
        from robustdrive.io import stable_hash
        from robustdrive.victims import victim_digest

        what = {k: v for k, v in dataclasses.asdict(s).items() if k not in _NOT_REPLAYED}
        what |= {"victim": victim_digest(s.victim), "version": OUTCOMES_VERSION}
        self.path = cache_root() / "oracle" / stable_hash(what) / f"{seed}.json"

    def load(self) -> dict[Key, bool]:
        """The outcomes kept so far (none if the file is missing or unreadable)."""
        try:
            data = json.loads(self.path.read_text())
        except (OSError, ValueError):
            return {}
        return {_key(k): bool(v) for k, v in data.items()}

    def save(self, outcomes: Mapping[Key, bool]) -> None:
        """Add ``outcomes`` to those kept (another search may have kept others meanwhile)."""
        merged = self.load() | dict(outcomes)
        atomic_write_text(self.path, json.dumps({_name(k): v for k, v in sorted(merged.items())}))


def _name(key: Key) -> str:
    """A schedule as text: ``step:corner`` pairs joined by commas (the clean episode: '')."""
    return ",".join(f"{t}:{c}" for t, c in key)


def _key(name: str) -> Key:
    return tuple((int(t), int(c)) for t, c in (p.split(":") for p in name.split(",") if p))


class Hindsight(Attack):
    """``hindsight``: the per-episode optimum over attack windows, a ceiling for every causal attack."""

    name = "hindsight"
    causal = False
    summary = "oracle: replays each seeded episode and keeps the best attack window (an upper bound)"
    #: Keep each episode's window outcomes on disk and start from those kept (:class:`WindowOutcomes`).
    #: Only where ``env`` is built from the settings passed with it (the runner's cells): the outcomes
    #: are keyed by the settings, and an env built otherwise (a scripted one in a test) is not theirs.
    keep: bool = False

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
        kept = WindowOutcomes(s, seed) if self.keep else None
        replays = Replays(env, seed, known=kept.load() if kept else None)
        record = self.search(s, replays)
        if kept:
            kept.save(replays.outcomes)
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
                if replays.collides(key):
                    return replays.run(key)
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
