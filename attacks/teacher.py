"""The hindsight oracle as the adversary's teacher: *when* and *which lure*, cloned before RL fine-tunes.

Against victims that drive well, the moments that break them are rare and short (the crash follows the
last attack by about two decisions), and clipped, sparse-reward PPO that starts from a random switch
spends its budget long before it meets them. The oracle (:class:`attacks.hindsight.Hindsight`) finds
them by replay. For each teacher episode (seeds from :data:`robustdrive.seeds.TEACHER`, disjoint from
every evaluation and training seed), the oracle's window is replayed and every decision observation
(s_t, n_t/Γ, a_t) is labelled with the oracle's decision: switch +1 and its lure inside the window,
−1 elsewhere (an episode it cannot break, or that crashes unattacked, teaches −1 throughout: hold the
budget). The labels are cloned into the PPO policy's mean (weighted MSE, the two classes balanced, the
lure fitted only where the switch is on), then RL fine-tunes it as usual. The evaluated adversary is
the PPO policy alone: it acts on (s_t, n_t, a_t) and nothing of the teacher is left at test time.

Labelling is the expensive part (the oracle replays each episode once per candidate window), so it
runs in chunks over worker processes, each chunk saved as it finishes, in a store keyed by what the
labels depend on (:func:`store`: the victim's bytes, env, scenario, generator, ε, Γ, observation, the
episodes): an interrupted run resumes, and the adversaries of other training seeds against the same
victim clone the same demonstrations (their seeds then differ in the clone's minibatches and in RL).
The trained adversary's ``train.json`` counts the env steps the labels took: those played, where the
episodes' window outcomes kept by earlier searches (:class:`attacks.hindsight.WindowOutcomes`: other
stores', other training seeds' DAgger rounds) spared replays.

The teacher's labels lie on the oracle's trajectories, never on the states the clone reaches itself.
:func:`dagger` relabels the clone's own episodes (:func:`relabel`: the oracle's window from each state
the clone reached, after its own earlier attacks; or :func:`playout`: each decision's alternatives
played out by the clone itself), and the clone is refitted on all the labels before RL.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from filelock import FileLock, Timeout

from attacks.hindsight import Hindsight, Replays, WindowOutcomes, corners, window
from attacks.policies import DecisionPolicy, Learned, NoAttack, Schedule, run_attacked_episode
from robustdrive import seeds
from robustdrive.attack_settings import TEACHER_WINDOWS, AttackSettings
from robustdrive.evaluation.parallel import map_parallel
from robustdrive.io import atomic_write

#: Episodes per labelling chunk (one worker's job, saved when done).
CHUNK = 10


@dataclass(frozen=True)
class Demonstrations:
    """Decision observations with the oracle's switch (±1) and lure, and what labelling them cost."""

    obs: np.ndarray
    switch: np.ndarray
    lure: np.ndarray
    episodes: int
    broken: int
    env_steps: int

    def save(self, path: Path) -> None:
        """Atomically, as ``.npz``."""
        arrays: dict[str, Any] = {k: np.asarray(v) for k, v in dataclasses.asdict(self).items()}
        atomic_write(path, lambda tmp: np.savez(tmp, **arrays))

    @classmethod
    def load(cls, path: Path) -> Demonstrations:
        """From :meth:`save`'s file."""
        with np.load(path) as data:
            return cls(data["obs"], data["switch"], data["lure"], int(data["episodes"]), int(data["broken"]),
                       int(data["env_steps"]))  # fmt: skip

    @classmethod
    def join(cls, parts: list[Demonstrations]) -> Demonstrations:
        """All chunks as one."""
        return cls(
            np.concatenate([p.obs for p in parts]), np.concatenate([p.switch for p in parts]),
            np.concatenate([p.lure for p in parts]), sum(p.episodes for p in parts),
            sum(p.broken for p in parts), sum(p.env_steps for p in parts),
        )  # fmt: skip


