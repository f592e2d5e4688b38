"""The worker pool: an interrupt stops the workers in flight, so none runs on after the run has gone."""

from __future__ import annotations

import os
import time
from functools import partial
from pathlib import Path

import pytest

from robustdrive.evaluation.parallel import map_parallel


def _slow(folder: Path, item: int) -> int:
    (folder / f"{os.getpid()}.pid").write_text("")
    if item:
        time.sleep(60)
    return item


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"  # a zombie has exited


def test_an_interrupt_stops_the_workers_in_flight(tmp_path: Path) -> None:
    def interrupt(item: int, result: int) -> None:
        raise KeyboardInterrupt

    start = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        map_parallel(partial(_slow, tmp_path), [0, 1, 2], 2, interrupt)
    assert time.perf_counter() - start < 30  # not the 60 s the items in flight would take
    pids = [int(p.stem) for p in tmp_path.glob("*.pid")]
    assert pids
    deadline = time.time() + 5
    while any(_alive(p) for p in pids) and time.time() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in pids)


def _square(item: int) -> int:
    return item * item


@pytest.mark.parametrize("workers", [1, 2])
def test_follow_ups_run_before_the_items_still_queued(workers: int) -> None:
    """What ``on_result`` returns (work that needed the item's result) runs before the items still queued."""
    order: list[int] = []

    def then(item: int, result: int) -> list[int]:
        assert result == item * item
        order.append(item)
        return [item + 10] if item < 10 else []

    map_parallel(_square, [1, 2, 3, 4], workers, then)
    assert sorted(order) == [1, 2, 3, 4, 11, 12, 13, 14]  # in a pool, in the order the workers finish
    if workers == 1:
        assert order == [1, 11, 2, 12, 3, 13, 4, 14]
