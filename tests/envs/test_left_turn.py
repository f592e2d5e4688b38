"""LeftTurnEnv on real SUMO: spaces, seeding, collisions, success, truncation, checkers and bad input."""

from __future__ import annotations

import itertools
import warnings
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import robustdrive
from robustdrive.envs import EgoInsertionError, LeftTurnEnv, SumoError, left_turn, observation
from robustdrive.envs.scenario import EGO_IN, EGO_ROUTE, JUNCTION

V_MAX = 15.0
RNG_ACTIONS = np.random.default_rng(12345).uniform(-1.0, 1.0, size=(30, 1)).astype(np.float32)


def scripted(actions: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """A policy that replays ``actions`` in order."""
    it = iter(actions)
    return lambda _obs: next(it)


def assert_same_episode(a: Any, b: Any) -> None:
    assert len(a.obs) == len(b.obs)
    np.testing.assert_array_equal(a.all_obs, b.all_obs)
    assert a.rewards == b.rewards
    assert a.terminated == b.terminated
    assert a.truncated == b.truncated
    for ia, ib in zip(a.infos, b.infos, strict=True):
        assert ia == ib


# ---------------------------------------------------------------------------------------------- spaces
@pytest.mark.parametrize(
    ("env_id", "kind", "dim"),
    [
        ("robustdrive/LeftTurn-v0", "paper", 26),
        ("robustdrive/LeftTurn-v1", "extended", 33),
        ("robustdrive/LeftTurn-v2", "extended2", 39),
    ],
)
def test_registered_ids_make_envs_with_documented_spaces(env_id: str, kind: str, dim: int) -> None:
    assert env_id in gym.registry
    env = gym.make(env_id)  # conftest silences gymnasium's "v0 is out of date" (v0/v1 are two observations)
    try:
        base = env.unwrapped
        assert isinstance(base, LeftTurnEnv)
        assert base.config.observation == kind
        space = env.observation_space
        assert isinstance(space, gym.spaces.Box)
        assert space.shape == (dim,)
        assert space.dtype == np.float32
        low, high = observation.bounds(kind, 3)
        np.testing.assert_array_equal(space.low, low)
        np.testing.assert_array_equal(space.high, high)
        assert len(observation.feature_names(kind, 3)) == dim
        act = env.action_space
        assert isinstance(act, gym.spaces.Box)
        assert act.shape == (1,)
        assert act.dtype == np.float32
        np.testing.assert_array_equal(act.low, [-1.0])
        np.testing.assert_array_equal(act.high, [1.0])
        obs, info = env.reset(seed=0)
        assert obs.shape == (dim,)
        assert obs.dtype == np.float32
        assert space.contains(obs)
        obs, _reward, terminated, truncated, info = env.step(np.array([0.5], dtype=np.float32))
        assert space.contains(obs)
        assert info["step"] == 1
        assert not terminated and not truncated
    finally:
        env.close()


def test_gym_make_passes_overrides_to_the_env() -> None:
    env = gym.make("robustdrive/LeftTurn-v0", max_steps=7, scenario="flow1")
    try:
        assert env.unwrapped.config.max_steps == 7
        assert env.unwrapped.scenario.arrival_probability == pytest.approx(0.3)
    finally:
        env.close()


def test_register_envs_is_idempotent() -> None:
    before = dict(gym.registry)
    robustdrive.envs.register_envs()
    assert dict(gym.registry).keys() == before.keys()


def test_observations_stay_within_bounds(always_go_episodes: dict, cautious_episodes: dict) -> None:
    low, high = observation.bounds("paper", 3)
    for ep in always_go_episodes.values():
        obs = ep.all_obs
        assert obs.dtype == np.float32
        assert obs.shape[1] == 26
        assert np.all(obs >= low) and np.all(obs <= high), f"seed {ep.seed}"
        assert np.all(np.isfinite(obs))
    low, high = observation.bounds("extended", 3)
    for ep in cautious_episodes.values():
        obs = ep.all_obs
        assert obs.shape[1] == 33
        assert np.all(obs >= low) and np.all(obs <= high), f"seed {ep.seed}"


def test_speed_feature_and_reward_follow_the_ego_speed(always_go_episodes: dict) -> None:
    ep = always_go_episodes[0]
    assert ep.reset_obs[0] == 0.0  # departs from rest
    assert ep.reset_info["speed"] == 0.0
    for obs, reward, info in zip(ep.obs, ep.rewards, ep.infos, strict=True):
        if info["collision"]:
            continue
        assert reward == pytest.approx(info["speed"] / V_MAX, abs=1e-12)
        assert obs[0] == pytest.approx(info["speed"] / V_MAX, abs=1e-6)
    # Full throttle: β = 7.6 m/s² for 1 s from rest, then the 15 m/s cap.
    assert ep.infos[0]["speed"] == pytest.approx(7.6, abs=1e-6)
    assert ep.infos[1]["speed"] == pytest.approx(15.0, abs=1e-6)


# ---------------------------------------------------------------------------------------- determinism
def test_same_seed_same_actions_is_bit_identical_within_one_env(env: LeftTurnEnv, play_episode) -> None:
    a = play_episode(env, 21, scripted(RNG_ACTIONS))  # seed 21 is new this session: builds its state
    b = play_episode(env, 21, scripted(RNG_ACTIONS))  # ... and this one loads it from the cache
    assert_same_episode(a, b)
    assert a.reset_info["sumo_seed"] == b.reset_info["sumo_seed"]


def test_same_seed_same_actions_is_bit_identical_across_env_instances(make_env, play_episode) -> None:
    first = make_env()
    a = play_episode(first, 22, scripted(RNG_ACTIONS))
    first.close()
    second = make_env()
    b = play_episode(second, 22, scripted(RNG_ACTIONS))
    assert_same_episode(a, b)


def test_fresh_env_replays_the_scanned_episode(env: LeftTurnEnv, always_go_episodes, play_episode) -> None:
    for seed in (3, 4):
        ref = always_go_episodes[seed]
        assert_same_episode(ref, play_episode(env, seed, lambda _o: np.ones(1, np.float32)))


def test_different_seeds_give_different_episodes(always_go_episodes: dict) -> None:
    eps = list(always_go_episodes.values())
    assert len({ep.reset_info["sumo_seed"] for ep in eps}) == len(eps)
    for a, b in itertools.pairwise(eps):
        assert not np.array_equal(a.reset_obs, b.reset_obs), (a.seed, b.seed)
    assert len({ep.all_obs.tobytes() for ep in eps}) == len(eps)


def test_episodes_do_not_depend_on_what_the_process_simulated_before(
    make_env, play_episode, tmp_path, monkeypatch
) -> None:
    """A seeded reset and the unseeded ones after it replay exactly from two fresh caches, the second
    built after other traffic ran in this process (SUMO counts random draws per process: states saved
    with their RNG, or traffic continued across episodes, made the same seed replay differently)."""

    def three_episodes() -> list:
        env = make_env()
        out = [play_episode(env, s, scripted(RNG_ACTIONS)) for s in (5, None, None)]
        env.close()
        return out

    monkeypatch.setenv("ROBUSTDRIVE_CACHE", str(tmp_path / "first"))
    first = three_episodes()
    other = make_env(observation="extended2")
    for seed in (40, 41, 42):
        play_episode(other, seed, lambda _o: 1.0)
    other.close()
    monkeypatch.setenv("ROBUSTDRIVE_CACHE", str(tmp_path / "second"))
    second = three_episodes()
    for a, b in zip(first, second, strict=True):
        assert_same_episode(a, b)
    assert len({ep.all_obs.tobytes() for ep in first}) == 3


def test_out_of_range_and_differently_shaped_actions_are_clipped_and_accepted(
    env: LeftTurnEnv, always_go_episodes, play_episode
) -> None:
    forms = itertools.cycle([3.0, [[7.0]], [1.0], np.float64(1e6), np.array([2.0], dtype=np.float32)])
    ep = play_episode(env, 2, lambda _o: next(forms))
    assert_same_episode(ep, always_go_episodes[2])


def test_reset_works_again_after_close(env: LeftTurnEnv) -> None:
    obs1, _ = env.reset(seed=1)
    env.close()
    obs2, _ = env.reset(seed=1)
    np.testing.assert_array_equal(obs1, obs2)


# ----------------------------------------------------------------------------------------- collisions
def test_full_throttle_collides_in_the_junction(always_go_episodes: dict) -> None:
    crashes = [ep for ep in always_go_episodes.values() if ep.collided]
    assert crashes, "full throttle never hit an oncoming car on the scanned seeds"
    for ep in crashes:
        info = ep.final
        assert ep.terminated[-1] is True
        assert ep.truncated[-1] is False
        assert not any(ep.terminated[:-1]) and not any(ep.truncated[:-1])
        assert len(ep.obs) < 30
        assert info["collision_source"] in ("sumo", "footprint")
        assert ep.roads[-1].startswith(f":{JUNCTION}_"), (ep.seed, ep.roads[-1])  # a junction-internal lane
        assert info["speed"] > 0
        assert ep.rewards[-1] == pytest.approx(-1.0 + info["speed"] / V_MAX, abs=1e-12)
        assert info["success"] is False and info["cleared"] is False
    # The env's own footprint test catches overlaps SUMO's junction check misses (SUMO-NOTES.md).
    assert {ep.final["collision_source"] for ep in crashes} == {"sumo", "footprint"}


def test_step_after_a_collision_needs_a_reset(env: LeftTurnEnv, always_go_episodes, play_episode) -> None:
    seed = next(s for s, ep in always_go_episodes.items() if ep.collided)
    ep = play_episode(env, seed, lambda _o: np.ones(1, np.float32))
    assert ep.collided
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.ones(1, np.float32))
    obs, _info = env.reset(seed=seed)  # and the env recovers
    np.testing.assert_array_equal(obs, ep.reset_obs)


