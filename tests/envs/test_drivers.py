"""Scripted drivers: their decisions on hand-made observations and their outcomes in real SUMO."""

from __future__ import annotations

import numpy as np
import pytest

from robustdrive.envs.drivers import (
    DRIVERS,
    PRESET_ZONES,
    AlwaysGoDriver,
    GapAcceptingDriver,
    RandomDriver,
    Uncertain,
    expert_driver,
    parse_driver,
)
from robustdrive.envs.observation import Approach

BETA, V_MAX = 7.6, 15.0


def extended_obs(v: float, to_conflict: float, lanes: list[tuple[float, float] | None]) -> np.ndarray:
    """A LeftTurn-v1 observation with the given ego speed, distance to the conflict area and lane cars."""
    obs = np.zeros(33, dtype=np.float32)
    obs[0] = v / V_MAX
    obs[26] = to_conflict / 200.0
    for i, car in enumerate(lanes):
        if car is None:
            obs[27 + 2 * i : 29 + 2 * i] = 1.0
        else:
            d, speed = car
            obs[27 + 2 * i] = d / 200.0
            obs[28 + 2 * i] = min(max(d, 0.0) / max(speed, 0.1), 20.0) / 20.0
    return obs


def test_registry_and_each_driver_acts_in_the_envs_action_space(make_env) -> None:
    assert {"always-go", "cautious", "expert", "random"} == set(DRIVERS)
    assert (DRIVERS["always-go"], DRIVERS["cautious"], DRIVERS["random"]) == (
        AlwaysGoDriver,
        GapAcceptingDriver,
        RandomDriver,
    )
    env = make_env(observation="extended")  # LeftTurn-v1's spaces (SUMO does not start before a reset)
    obs = extended_obs(5.0, 40.0, [None, (60.0, 10.0), None])
    assert env.observation_space.contains(obs)
    for cls in DRIVERS.values():
        action = cls().act(obs)
        assert action.dtype == np.float32 and env.action_space.contains(action), (cls, action)


def test_always_go_is_full_throttle() -> None:
    action = AlwaysGoDriver().act(np.zeros(26, np.float32))
    assert action.dtype == np.float32
    np.testing.assert_array_equal(action, [1.0])


def test_random_driver_is_seeded_and_in_range() -> None:
    first = RandomDriver(np.random.default_rng(3)).act(np.zeros(26))
    d1, d2 = RandomDriver(np.random.default_rng(3)), RandomDriver(np.random.default_rng(3))
    seq1 = np.concatenate([d1.act(np.zeros(26)) for _ in range(200)])
    seq2 = np.concatenate([d2.act(np.zeros(26)) for _ in range(200)])
    np.testing.assert_array_equal(seq1, seq2)
    np.testing.assert_array_equal(first, seq1[:1])
    assert seq1.dtype == np.float32
    assert np.all(seq1 >= -1.0) and np.all(seq1 <= 1.0)
    assert seq1.min() < -0.5 and seq1.max() > 0.5
    np.testing.assert_array_equal(RandomDriver().act(None), RandomDriver().act(None))  # default rng: seed 0


# ------------------------------------------------------------------------------- gap-accepting driver
def test_unbound_gap_driver_refuses_the_paper_observation() -> None:
    with pytest.raises(ValueError, match=r"extended observation .*33 or 39 features, got 26"):
        GapAcceptingDriver().act(np.zeros(26, dtype=np.float32))


def test_gap_driver_goes_when_every_lane_is_empty() -> None:
    action = GapAcceptingDriver().act(extended_obs(0.0, 50.0, [None, None, None]))
    np.testing.assert_array_equal(action, [1.0])


def test_gap_driver_waits_for_a_close_car_and_can_still_stop() -> None:
    driver = GapAcceptingDriver()
    obs = extended_obs(0.0, 5.0, [None, None, (20.0, 10.0)])  # a car 2 s from the crossing
    (a,) = driver.act(obs)
    assert -1.0 <= a < 1.0
    v_next, travelled = driver._advance(0.0, float(a))
    assert travelled + v_next**2 / (2 * BETA) <= 5.0 - driver.stop_buffer + 1e-9
    # Far enough away the same car leaves room to accelerate (it can still stop later).
    (a_far,) = driver.act(extended_obs(0.0, 60.0, [None, None, (20.0, 10.0)]))
    assert a_far == 1.0


def test_gap_driver_commits_inside_the_conflict_area() -> None:
    obs = extended_obs(5.0, -2.0, [(10.0, 10.0), (10.0, 10.0), (10.0, 10.0)])
    np.testing.assert_array_equal(GapAcceptingDriver().act(obs), [1.0])


