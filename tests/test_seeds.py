"""The seed table: disjoint ranges, and benchmarks that stay inside the evaluation range."""

from __future__ import annotations

import itertools

import pytest

from robustdrive import seeds
from robustdrive.experiments import Experiment
from robustdrive.experiments.grid import expand


def test_no_two_ranges_share_a_seed() -> None:
    for a, b in itertools.combinations(seeds.TABLE, 2):
        assert not a.overlaps(b), f"{a.name} {a.start}..{a.stop} meets {b.name} {b.start}..{b.stop}"
    assert len({r.name for r in seeds.TABLE}) == len(seeds.TABLE)


def _grid(replicates: int, episodes: int, eval_seed: int = 0) -> Experiment:
    return Experiment.from_dict({
        "name": "seeds",
        "base": {"episodes": episodes, "eval_seed": eval_seed},
        "axes": {"method": [{"name": "none", "attack": "none"}, {"name": "timed", "attack": "timed"}]},
        "seeds": replicates,
    })  # fmt: skip


@pytest.mark.parametrize("replicates", range(1, seeds.MAX_REPLICATES + 1))
def test_every_replicate_count_the_cli_accepts_evaluates_on_evaluation_seeds_only(replicates: int) -> None:
    episodes = seeds.REPLICATE_STRIDE  # the most a cell may ask for
    used: list[range] = []
    for cell in expand(_grid(replicates, episodes)):
        first = cell.settings["eval_seed"]
        block = range(first, first + cell.settings["episodes"])
        assert seeds.EVALUATION.start <= block.start and block.stop <= seeds.EVALUATION.stop
        used.append(block)
    # Replicates never share a seed; the methods of one replicate share all of theirs (paired comparisons).
    firsts = sorted({b.start for b in used})
    assert len(firsts) == replicates
    assert all(b - a >= episodes for a, b in itertools.pairwise(firsts))


def test_more_replicates_or_episodes_than_fit_are_refused() -> None:
    with pytest.raises(ValueError, match=f"1..{seeds.MAX_REPLICATES}"):
        _grid(seeds.MAX_REPLICATES + 1, 10)
    with pytest.raises(ValueError, match="next replicate"):
        expand(_grid(2, seeds.REPLICATE_STRIDE, eval_seed=1))
    with pytest.raises(ValueError, match=r"1\.\.10"):
        expand(_grid(1, 10), seeds=seeds.MAX_REPLICATES + 1)


def test_a_block_that_would_leave_its_range_is_refused() -> None:
    assert seeds.DETECTOR_FIT.at(0, 200) == 2_000_000
    with pytest.raises(ValueError, match="detector-fit"):
        seeds.DETECTOR_FIT.at(0, seeds.DETECTOR_FIT.size + 1)
    with pytest.raises(ValueError, match="adversary-training"):
        seeds.ADVERSARY_TRAINING.at(-1)