def test_driving_into_a_stopped_car_on_the_lane_is_a_collision(env: LeftTurnEnv) -> None:
    env.reset(seed=1)
    sim = env.unwrapped._sim
    ego_lane = env.scenario.lanes - 1
    ahead = sim.vehicle.getLanePosition("ego") + 40.0
    car_type = env.scenario.background_types[0].id
    sim.vehicle.add(
        "obstacle", EGO_ROUTE, typeID=car_type, depart="now",
        departLane=str(ego_lane), departPos=f"{ahead:.2f}", departSpeed="0",
    )  # fmt: skip
    sim.vehicle.setSpeedMode("obstacle", 0)
    sim.vehicle.setSpeed("obstacle", 0.0)
    for step in range(1, 11):
        _obs, reward, terminated, truncated, info = env.step(np.ones(1, np.float32))
        if step == 1:
            assert "obstacle" in sim.vehicle.getIDList()
            assert sim.vehicle.getLaneID("obstacle") == f"{EGO_IN}_{ego_lane}"
        if terminated or truncated:
            break
    assert terminated and not truncated
    assert info["collision"] is True
    assert info["collision_source"] in ("footprint", "sumo")
    assert step <= 5  # 40 m at full throttle from rest takes about 3.5 s
    assert env.unwrapped._ego[env.unwrapped._tc.VAR_ROAD_ID] == EGO_IN  # on the lane, before the junction
    assert info["speed"] > 0
    assert reward == pytest.approx(-1.0 + info["speed"] / V_MAX, abs=1e-12)


