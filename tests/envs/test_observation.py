"""The observation layouts: bounds, names, ego-relative sectors and the extended lane features."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robustdrive.envs import observation
from robustdrive.envs.observation import (
    EMPTY_SECTOR,
    SECTORS,
    Approach,
    VehicleState,
    extended_features,
    paper_features,
)

NORTH = VehicleState(x=0.0, y=0.0, angle=0.0, speed=7.5)


def sector(feats: list[float], name: str) -> list[float]:
    k = SECTORS.index(name)
    return feats[2 + 4 * k : 6 + 4 * k]


@pytest.mark.parametrize(
    ("kind", "lanes", "dim"), [("paper", 3, 26), ("extended", 3, 33), ("extended", 2, 31)]
)
def test_bounds_and_names_agree(kind: str, lanes: int, dim: int) -> None:
    low, high = observation.bounds(kind, lanes)
    assert low.dtype == np.float32 and high.dtype == np.float32
    assert low.shape == high.shape == (dim,)
    assert np.all(low < high)
    names = observation.feature_names(kind, lanes)
    assert len(names) == dim and len(set(names)) == dim
    assert names[:2] == ["ego_speed", "ego_heading"]


def test_unknown_observation_bounds_are_refused() -> None:
    with pytest.raises(ValueError, match="unknown observation 'pixels'"):
        observation.bounds("pixels", 3)


def test_no_neighbours_reads_empty_sectors() -> None:
    feats = paper_features(VehicleState(x=0.0, y=0.0, angle=90.0, speed=15.0), [], v_max=15.0)
    assert len(feats) == 26
    assert feats[:2] == [1.0, 0.25]
    for name in SECTORS:
        assert sector(feats, name) == list(EMPTY_SECTOR)


def test_nearest_distance_reads_the_closest_vehicle_in_any_sector_and_past_the_extra_features() -> None:
    """The hindsight search scores near misses by it: the closest of all sectors, in metres."""
    others = [VehicleState(0.0, 50.0, 0.0, 5.0), VehicleState(-9.0, -12.0, 0.0, 5.0)]  # front, left-rear
    feats = paper_features(NORTH, others, v_max=15.0)
    extra = extended_features(0.0, [[Approach(1.0, 10.0)]])  # a car 1 m from the crossing point
    assert observation.nearest_distance(np.float32(feats + extra)) == pytest.approx(15.0, rel=1e-5)
    assert observation.nearest_distance(np.float32(paper_features(NORTH, [], 15.0))) == 200.0


@pytest.mark.parametrize(
    ("x", "y", "name", "bearing"),
    [
        (0.0, 50.0, "front", 0.0),
        (0.0, -50.0, "rear", -1.0),  # straight behind: ±180°, reported as -180°
        (-50.0, 50.0, "left_front", 45.0 / 180.0),  # north-west of a north-facing ego: to its left
        (-50.0, -20.0, "left_rear", (180.0 - math.degrees(math.atan2(50, 20))) / 180.0),
        (50.0, 50.0, "right_front", -45.0 / 180.0),
        (50.0, -50.0, "right_rear", -135.0 / 180.0),
    ],
)
def test_neighbours_land_in_ego_relative_sectors(x: float, y: float, name: str, bearing: float) -> None:
    other = VehicleState(x=x, y=y, angle=180.0, speed=30.0)  # heading south, faster than v_max
    feats = paper_features(NORTH, [other], v_max=15.0)
    dist, rel_bearing, speed, rel_heading = sector(feats, name)
    assert dist == pytest.approx(math.hypot(x, y) / 200.0)
    assert rel_bearing == pytest.approx(bearing)
    assert speed == 1.0  # clipped
    assert abs(rel_heading) == pytest.approx(1.0)  # opposite direction
    assert sum(sector(feats, s) == list(EMPTY_SECTOR) for s in SECTORS) == 5


def test_sectors_turn_with_the_ego() -> None:
    ego_west = VehicleState(x=0.0, y=0.0, angle=270.0, speed=0.0)
    ahead = VehicleState(x=-40.0, y=0.0, angle=270.0, speed=15.0)  # west of it: straight ahead
    feats = paper_features(ego_west, [ahead], v_max=15.0)
    assert sector(feats, "front") == pytest.approx([0.2, 0.0, 1.0, 0.0])


def test_nearest_vehicle_wins_and_far_ones_are_unseen() -> None:
    near = VehicleState(x=0.0, y=20.0, angle=0.0, speed=3.0)
    far = VehicleState(x=0.0, y=60.0, angle=0.0, speed=9.0)
    beyond = VehicleState(x=0.0, y=-201.0, angle=0.0, speed=9.0)
    feats = paper_features(NORTH, [far, beyond, near], v_max=15.0)
    assert sector(feats, "front") == pytest.approx([0.1, 0.0, 0.2, 0.0])
    assert sector(feats, "rear") == list(EMPTY_SECTOR)


def test_heading_feature_wraps_into_unit_interval() -> None:
    feats = paper_features(VehicleState(x=0.0, y=0.0, angle=-90.0, speed=0.0), [], v_max=15.0)
    assert feats[1] == pytest.approx(0.75)


def test_extended_features_clip_and_encode_empty_lanes() -> None:
    feats = extended_features(
        to_conflict=-50.0,
        lanes=[[], [Approach(distance=40.0, speed=10.0)], [Approach(distance=-30.0, speed=0.0)]],
    )
    assert feats[0] == pytest.approx(-0.1)  # clipped at -20 m
    assert feats[1:3] == [1.0, 1.0]  # empty lane
    assert feats[3:5] == pytest.approx([0.2, 4.0 / 20.0])  # 40 m, 4 s to arrival
    assert feats[5:7] == pytest.approx([-0.05, -1.0])  # past the crossing, standing: clipped at -20 s
    slow = extended_features(500.0, [[Approach(distance=150.0, speed=0.0)]])
    assert slow == pytest.approx([1.0, 0.75, 1.0])  # distance clipped at 200 m, tta at 20 s
    two = extended_features(
        10.0,
        [
            [
                Approach(distance=30.0, speed=10.0),
                Approach(distance=90.0, speed=10.0),
                Approach(distance=150.0, speed=10.0),
            ],
            [],
        ],
        cars=2,
    )
    assert two == pytest.approx(
        [0.05, 0.15, 0.15, 0.45, 0.45, 1.0, 1.0, 1.0, 1.0]
    )  # a third car is not shown


@pytest.mark.parametrize("distance", [40.0, -6.8])
def test_a_shown_car_reads_back_with_its_speed_before_and_past_the_crossing_point(distance: float) -> None:
    """Past the crossing point the signed time still carries the speed: a car clearing the ego's path at
    14 m/s must not read as one standing in the junction (the gap driver then waits for nothing)."""
    features = np.float32(observation.approach_features(distance, 14.0))
    d, v = observation.read_approach(*features)
    assert d == pytest.approx(distance, abs=1e-4) and v == pytest.approx(14.0, rel=1e-3)
    assert observation.read_approach(*observation.approach_features(0.0, 14.0)) == (0.0, 0.1)  # no time
    assert observation.read_approach(1.0, 1.0) is None  # an empty slot