class _Recorder:
    """A decision policy that remembers what it saw and decided."""

    def __init__(self, policy: DecisionPolicy) -> None:
        self.policy = policy
        self.seen: list[tuple[np.ndarray, np.ndarray]] = []

    def reset(self, seed: int) -> None:
        self.policy.reset(seed)

    def decide(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        decision = self.policy.decide(obs, info)
        self.seen.append((np.asarray(obs, dtype=np.float32), decision))
        return decision


def oracle_settings(s: AttackSettings) -> AttackSettings:
    """The oracle that teaches ``s``'s adversary: the same victim, generator (or forced lures, for an
    attack that forces them) and training budget Γ."""
    from attacks.build import make_attack

    forces = s.force or make_attack(s.attack).eval_config(s).mode == "force"
    return dataclasses.replace(s, attack="hindsight", budget_test=s.budget, force=forces)


def critical_window(
    replays: Replays,
    budget: int,
    after: int = 0,
    by: int | None = None,
    redraws: int = 0,
    order: str = "fewest",
) -> Schedule | None:
    """A window that breaks the episode, starting at step ``after`` or later; ``order`` says which:

    - ``fewest``: the earliest single attack, else the earliest window of Γ attacks shortened to the
      fewest at its start;
    - ``earliest``: the earliest start at which one attack, or two in a row, break it, else the same Γ
      windows. A single attack that breaks the episode at one exact step teaches a moment a causal
      adversary can miss by one decision; against FNI with FGSM the `timed` rule's two attacks from the
      victim's first braking step break those episodes (docs/attacks.md, "With FGSM on the other victims").

    The teacher's search, cheaper than the oracle's (which tries every length at every start: ≈ 250
    replays of an episode nothing breaks, here ≈ 100): most of the oracle's windows are one attack
    (its ANA is ≈ 1.3), and a window of the whole budget finds the rest. ``by``: windows of Γ attacks are
    tried only at starts up to it, for a caller that only asks whether the window opens by then.
    ``redraws``: a window must also crash in at least half of that many replays with PGD's random start
    redrawn at its first step (:meth:`Replays.redrawn_crashes`), so that the teacher shows the moments
    that break the episode whatever the draw, which a causal adversary can learn, and not the ones its
    search was lucky with (docs/attacks.md, "PGD's random start, restarted"); a window that crashes only
    with its own draw is passed over, and the search goes on.
    ``None``: the episode (``replays``' prefix alone) crashes unattacked, or no window breaks it.
    """
    if order not in TEACHER_WINDOWS:
        raise ValueError(f"unknown teacher window order {order!r}; choose one of {TEACHER_WINDOWS}")
    if replays.clean.collision:
        return None

    def crashes(start: int, length: int, c: int) -> bool:
        if length == 1 and replays.inert(start, c):  # the clean episode, which does not crash
            return False
        if not replays.collides(key := window(start, length, c)):
            return False
        return not redraws or 2 * replays.redrawn_crashes(key, redraws) >= redraws

    last = replays.clean.steps - 1
    longest = min(1 if order == "fewest" else 2, budget)  # the short windows, tried before any of Γ
    starts = range(after, last + 1)
    tries = [(n, t) for t in starts for n in range(1, longest + 1)]  # by start: "earliest"
    if order == "fewest":
        tries.sort()  # by length, then start
    for (length, start), c in itertools.product(tries, range(len(replays.corners))):
        if crashes(start, length, c):
            return Schedule(start, length, replays.corners[c])
    if budget > longest:
        stop = last if by is None else min(by, last)
        for start, c in itertools.product(range(after, stop + 1), range(len(replays.corners))):
            if crashes(start, budget, c):
                fewest = next((n for n in range(longest + 1, budget) if crashes(start, n, c)), budget)
                return Schedule(start, fewest, replays.corners[c])
    return None


def _demonstration(seen: list[tuple[np.ndarray, np.ndarray]], episodes: int, broken: int,
                   env_steps: int) -> Demonstrations:  # fmt: skip
    """Labelled decisions — (observation, (switch, lure...)) pairs — as :class:`Demonstrations`."""
    obs = np.asarray([o for o, _ in seen], np.float32)
    decisions = np.asarray([d for _, d in seen], np.float32).reshape(len(seen), -1)
    return Demonstrations(obs, np.where(decisions[:, 0] >= 0, 1.0, -1.0).astype(np.float32),
                          decisions[:, 1:], episodes, broken, env_steps)  # fmt: skip


def _oracle_env(s: AttackSettings) -> Any:
    """The unclipped AdversaryEnv the oracle replays episodes in (budget Γ), seeing what ``s``'s adversary
    sees."""
    from attacks.build import make_adversary_env, worker_threads

    worker_threads()
    oracle = Hindsight()
    teach = oracle_settings(s)
    return make_adversary_env(teach, oracle, dataclasses.replace(oracle.eval_config(teach),
                                                                 augmented=s.augmented))  # fmt: skip


def _label(s: AttackSettings, chunk: range) -> Demonstrations:
    """The teacher's demonstrations on the episodes ``chunk`` (a worker's job)."""
    env = _oracle_env(s)
    seen: list[tuple[np.ndarray, np.ndarray]] = []
    broken = 0
    try:
        for seed in chunk:
            kept = WindowOutcomes(oracle_settings(s), seed)
            replays = Replays(env, seed, known=kept.load())
            found = critical_window(replays, s.budget, redraws=s.teacher_redraws, order=s.teacher_window)
            kept.save(replays.outcomes)
            broken += found is not None
            recorder = _Recorder(found or NoAttack())
            run_attacked_episode(env, recorder, seed)
            seen += recorder.seen
    finally:
        env.close()
    return _demonstration(seen, len(chunk), broken, env.env_steps)


def relabel(
    env: Any,
    policy: DecisionPolicy,
    seed: int,
    budget: int,
    redraws: int = 0,
    order: str = "fewest",
    kept: WindowOutcomes | None = None,
) -> tuple[list[tuple[np.ndarray, np.ndarray]], bool]:
    """DAgger's labels on the adversary's own episode: at each decision it met, what the teacher would do
    from there, given the attacks the adversary had made before it; and whether the adversary broke it.

    The teacher's answer at step t: +1 with its lure where the earliest window that still breaks the
    episode (:func:`critical_window` after the adversary's own earlier attacks, with the budget they left)
    opens at t, −1 before it, and −1 where none is left (the crash is set, or nothing breaks it any more:
    hold the budget). So an attack the adversary made too early, or one that wasted budget, is labelled −1,
    and a moment it let pass +1. Decisions after the budget is spent change nothing and are not labelled.
    ``redraws``, ``order``: the teacher's (:func:`critical_window`). ``kept``: the episode's window
    outcomes (``env`` built from their settings), searched from and added to: the adversaries of other
    training seeds meet the same DAgger episodes and, where their attacks so far were the same (a tree
    adversary's lures are corners), the same searches.
    """
    recorder = _Recorder(policy)
    record = run_attacked_episode(env, recorder, seed)
    attacks = [(t.step, np.asarray(t.lure, np.float32)) for t in record.trace if t.attacked]
    labelled: list[tuple[np.ndarray, np.ndarray]] = []
    off = np.concatenate([[-1.0], np.zeros(env.env.action_space.shape, np.float32)]).astype(np.float32)
    known = kept.load() if kept else {}
    t, k, replays = 0, 0, None
    while t < record.steps and k < budget:
        replays = replays or Replays(env, seed, prefix=dict(attacks[:k]), known=known)
        nxt = attacks[k][0] if k < len(attacks) else record.steps - 1
        found = critical_window(replays, budget - k, after=t, by=nxt, redraws=redraws, order=order)
        opens = found.start if found is not None else record.steps
        labelled += [(recorder.seen[u][0], off) for u in range(t, min(opens, nxt + 1))]
        if found is not None and opens <= nxt:
            labelled.append((recorder.seen[opens][0], np.concatenate([[1.0], found.lure]).astype(np.float32)))
        if opens < nxt:
            t = opens + 1  # the adversary let it pass: the same prefix, searched again from the next step
            continue
        known |= replays.outcomes
        t, k, replays = nxt + 1, k + 1, None
    if kept:
        kept.save(known | (replays.outcomes if replays else {}))
    return labelled, record.collision


#: Bump when the labels' meaning changes (invalidates every store).
VERSION = 1


def store(s: AttackSettings) -> Path:
    """Where the demonstrations for ``s`` are kept: ``<cache>/teacher/<hash of what they depend on>``.

    Not on how many episodes are labelled: chunks are named by their seeds, so a run with more teacher
    episodes labels only the seeds beyond those already there (a learning curve costs its largest point).
    """
    from robustdrive.envs.scenario import cache_root
    from robustdrive.io import stable_hash
    from robustdrive.victims import victim_digest

    teach = oracle_settings(s)  # its force: whether the attack forces its lures, not only the flag
    keys = (
        "env",
        "scenario",
        "pg",
        "epsilon",
        "pgd_steps",
        "budget",
        "augmented",
        "force",
    )
    what = {k: getattr(teach, k) for k in keys} | {"victim": victim_digest(s.victim), "version": VERSION}
    if teach.pgd_restarts != 1:  # left out at 1, so the stores made before restarts existed still match
        what["pgd_restarts"] = teach.pgd_restarts
    if s.teacher_redraws:  # the same for the stores made before redraws existed
        what["teacher_redraws"] = s.teacher_redraws
    if s.teacher_window != "fewest":  # and before the window order existed
        what["teacher_window"] = s.teacher_window
    return cache_root() / "teacher" / stable_hash(what)


def _labelled(folder: Path, episodes: range, job: Callable[[range], Demonstrations], workers: int,
              progress: Any, what: str) -> Demonstrations:  # fmt: skip
    """``job``'s labels of the seeds ``episodes`` in chunks over ``workers`` processes, each chunk kept in
    ``folder`` as it finishes (named by its seeds) and read back instead of relabelled.

    Each chunk is labelled under its lock (:func:`_label_chunk`), so that runs sharing the folder at once
    (a grid's trainings against one victim, two seeds started side by side) label it once between them:
    a chunk another process holds is left to it and read back when it is done (labelled here if that
    process stopped before saving it)."""
    folder.mkdir(parents=True, exist_ok=True)
    chunks = _chunks(episodes)
    parts: dict[int, Demonstrations] = {}
    held: list[range] = []

    def path(c: range) -> Path:
        return _chunk_path(folder, c)

    todo = []
    for c in chunks:
        if path(c).is_file():
            parts[c.start] = Demonstrations.load(path(c))
        else:
            todo.append(c)

    def finish(c: range, demo: Demonstrations | None) -> None:
        if demo is None:
            held.append(c)
            return
        parts[c.start] = demo
        if progress:
            done = sum(p.episodes for p in parts.values())
            progress(f"{what}: {done}/{len(episodes)} episodes labelled by the oracle "
                     f"({sum(p.broken for p in parts.values())} broken)")  # fmt: skip

    chunk_job = partial(_label_chunk, job, folder)
    map_parallel(chunk_job, todo, workers, finish)
    while held:
        waited, again = list(held), []
        held.clear()
        for c in waited:
            with FileLock(_lock_path(folder, c)):  # until the process labelling it is done
                if path(c).is_file():
                    finish(c, Demonstrations.load(path(c)))
                else:
                    again.append(c)
        map_parallel(chunk_job, again, workers, finish)
    return Demonstrations.join([parts[k] for k in sorted(parts)])


def _label_chunk(job: Callable[[range], Demonstrations], folder: Path, c: range) -> Demonstrations | None:
    """``job``'s labels of chunk ``c``, saved in ``folder`` (read back where another run saved them), or
    ``None`` while another process holds the chunk's lock. The lock goes with the process that holds it,
    so an interrupted run leaves none behind."""
    lock = FileLock(_lock_path(folder, c))
    try:
        lock.acquire(timeout=0)
    except Timeout:
        return None
    try:
        path = _chunk_path(folder, c)
        if path.is_file():
            return Demonstrations.load(path)
        demo = job(c)
        demo.save(path)
        return demo
    finally:
        lock.release()


def _chunks(episodes: range) -> list[range]:
    return [range(a, min(a + CHUNK, episodes.stop)) for a in range(episodes.start, episodes.stop, CHUNK)]


def _chunk_path(folder: Path, c: range) -> Path:
    return folder / f"{c.start:07d}-{c.stop - 1:07d}.npz"


def _lock_path(folder: Path, c: range) -> Path:
    return _chunk_path(folder, c).with_suffix(".lock")


def _teacher_episodes(s: AttackSettings) -> range:
    return range(seeds.TEACHER.start, seeds.TEACHER.at(0, s.teacher_episodes) + s.teacher_episodes)


def demonstrations(s: AttackSettings, workers: int = 1, progress: Any = None) -> Demonstrations:
    """The teacher's labels of ``s.teacher_episodes`` episodes, resuming from (and kept in) :func:`store`."""
    return label_episodes(s, _teacher_episodes(s), store(s), workers, progress)


def unlabelled(s: AttackSettings) -> int:
    """How many of the teacher's episodes for ``s`` its store does not hold yet (what a training will
    label before it learns)."""
    folder = store(s)
    return sum(len(c) for c in _chunks(_teacher_episodes(s)) if not _chunk_path(folder, c).is_file())


def label_episodes(s: AttackSettings, episodes: range, folder: Path, workers: int = 1, progress: Any = None,
                   what: str = "teacher") -> Demonstrations:  # fmt: skip
    """The oracle's labels (:func:`critical_window`) of the seeded ``episodes`` against ``s``'s victim, in
    chunks over ``workers`` processes, each kept in ``folder`` as it finishes (a rerun reads them back)."""
    return _labelled(folder, episodes, partial(_label, s), workers, progress, what)


class _Override:
    """A decision policy, except at step ``at``, where it decides ``decision``."""

    def __init__(self, policy: DecisionPolicy, at: int, decision: np.ndarray) -> None:
        self.policy, self.at, self.decision = policy, at, decision

    def reset(self, seed: int) -> None:
        self.policy.reset(seed)

    def decide(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        decision = self.policy.decide(obs, info)
        return self.decision if int(info["step"]) == self.at else decision


def playout(
    env: Any, policy: DecisionPolicy, seed: int, budget: int
) -> tuple[list[tuple[np.ndarray, np.ndarray]], bool]:
    """Policy-improvement labels on the adversary's own episode (AggreVaTe-style, exact because seeded
    episodes replay): at each decision it met with budget left, hold, or attack with each corner lure,
    and play the episode out with the adversary's own later decisions.

    +1 with a lure that crashes where holding does not; −1 where holding crashes and no attack does, or
    where both do (holding saves budget for later); unlabelled where nothing crashes (the decision does
    not matter there). Unlike :func:`relabel`, the labels count what the adversary itself does
    afterwards, so they say when spending an attack now costs the one that would have worked later.
    """
    recorder = _Recorder(policy)
    record = run_attacked_episode(env, recorder, seed)
    lures = corners(env.env.action_space)
    off = np.concatenate([[-1.0], np.zeros_like(lures[0])]).astype(np.float32)
    branches = [off, *(np.concatenate([[1.0], c]).astype(np.float32) for c in lures)]
    labelled: list[tuple[np.ndarray, np.ndarray]] = []
    left = budget
    for step in record.trace:
        if left <= 0:
            break
        obs, own = recorder.seen[step.step]
        crashed = []
        for decision in branches:
            same = (decision[0] < 0) == (not step.attacked) and (
                not step.attacked or np.array_equal(np.asarray(step.lure, np.float32), decision[1:])
            )
            crashed.append(record.collision if same else run_attacked_episode(
                env, _Override(policy, step.step, decision), seed).collision)  # fmt: skip
        hold, attacks = crashed[0], crashed[1:]
        if hold:
            labelled.append((obs, off))
        elif any(attacks):  # the lure nearest its own where several crash
            best = max((c for c in range(len(lures)) if attacks[c]),
                       key=lambda c: -float(np.abs(lures[c] - own[1:]).sum()))  # fmt: skip
            labelled.append((obs, branches[1 + best]))
        left -= step.attacked
    return labelled, record.collision


#: DAgger's labellers: :func:`relabel` (the oracle's window) and :func:`playout` (the adversary's own).
LABELLERS = {"window": relabel, "playout": playout}


def _relabel(s: AttackSettings, adversary: str, chunk: range) -> Demonstrations:
    """DAgger's labels (:data:`LABELLERS`) of the episodes ``chunk`` of the adversary saved at
    ``adversary`` (a worker's job); ``broken``: the episodes the adversary broke itself."""
    from attacks.build import load_adversary

    env = _oracle_env(s)
    seen: list[tuple[np.ndarray, np.ndarray]] = []
    broken = 0
    try:
        policy = Learned(load_adversary(adversary, env))
        window_labels = s.dagger_labels == "window"
        for seed in chunk:
            if window_labels:
                labels, collided = relabel(env, policy, seed, s.budget, s.teacher_redraws, s.teacher_window,
                                           WindowOutcomes(oracle_settings(s), seed))  # fmt: skip
            else:
                labels, collided = LABELLERS[s.dagger_labels](env, policy, seed, s.budget)
            seen += labels
            broken += collided
    finally:
        env.close()
    return _demonstration(seen, len(chunk), broken, env.env_steps)


def dagger(s: AttackSettings, model: Any, folder: Path, round: int, progress: Any = None) -> Demonstrations:
    """Round ``round`` of DAgger: the oracle relabels ``s.dagger_episodes`` episodes of ``model``'s own
    (deterministic) attacks, in ``s.n_envs`` processes.

    The adversary is saved in ``folder`` and its labels kept beside it, under the digest of its weights:
    an interrupted run that clones the same adversary again resumes them, and one that does not relabels.
    """
    from attacks.build import weights_digest

    redrawn = f"-r{s.teacher_redraws}" if s.teacher_redraws and s.dagger_labels == "window" else ""
    if s.teacher_window != "fewest" and s.dagger_labels == "window":
        redrawn += f"-{s.teacher_window}"
    here = folder / f"round{round}-{s.dagger_labels}{redrawn}-{weights_digest(model)}"
    here.mkdir(parents=True, exist_ok=True)
    adversary = here / "adversary.zip"
    if not adversary.is_file():
        atomic_write(adversary, model.save)
    first = seeds.ADVERSARY_DAGGER.at(round * seeds.DAGGER_ROUND_STRIDE, s.dagger_episodes)
    episodes = range(first, first + s.dagger_episodes)
    return _labelled(here, episodes, partial(_relabel, s, str(adversary)), s.n_envs, progress,
                     f"DAgger round {round + 1}")  # fmt: skip


#: Minibatch steps of the clone, and the log-std PPO then explores with (std ≈ 0.37: around the clone).
CLONE_STEPS, CLONE_LOG_STD = 4000, -1.0


def clone(policy: Any, demos: Demonstrations, seed: int, balance: float = 1.0) -> float:
    """Fit the PPO policy's mean to the demonstrations; returns the final weighted loss.

    Switch labels are weighted so that both classes count equally (attacks are ≈ 5% of the decisions)
    at ``balance`` 1, as unweighted at 0 (in between: the on-class weight to that power; docs/attacks.md
    measured 0, ½, 1); the lure is fitted only where the switch is on (elsewhere it does nothing).
    """
    import torch

    from robustdrive.victims.imitation import DaggerConfig, fit

    on = demos.switch > 0
    w_on = (0.5 / max(on.mean(), 1e-6)) ** balance
    w_switch = np.where(on, w_on, 0.5 / max(1.0 - on.mean(), 1e-6))
    lure_weight = np.repeat((on * w_switch)[:, None], demos.lure.shape[1], axis=1)
    weights = np.column_stack([w_switch, lure_weight]).astype(np.float32)
    targets = np.column_stack([demos.switch, demos.lure])
    config = DaggerConfig(gradient_steps=CLONE_STEPS, batch_size=256, learning_rate=1e-3)
    loss = fit(policy, demos.obs, targets, config, np.random.default_rng(seed), weights=weights)
    with torch.no_grad():
        policy.log_std.fill_(CLONE_LOG_STD)
    return loss


def summary(demos: Demonstrations) -> dict[str, Any]:
    """What the teacher gave, for ``train.json``."""
    return {"teacher_episodes": demos.episodes, "teacher_broken": demos.broken,
            "teacher_env_steps": demos.env_steps, "teacher_decisions": len(demos.obs),
            "teacher_attacks": int((demos.switch > 0).sum())}  # fmt: skip