# ------------------------------------------------------------------------------- success and truncation
def test_success_is_reported_on_the_final_truncated_step_only(always_go_episodes, cautious_episodes) -> None:
    winners = [ep for ep in [*always_go_episodes.values(), *cautious_episodes.values()] if ep.succeeded]
    assert len(winners) >= 5
    for ep in winners:
        assert len(ep.obs) == 30
        assert ep.truncated[-1] is True and ep.terminated[-1] is False
        assert [i["success"] for i in ep.infos] == [False] * 29 + [True]
        assert ep.final["cleared"] is True
        assert ep.reset_info["cleared"] is False and ep.reset_info["success"] is False
        cleared = [i["cleared"] for i in ep.infos]
        first = cleared.index(True)
        assert all(cleared[first:]), "cleared must stay set once the ego is through the turn"
        assert first < 29


def test_episodes_without_collision_truncate_at_exactly_max_steps(
    always_go_episodes, cautious_episodes
) -> None:
    for ep in [*always_go_episodes.values(), *cautious_episodes.values()]:
        assert [i["step"] for i in ep.infos] == list(range(1, len(ep.infos) + 1))
        if ep.collided:
            continue
        assert len(ep.obs) == 30
        assert ep.truncated == [False] * 29 + [True]
        assert not any(ep.terminated)
        # success is exactly "through the turn when time ran out"
        assert ep.final["success"] == ep.final["cleared"]


def test_max_steps_override_truncates_there(make_env, play_episode) -> None:
    ep = play_episode(make_env(max_steps=5), 0, lambda _o: np.zeros(1, np.float32))
    assert len(ep.obs) == 5
    assert ep.truncated == [False] * 4 + [True]
    assert ep.final["success"] is False  # standing still does not get through
    assert all(r == 0.0 for r in ep.rewards)


