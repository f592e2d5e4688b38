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

from robustdrive.envs import LeftTurnEnv
from robustdrive.envs.scenario import EGO_ID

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
    # The state before every collision SUMO reported was read as it happened (LeftTurnEnv._danger).
    assert env.replays == 0


# ------------------------------------------------------------------ why the fast path is exact
@pytest.mark.parametrize("run", [0, 3, 5])  # SUMO collisions (default, yield), driving off the route's end
def test_replaying_to_the_step_before_the_end_is_exact_too(run: int, make_env: Any, monkeypatch: Any) -> None:
    """With _danger always wrong, every early end is observed by replaying the episode: same episodes."""
    monkeypatch.setattr(LeftTurnEnv, "_danger", lambda *_args: False)
    episodes = [m for m in META if m["run"] == run]
    env = make_env(**episodes[0]["config"])
    for m in episodes:
        got = episode_fixture.play(env, m["seed"], lambda _o, _t: None, actions=ARRAYS[f"{m['key']}_actions"])
        np.testing.assert_array_equal(np.stack(got["obs"]), ARRAYS[f"{m['key']}_obs"], err_msg=m["key"])
        assert (got["rewards"], got["infos"]) == (m["rewards"], m["infos"]), m["key"]
        assert got["positions_digest"] == m["positions_digest"], m["key"]
    # Each episode that ended on a SUMO-reported collision or by driving off its route was replayed once.
    ended_early = [m["infos"][-1]["collision_source"] == "sumo" or m["terminated"][-1] for m in episodes]
    footprint = [m["infos"][-1]["collision_source"] == "footprint" for m in episodes]
    assert env.replays == sum(e and not f for e, f in zip(ended_early, footprint, strict=True)) > 0


def _check_candidates(env: LeftTurnEnv) -> int:
    """Every vehicle near enough to matter in the next sub-step is one the env reads; how many there are."""
    sim = env._sim
    ex, ey = sim.vehicle.getPosition(EGO_ID)
    near = 0
    for vid in sim.vehicle.getIDList():
        if vid == EGO_ID:
            continue
        x, y = sim.vehicle.getPosition(vid)
        if (x - ex) ** 2 + (y - ey) ** 2 <= env._reaches(sim.vehicle.getTypeID(vid)).near2:
            assert vid in env._cands, (vid, sim.simulation.getTime())
            near += 1
    return near


#: Decisions long enough that vehicles beyond sensor range could come near (all are read then).
LONG_DECISIONS = {"decision_period": 8.0, "max_steps": 4}
YIELD = {"observation": "extended2", "scenario": "yield"}


@pytest.mark.parametrize("config", [{"observation": "extended2"}, YIELD, LONG_DECISIONS])
def test_every_vehicle_that_can_reach_the_ego_is_read_after_every_sub_step(
    config: dict[str, Any], make_env: Any
) -> None:
    """The candidates of a decision (LeftTurnEnv._candidates) contain, at every sub-step, each vehicle
    within reach of a footprint overlap or a SUMO collision, also with SUMO stepped outside the env and
    with decisions long enough that vehicles beyond sensor range could come near."""
    from robustdrive.envs.drivers import GapAcceptingDriver

    env = make_env(**config)
    real_step = env._sim.step
    inside = [False]
    checked = [0, 0]

    def step() -> None:
        if inside[0]:
            checked[0] += 1
            checked[1] += _check_candidates(env)
        real_step()

    env._sim.step = step  # type: ignore[method-assign]
    real_simulate = env._simulate

    def simulate(accel: float) -> str | None:
        inside[0] = True
        try:
            return real_simulate(accel)
        finally:
            inside[0] = False

    env._simulate = simulate  # type: ignore[method-assign]
    env.reset(seed=0)
    gap = GapAcceptingDriver.for_env(env) if config.get("observation") else None
    rng = np.random.default_rng(7)
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        done, t = False, 0
        while not done:
            if seed % 3 == 0 and gap is not None:
                action = gap.act(obs)
            elif seed % 3 == 1:
                action = np.ones(1, np.float32)
            else:
                action = rng.uniform(-1.0, 1.0, size=1).astype(np.float32)
            if t == 3:
                real_step()  # SUMO stepped between two decisions, outside the env
            obs, _, terminated, truncated, _ = env.step(action)
            done, t = terminated or truncated, t + 1
            if not done:
                _check_candidates(env)
    assert checked[0] > 100 and checked[1] > 50, checked
