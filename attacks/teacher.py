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
The trained adversary's ``train.json`` counts the env steps the labels took.
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from attacks.hindsight import Hindsight, Replays, window
from attacks.policies import DecisionPolicy, NoAttack, Schedule, run_attacked_episode
from robustdrive import seeds
from robustdrive.attack_settings import AttackSettings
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


def critical_window(env: Any, seed: int, budget: int) -> Schedule | None:
    """A window that breaks the episode: the earliest single attack, else the earliest window of Γ
    attacks shortened to the fewest at its start.

    The teacher's search, cheaper than the oracle's (which tries every length at every start: ≈ 250
    replays of an episode nothing breaks, here ≈ 100): most of the oracle's windows are one attack
    (its ANA is ≈ 1.3), and a window of the whole budget finds the rest.
    ``None``: the episode crashes unattacked, or no window breaks it.
    """
    replays = Replays(env, seed)
    if replays.clean.collision:
        return None

    def crashes(start: int, length: int, c: int) -> bool:
        return replays.run(window(start, length, c)).collision

    for length in dict.fromkeys((1, budget)):
        for start, c in itertools.product(range(replays.clean.steps), range(len(replays.corners))):
            if crashes(start, length, c):
                fewest = next((n for n in range(2, length) if crashes(start, n, c)), length)
                return Schedule(start, fewest, replays.corners[c])
    return None


def _label(s: AttackSettings, chunk: range) -> Demonstrations:
    """The teacher's demonstrations on the episodes ``chunk`` (a worker's job)."""
    from attacks.build import make_adversary_env, worker_threads

    worker_threads()
    oracle = Hindsight()
    teach = oracle_settings(s)
    config = dataclasses.replace(oracle.eval_config(teach), augmented=s.augmented)
    env = make_adversary_env(teach, oracle, config)
    obs, switch, lure, broken = [], [], [], 0
    try:
        for seed in chunk:
            window = critical_window(env, seed, s.budget)
            broken += window is not None
            recorder = _Recorder(window or NoAttack())
            run_attacked_episode(env, recorder, seed)
            for o, decision in recorder.seen:
                obs.append(o)
                switch.append(1.0 if decision[0] >= 0 else -1.0)
                lure.append(decision[1:])
    finally:
        env.close()
    return Demonstrations(np.asarray(obs, np.float32), np.asarray(switch, np.float32),
                          np.asarray(lure, np.float32).reshape(len(obs), -1), len(chunk), broken,
                          env.env_steps)  # fmt: skip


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
    return cache_root() / "teacher" / stable_hash(what)


def demonstrations(s: AttackSettings, workers: int = 1, progress: Any = None) -> Demonstrations:
    """The teacher's labels of ``s.teacher_episodes`` episodes, resuming from (and kept in) :func:`store`."""
    folder = store(s)
    folder.mkdir(parents=True, exist_ok=True)
    first = seeds.TEACHER.start
    stop = first + s.teacher_episodes
    chunks = [range(a, min(a + CHUNK, stop)) for a in range(first, stop, CHUNK)]
    parts: dict[int, Demonstrations] = {}

    def path(c: range) -> Path:
        return folder / f"{c.start:07d}-{c.stop - 1:07d}.npz"

    todo = []
    for c in chunks:
        if path(c).is_file():
            parts[c.start] = Demonstrations.load(path(c))
        else:
            todo.append(c)

    def finish(c: range, demo: Demonstrations) -> None:
        demo.save(path(c))
        parts[c.start] = demo
        if progress:
            done = sum(p.episodes for p in parts.values())
            progress(f"teacher: {done}/{s.teacher_episodes} episodes labelled by the oracle "
                     f"({sum(p.broken for p in parts.values())} broken)")  # fmt: skip

    map_parallel(partial(_label, s), todo, workers, finish)
    return Demonstrations.join([parts[k] for k in sorted(parts)])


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