def test_reaching_the_end_of_the_route_ends_the_episode_as_a_success(make_env, play_episode) -> None:
    ep = play_episode(make_env(max_steps=80), 0, lambda _o: np.ones(1, np.float32))
    assert not ep.collided, ep.final
    assert ep.terminated[-1] and not ep.truncated[-1]
    assert 30 < len(ep.obs) < 80  # it drove off the end of the exit arm before the time limit
    assert ep.final["success"] and ep.final["collision_source"] is None
    assert ep.rewards[-1] == pytest.approx(ep.final["speed"] / 15.0)


def test_step_after_truncation_is_an_error(make_env, play_episode) -> None:
    env = make_env(max_steps=3)
    play_episode(env, 0, lambda _o: np.zeros(1, np.float32))
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(1, np.float32))


@pytest.mark.filterwarnings("ignore:.*render_mode:UserWarning")
def test_render_mode_human_asks_for_sumo_gui_through_traci() -> None:
    env = gym.make("robustdrive/LeftTurn-v0", render_mode="human").unwrapped  # builds nothing yet
    assert env.config.gui and env.config.backend == "traci"
    with pytest.raises(ValueError, match="render_mode"):
        gym.make("robustdrive/LeftTurn-v0", render_mode="rgb_array")


# ------------------------------------------------------------------------------------------- checkers
@pytest.mark.parametrize(
    "env_id", ["robustdrive/LeftTurn-v0", "robustdrive/LeftTurn-v1", "robustdrive/LeftTurn-v2"]
)
def test_gymnasium_and_sb3_env_checkers_pass(env_id: str) -> None:
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            # The render check would open sumo-gui (render_modes = ["human"]), which needs a display.
            gym_check_env(env.unwrapped, skip_render_check=True)
            sb3_check_env(env.unwrapped, warn=True)
        assert [str(w.message) for w in caught] == []
    finally:
        env.close()


# ------------------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_is_refused_clearly(env: LeftTurnEnv, bad: float) -> None:
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([bad], dtype=np.float32))
    obs, _reward, *_ = env.step(np.ones(1, np.float32))  # the refused action changed nothing
    assert env.observation_space.contains(obs)


@pytest.mark.parametrize("shape", [(2,), (0,), (1, 2)])
def test_wrong_shape_action_is_refused(env: LeftTurnEnv, shape: tuple[int, ...]) -> None:
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"one acceleration.*shape"):
        env.step(np.zeros(shape, dtype=np.float32))


def test_step_before_reset_raises(env: LeftTurnEnv) -> None:
    with pytest.raises(RuntimeError, match=r"before reset\(\)"):
        env.step(np.zeros(1, np.float32))