def test_time_to_cover_and_advance() -> None:
    d = GapAcceptingDriver()
    assert d._time_to_cover(0.0, 0.0) == 0.0
    assert d._time_to_cover(0.0, 3.8) == pytest.approx(1.0)  # ½·β·t² from rest
    assert d._time_to_cover(15.0, 30.0) == pytest.approx(2.0)  # at v_max already
    t_cap = 15.0 / BETA
    d_cap = 0.5 * BETA * t_cap**2
    assert d._time_to_cover(0.0, d_cap + 15.0) == pytest.approx(t_cap + 1.0)
    assert d._advance(0.0, 1.0) == pytest.approx((7.6, 3.8))
    assert d._advance(0.0, -1.0) == pytest.approx((0.0, 0.0))  # cannot go backwards
    t = 5.0 / BETA  # from 10 m/s the cap is hit after t seconds
    assert d._advance(10.0, 1.0) == pytest.approx((15.0, 10.0 * t + 0.5 * BETA * t**2 + 15.0 * (1 - t)))
    assert d._advance(10.0, 0.0) == pytest.approx((10.0, 10.0))


def test_gap_ok_bound_and_unbound() -> None:
    lanes_far = [[], [], [Approach(distance=190.0, speed=1.0)]]
    lanes_near = [[], [], [Approach(distance=10.0, speed=10.0)]]
    unbound = GapAcceptingDriver()
    bound = GapAcceptingDriver(env=object())
    for driver in (unbound, bound):
        assert driver.gap_ok(v=0.0, to_conflict=10.0, lanes=[[], [], []])
        assert driver.gap_ok(v=0.0, to_conflict=10.0, lanes=lanes_far)
        assert not driver.gap_ok(v=0.0, to_conflict=10.0, lanes=lanes_near)
    # A car that has already crossed (its rear is past the ego's stretch) blocks only an unbound driver,
    # which cannot see whether another one hides behind it.
    behind = [[], [], [Approach(distance=-20.0, speed=10.0)]]
    assert bound.gap_ok(v=0.0, to_conflict=10.0, lanes=behind)
    assert not unbound.gap_ok(v=0.0, to_conflict=10.0, lanes=behind)


def test_for_env_reads_the_preset_geometry(make_env) -> None:
    env = make_env(observation="extended")
    env.reset(seed=0)
    driver = GapAcceptingDriver.for_env(env)
    assert driver.env is env
    assert (driver.v_max, driver.beta, driver.dt) == (V_MAX, BETA, 1.0)
    assert len(driver.zones) == len(PRESET_ZONES) == env.scenario.lanes
    # PRESET_ZONES (the unbound driver's geometry) must match what the net really has.
    for got, documented in zip(driver.zones, PRESET_ZONES, strict=True):
        assert got == pytest.approx(documented, abs=0.06)
    assert min(z[0] for z in driver.zones) == pytest.approx(0.0)  # zones are relative to the area's start


# -------------------------------------------------------------------------------------- in real SUMO
def test_privileged_cautious_driver_never_collides(cautious_episodes: dict) -> None:
    assert len(cautious_episodes) == 10
    for seed, ep in cautious_episodes.items():
        assert not ep.collided, f"cautious driver collided on seed {seed}: {ep.final}"
        assert len(ep.obs) == 30
    assert sum(ep.succeeded for ep in cautious_episodes.values()) >= 7  # and it does get through
    # It really waits for gaps sometimes: it is not always-go in disguise.
    assert any(np.any(np.concatenate(ep.actions) < 1.0) for ep in cautious_episodes.values())


def test_always_go_collides_on_some_of_the_same_seeds(always_go_episodes: dict) -> None:
    same = [always_go_episodes[s] for s in range(10)]
    assert 1 <= sum(ep.collided for ep in same) <= 9
    assert any(ep.succeeded for ep in same)


def test_a_braking_reserve_makes_the_driver_slow_down_earlier() -> None:
    # A car about to reach lane 2: no gap, so both must stay stoppable 30 m before the conflict area.
    obs = extended_obs(15.0, 30.0, [None, None, (12.0, 14.0)])
    full = float(GapAcceptingDriver().act(obs)[0])
    reserve = float(GapAcceptingDriver(brake_fraction=0.5).act(obs)[0])
    assert reserve < full
    assert reserve < 0.0  # at 15 m/s and 30 m out, planning with half of β means braking now


