"""Seeded episodes are a contract: the env replays the recorded fixture bit for bit.

``data/seeded_episodes.npz`` was recorded with the env of commit ee9456c (before the throughput work of
issue 15) by ``episode_fixture.py``: 21 episodes of 6 runs (the paper, extended and extended2
observations; the default, yield and flow2 presets; a long episode that drives off the end of the
route; unseeded resets after a seeded one), with random, full-throttle, brake-then-go and privileged
gap-accepting actions; SUMO-reported and footprint collisions. Every documented figure of the project
rests on seeded episodes, so a change that fails this test changes them.
"""

from __future__ import annotations

from typing import Any

import episode_fixture  # tests/envs/episode_fixture.py (pytest puts this folder on sys.path)
import numpy as np
import pytest

META, ARRAYS = episode_fixture.load()
RUNS = sorted({m["run"] for m in META})


def test_the_fixture_covers_what_it_claims() -> None:
    sources = {m["infos"][-1]["collision_source"] for m in META}
    assert {"sumo", "footprint", None} <= sources
    assert any(m["seed"] is None for m in META)
    assert any(m["terminated"][-1] and not m["infos"][-1]["collision"] for m in META)  # drove off the end
    assert any(m["infos"][-1]["success"] for m in META)


@pytest.mark.parametrize("run", RUNS)
def test_env_replays_the_recorded_episodes_exactly(run: int, make_env: Any) -> None:
    episodes = [m for m in META if m["run"] == run]
    env = make_env(**episodes[0]["config"])
    for m in episodes:
        key = m["key"]
        got = episode_fixture.play(env, m["seed"], lambda _o, _t: None, actions=ARRAYS[f"{key}_actions"])
        np.testing.assert_array_equal(np.stack(got["obs"]), ARRAYS[f"{key}_obs"], err_msg=key)
        assert got["rewards"] == m["rewards"], key
        assert got["terminated"] == m["terminated"], key
        assert got["truncated"] == m["truncated"], key
        assert got["infos"] == m["infos"], key
        assert got["lanes_digest"] == m["lanes_digest"], key
        assert got["positions_digest"] == m["positions_digest"], key