def test_step_after_close_raises(env: LeftTurnEnv) -> None:
    env.reset(seed=0)
    env.close()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(1, np.float32))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"scenario": "nope"}, r"unknown scenario 'nope'"),
        ({"bogus": 1}, r"unknown env config keys \['bogus'\]"),
        ({"observation": "pixels"}, r"unknown observation 'pixels'"),
        ({"backend": "carla"}, r"unknown backend 'carla'"),
        ({"max_steps": 0}, r"max_steps must be >= 1"),
        ({"decision_period": 0.25}, r"decision_period must be a positive multiple"),
        ({"decision_period": -1.0}, r"decision_period must be a positive multiple"),
        ({"scenario": {"arrival_probability": 1.5}}, r"arrival_probability must be in \[0, 1\]"),
        ({"scenario": {"lanse": 2}}, r"unknown scenario config keys \['lanse'\]"),
    ],
)
def test_bad_config_is_refused_naming_the_problem(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        LeftTurnEnv(**kwargs)


def test_gym_make_with_unknown_key_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown env config keys"):
        gym.make("robustdrive/LeftTurn-v1", not_a_key=True)


def test_broken_yaml_scenario_is_refused(tmp_path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("name: broken\narrival_probability: [0.5\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        LeftTurnEnv(scenario=str(path))


def test_extended2_shows_the_two_nearest_cars_of_each_lane_and_extends_v1(make_env) -> None:
    """v2's first car of every lane is v1's car; the second is the next one of the same lane, farther."""
    from robustdrive.envs.drivers import GapAcceptingDriver

    v1 = make_env(observation="extended")
    obs, _ = v1.reset(seed=3)
    driver = GapAcceptingDriver.for_env(v1)
    seen, actions, done = [], [], False
    while not done:
        seen.append(obs)
        actions.append(driver.act(obs))
        obs, _, terminated, truncated, _ = v1.step(actions[-1])
        done = terminated or truncated
    v1.close()
    v2 = make_env(observation="extended2")
    obs, _ = v2.reset(seed=3)
    saw_second = False
    for o1, action in zip(seen, actions, strict=True):
        np.testing.assert_array_equal(obs[:27], o1[:27])
        pairs = obs[27:].reshape(3, 2, 2)  # lane, car, (distance, tta)
        np.testing.assert_array_equal(pairs[:, 0, :].reshape(-1), o1[27:])
        assert np.all(pairs[:, 1, 0] >= pairs[:, 0, 0])
        saw_second |= bool(np.any(pairs[:, 1, 0] < 1.0))
        obs, *_ = v2.step(action)
    assert saw_second


def test_shown_cars_read_back_with_their_sumo_speed_also_past_the_crossing_point(make_env) -> None:
    """The observation's signed time carries each shown car's speed, also while it clears the ego's path
    (an unsigned time to arrival reads 0 there, so a car passing at 14 m/s looked like one standing)."""
    env = make_env(observation="extended2")
    shown = observation.CARS_PER_LANE["extended2"]
    obs, _ = env.reset(seed=3)
    passing = 0
    for _ in range(env.config.max_steps):
        for i, cars in enumerate(env.lane_approaches()):
            for j, car in enumerate(cars[:shown]):
                k = observation.EXTENDED + 1 + 2 * (shown * i + j)
                d, v = observation.read_approach(obs[k], obs[k + 1])
                assert d == pytest.approx(max(car.distance, -10.0), abs=1e-3)
                if -10.0 < car.distance < -0.5 and car.speed > 1.0:
                    passing += 1
                    assert v == pytest.approx(car.speed, rel=1e-3)
        obs, _, terminated, truncated, _ = env.step(np.array([-1.0], dtype=np.float32))  # wait: cars pass
        if terminated or truncated:
            break
    assert passing >= 3


def test_config_object_and_overrides_combine(make_env) -> None:
    from robustdrive.envs import EnvConfig

    env = make_env(config=EnvConfig(scenario="yield", max_steps=9), observation="extended")
    assert env.config.max_steps == 9
    assert env.config.observation == "extended"
    assert env.scenario.name == "yield"
    assert env.scenario.ego_start_distance < 186.4
    assert env.observation_space.shape == (33,)


# ------------------------------------------------------------------------------- SUMO-level failures
def test_blocked_ego_start_raises_ego_insertion_error(
    env: LeftTurnEnv, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(left_turn, "INSERT_WAIT", 1.0)
    original = LeftTurnEnv._insert_ego

    def insert_behind_a_stopped_car(self: LeftTurnEnv) -> None:
        vehicle = self._sim.vehicle
        vehicle.add(
            "blocker", EGO_ROUTE, typeID=self.scenario.background_types[0].id, depart="now",
            departLane=str(self.scenario.lanes - 1), departPos=f"{self._depart_pos + 2.0:.2f}",
            departSpeed="0",
        )  # fmt: skip
        vehicle.setSpeedMode("blocker", 0)
        vehicle.setSpeed("blocker", 0.0)
        self._sim.step()
        assert "blocker" in vehicle.getIDList()
        original(self)

    monkeypatch.setattr(LeftTurnEnv, "_insert_ego", insert_behind_a_stopped_car)
    with pytest.raises(EgoInsertionError, match=r"did not insert the ego .* within 1.0 s"):
        env.reset(seed=0)
    assert isinstance(EgoInsertionError("x"), SumoError)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(1, np.float32))
    monkeypatch.undo()
    obs, info = env.reset(seed=0)  # a seeded reset reloads SUMO and works again
    assert env.observation_space.contains(obs)
    assert info["step"] == 0


def test_two_libsumo_envs_in_one_process_are_refused(make_env) -> None:
    first = make_env()
    first.reset(seed=0)
    second = make_env()
    with pytest.raises(SumoError, match="already running"):
        second.reset(seed=0)
    first.close()
    obs, _ = second.reset(seed=0)  # once the first is closed the second may start
    assert second.observation_space.contains(obs)


def test_traci_and_libsumo_give_identical_episodes(make_env) -> None:
    lib = make_env()
    tra = make_env(backend="traci")  # traci runs SUMO as a server: both can be open at once
    for seed in (3, 4):
        o1, i1 = lib.reset(seed=seed)
        o2, i2 = tra.reset(seed=seed)
        np.testing.assert_array_equal(o1, o2)
        assert i1 == i2
        for a in RNG_ACTIONS:
            s1, s2 = lib.step(a), tra.step(a)
            np.testing.assert_array_equal(s1[0], s2[0])
            assert s1[1:] == s2[1:]
            if s1[2] or s1[3]:
                break