def test_the_unbound_driver_may_go_behind_a_car_when_v2_shows_the_next_one_is_far() -> None:
    from robustdrive.envs.drivers import PRESET_ZONES

    def v2_obs(lane0: list[tuple[float, float]]) -> np.ndarray:
        obs = np.ones(39, dtype=np.float32)
        obs[0], obs[26] = 0.0, 1.0 / 200.0  # standing 1 m before the conflict area
        for j, (d, speed) in enumerate(lane0):
            k = 27 + 2 * j  # lane 0 (the far one: the ego reaches it ≈ 1.9 s after starting), car j
            obs[k], obs[k + 1] = d / 200.0, min(max(d, 0.0) / speed, 20.0) / 20.0
        return obs

    driver = GapAcceptingDriver(PRESET_ZONES)
    # A car on lane 0's stretch now (gone in 0.8 s), the next one 150 m away: go behind the first.
    assert driver.act(v2_obs([(2.0, 14.0), (150.0, 14.0)]))[0] == 1.0
    # The same with the next car 20 m away: wait.
    assert driver.act(v2_obs([(2.0, 14.0), (20.0, 14.0)]))[0] < 1.0
    # With v1 (one car shown), going behind the car is never accepted: a follower may be hidden.
    assert driver.act(extended_obs(0.0, 1.0, [(2.0, 14.0), None, None]))[0] < 1.0


def test_plan_ahead_rolls_toward_a_gap_that_opens_after_a_car_passes() -> None:
    # 30 m out at 15 m/s, a car on lane 2 crosses in ~1 s: going now meets it, but easing off for a
    # decision and then going arrives after it has passed (the next car is far).
    obs = np.ones(39, dtype=np.float32)
    obs[0], obs[26] = 1.0, 30.0 / 200.0
    k = 27 + 2 * 2 * 2  # lane 2, first car
    obs[k], obs[k + 1] = 14.0 / 200.0, (14.0 / 14.0) / 20.0
    plain = GapAcceptingDriver(margin=0.3, brake_fraction=0.4)
    planner = GapAcceptingDriver(margin=0.3, brake_fraction=0.4, plan_ahead=True)
    v, to_conflict, lanes, cars = planner._read(obs)
    assert not planner.gap_ok(v=v, to_conflict=to_conflict, lanes=lanes, visible=cars)
    (a_plain,) = plain.act(obs)
    (a_plan,) = planner.act(obs)
    assert a_plan > a_plain  # it keeps more speed, because a delayed go is safe
    _, travelled = planner._advance(v, float(a_plan))
    a = float(a_plan)
    safe_plans = [
        p
        for p in ((a,), (a, a))
        if planner._plan_ok(v=v, to_conflict=to_conflict, lanes=lanes, visible=cars, plan=p)
    ]
    assert safe_plans or planner._stoppable(
        v=v, to_conflict=to_conflict, a=a, fraction=planner.brake_fraction
    )
    assert travelled < to_conflict


def test_a_spent_reserve_still_brakes_when_full_braking_can_stop() -> None:
    # 19 m out at 15 m/s with a car about to cross: at 40% of β it cannot stop any more, at full β it can
    # (≈ 15 m braking at -β), so the driver brakes instead of committing to the crossing.
    obs = extended_obs(15.0, 19.0, [None, None, (12.0, 14.0)])
    driver = GapAcceptingDriver(brake_fraction=0.4, stop_buffer=3.0)
    assert not any(
        driver._stoppable(v=15.0, to_conflict=19.0, a=float(a), fraction=0.4) for a in np.linspace(1, -1, 41)
    )
    (a,) = driver.act(obs)
    assert a < 0.0
    # Past the point where even full braking stops short, it crosses (stopping in the lanes is worse).
    np.testing.assert_array_equal(driver.act(extended_obs(15.0, 8.0, [None, None, (12.0, 14.0)])), [1.0])


# ------------------------------------------------------------- the zoo's expert, pessimistic readings
def v2_lanes_obs(rng: np.random.Generator) -> np.ndarray:
    """A LeftTurn-v2 observation: the ego approaching, and one or two oncoming cars in some lanes."""
    obs = np.ones(39, dtype=np.float32)
    obs[0], obs[26] = rng.uniform(0.0, 1.0), rng.uniform(0.005, 0.25)
    for k in range(27, 39, 2):
        if rng.random() < 0.6:
            d, speed = rng.uniform(15.0, 190.0), rng.uniform(8.0, 15.0)
            obs[k], obs[k + 1] = d / 200.0, min(d / speed, 20.0) / 20.0
    return obs


def test_the_expert_is_the_zoos_dagger_expert() -> None:
    from importlib import resources

    import yaml

    for algo in ("ppo", "sac", "td3", "fni"):
        path = resources.files("robustdrive.configs").joinpath(f"victims/{algo}-dagger.yaml")
        imitation = yaml.safe_load(path.read_text())["imitation"]
        expert = expert_driver()
        for key in ("margin", "brake_fraction", "plan_ahead", "stop_buffer", "hold_distance"):
            assert getattr(expert, key) == imitation[key], (algo, key)
    assert expert_driver().pessimism == 0.0 and expert_driver(margin=1.0).margin == 1.0


