"""Seeded evaluation of a victim checkpoint over several processes (one SUMO each)."""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from functools import partial
from multiprocessing import get_context
from typing import Any, TypeVar

from robustdrive.evaluation.rollout import EpisodeRecord, rollout

T = TypeVar("T")
R = TypeVar("R")


def _evaluate_chunk(
    victim_path: str,
    trust: bool,
    env_id: str,
    env_kwargs: dict[str, Any],
    defenses: tuple[str, ...],
    seeds: range,
) -> list[EpisodeRecord]:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import gymnasium as gym
    import torch

    import robustdrive  # noqa: F401  (registers the env ids in this worker)
    from robustdrive.victims import check_spaces, load_victim

    torch.set_num_threads(1)
    victim = load_victim(victim_path, trust=trust)
    env = gym.make(env_id, **env_kwargs)
    try:
        check_spaces(victim, env, victim_path)
        if defenses:
            from robustdrive import defense

            return rollout(env, defense.build(victim, defenses, env.unwrapped), len(seeds), seed=seeds.start)
        return rollout(env, victim, len(seeds), seed=seeds.start)
    finally:
        env.close()


def map_parallel(
    fn: Callable[[T], R],
    items: Sequence[T],
    workers: int,
    on_result: Callable[[T, R], Iterable[T] | None],
) -> None:
    """``fn`` on every item: here for one worker, else in a forkserver pool (one SUMO a process).

    ``fn`` must be picklable (a module-level function, or a ``functools.partial`` of one);
    ``on_result(item, result)`` runs in this process as each item finishes, so results are saved as
    they come and an interrupted run loses only the items in flight. It may return follow-up items (work
    that needed this one's result, e.g. the cells of a trained adversary): they run next, before the
    items still queued. At most ``workers`` items are in flight.
    """
    queue = deque(items)

    def follow(item: T, result: R) -> None:
        queue.extendleft(reversed(list(on_result(item, result) or ())))

    while queue and (workers <= 1 or len(queue) == 1):  # one item at a time: no pool to start
        item = queue.popleft()
        follow(item, fn(item))
    if not queue:
        return
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("forkserver"))
    running: dict[Future[R], T] = {}
    try:
        while queue or running:
            while queue and len(running) < workers:
                item = queue.popleft()
                running[pool.submit(fn, item)] = item
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                follow(running.pop(fut), fut.result())
    except BaseException:
        # An interrupt waits neither for the queued items nor for those in flight (a rerun redoes them):
        # left running, the workers would go on after this process has gone.
        processes = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.terminate()
        raise
    pool.shutdown()


def evaluate_checkpoint(
    victim_path: str,
    env_id: str,
    episodes: int,
    seed: int = 0,
    workers: int = 1,
    env_kwargs: dict[str, Any] | None = None,
    trust: bool = False,
    on_chunk: Callable[[int], None] | None = None,
    defenses: tuple[str, ...] = (),
) -> list[EpisodeRecord]:
    """Episodes with seeds ``seed .. seed + episodes - 1``, split into contiguous chunks over workers
    (``defenses``: prepared runtime defenses in front of the victim, :mod:`robustdrive.defense`)."""
    workers = max(1, min(workers, episodes))
    size = episodes if workers == 1 else -(-episodes // (workers * 4))  # a few chunks a worker, for progress
    chunks = [range(s, min(s + size, seed + episodes)) for s in range(seed, seed + episodes, size)]
    out: dict[int, list[EpisodeRecord]] = {}

    def done(c: range, records: list[EpisodeRecord]) -> None:
        out[c.start] = records
        if on_chunk:
            on_chunk(len(records))

    fn = partial(_evaluate_chunk, victim_path, trust, env_id, dict(env_kwargs or {}), tuple(defenses))
    map_parallel(fn, chunks, workers, done)
    return [r for start in sorted(out) for r in out[start]]