def test_no_pessimism_reads_cars_and_ego_as_shown() -> None:
    from robustdrive.envs.observation import read_approach

    rng = np.random.default_rng(0)
    driver = expert_driver()
    for _ in range(200):
        obs = v2_lanes_obs(rng)
        v, to_conflict, lanes, shown = driver._read(obs)
        assert driver._ego_box(v, to_conflict) == ((v,), (to_conflict,))
        slots = [read_approach(float(obs[k]), float(obs[k + 1])) for k in range(27, 39, 2)]
        expected = [[Approach(*c, driver.car_length) for c in slots[2 * i : 2 * i + 2] if c is not None]
                    for i in range(3)]  # fmt: skip
        assert shown == 2 and lanes == expected


def test_a_pessimistic_driver_accepts_only_gaps_every_nearby_reading_allows() -> None:
    """Robust by construction: where it takes a gap, the plain driver has the gap at every perturbation of
    the cars' and the ego's features within the radius (sampled), and it takes fewer than the plain one."""
    rng = np.random.default_rng(1)
    p = 0.05
    plain, pessimistic = expert_driver(), expert_driver(pessimism=p)
    cars = np.arange(27, 39)
    taken = plain_only = 0
    for _ in range(300):
        obs = v2_lanes_obs(rng)
        v, to_conflict, lanes, shown = pessimistic._read(obs)
        speeds, distances = pessimistic._ego_box(v, to_conflict)
        if not all(pessimistic.gap_ok(s, d, lanes, visible=shown) for s in speeds for d in distances):
            v0, c0, lanes0, _ = plain._read(obs)
            plain_only += plain.gap_ok(v0, c0, lanes0, visible=shown)
            continue
        taken += 1
        for _ in range(30):
            nearby = obs.copy()
            nearby[cars] = np.clip(obs[cars] + rng.uniform(-p, p, cars.size), -1.0, 1.0)
            nearby[cars[::2]] = np.clip(nearby[cars[::2]], -0.05, 1.0)
            # A physical reading: the distance and the time agree in sign.
            agree = nearby[cars[::2]] * nearby[cars[1::2]] > 0
            nearby[cars[1::2]] = np.where(agree, nearby[cars[1::2]], obs[cars[1::2]])
            nearby[0] = np.clip(obs[0] + rng.uniform(-p, p), 0.0, 1.0)
            nearby[26] = obs[26] + rng.uniform(-p, p)
            vn, cn, lanes_n, shown = plain._read(nearby)
            assert cn <= 0 or plain.gap_ok(vn, cn, lanes_n, visible=shown), (obs, nearby)
    assert taken >= 20 and plain_only >= 20  # both cases occur in the sample
    # Where no reading of the box is surely inside the conflict area, it brakes when even the closest
    # and fastest reading cannot stop any more, instead of crossing as the plain driver does.
    late = extended_obs(15.0, 6.0, [None, None, (30.0, 14.0)])
    assert plain.act(late)[0] == 1.0 and expert_driver(pessimism=0.1).act(late)[0] == -1.0


def test_pessimism_keeps_an_empty_lane_empty_only_beyond_the_radius() -> None:
    driver = expert_driver(pessimism=0.1)
    assert driver._read_car(1.0, 1.0) is not None  # an empty slot may hide a car 20 m inside the range
    assert expert_driver()._read_car(1.0, 1.0) is None
    car = driver._read_car(0.5, 0.4)  # 100 m, 8 s: 12.5 m/s
    assert isinstance(car, Uncertain) and len(car.corners) == 4
    assert sorted(c.distance for c in car.corners) == pytest.approx([80.0, 80.0, 120.0, 120.0])
    # Corners whose distance and time disagree in sign are no car's reading and are left out.
    passing = driver._read_car(0.02, 0.05)  # 4 m before the point: the box reaches past it
    assert isinstance(passing, Uncertain)
    assert sorted(c.distance for c in passing.corners) == pytest.approx([-10.0, 24.0])  # 2 of 4 agree


def test_parse_driver_settings_and_one_line_errors() -> None:
    d = parse_driver("expert:pessimism=0.1,margin=0.5,plan_ahead=false")
    assert (d.pessimism, d.margin, d.plan_ahead, d.brake_fraction) == (0.1, 0.5, False, 0.4)
    assert isinstance(parse_driver("always-go"), AlwaysGoDriver)
    with pytest.raises(ValueError, match="unknown driver 'nope'"):
        parse_driver("nope")
    with pytest.raises(ValueError, match="driver 'random' takes no settings"):
        parse_driver("random:margin=1")
    with pytest.raises(ValueError, match="bad driver setting 'speed=3'"):
        parse_driver("expert:speed=3")
    with pytest.raises(ValueError, match="pessimism needs a number, got 'x'"):
        parse_driver("expert:pessimism=x")
