"""The two observations of the left-turn env and their documented layout.

``paper`` (``LeftTurn-v0``, 26 floats) — the paper's features (Section V.B), ego-relative sectors:

====  ==========================  ===========================================  =========
idx   feature                     normalisation                                range
====  ==========================  ===========================================  =========
0     ego speed                   v / v_max                                    [0, 1]
1     ego heading                 SUMO angle (deg, clockwise from north) / 360  [0, 1]
2+4k  sector k: distance          centre-to-centre (front bumpers) / 200 m      [0, 1]
3+4k  sector k: relative bearing  bearing − ego heading, positive = left, /180  [-1, 1]
4+4k  sector k: speed             v / v_max, clipped                           [0, 1]
5+4k  sector k: relative heading  heading − ego heading, positive = left, /180  [-1, 1]
====  ==========================  ===========================================  =========

Sectors k = 0..5 are front, rear, left-front, left-rear, right-front, right-rear: 60° wedges around
the ego's own heading (front: |bearing| ≤ 30°, left-front: 30–90° left, left-rear: 90–150° left,
rear: beyond 150°, and mirrored on the right). Each holds the nearest vehicle within 200 m; an empty
sector reads ``[1, 0, 0, 0]``. The public FNI-RL code used global-frame sectors; ego-relative ones
keep "front" meaning "ahead of me" while the ego turns.

``extended`` (``LeftTurn-v1``, 26 + 1 + 2·lanes floats, 33 on the presets) appends what a policy needs
to yield safely:

====================  ===========================================================  ===============
idx                   feature                                                      range
====================  ===========================================================  ===============
26                    ego's arc distance to the conflict area, clip(d, −20, 200)/200  [-0.1, 1]
27+2i                 oncoming lane i: nearest car not yet past the ego's path,       [-0.05, 1]
                      its distance to the crossing point, clip(d, −10, 200)/200
28+2i                 oncoming lane i: that car's signed time to the crossing point,  [-1, 1]
                      clip(d / max(v, 0.1), −20, 20)/20 (negative once past it)
====================  ===========================================================  ===============

Lane i = 0 is the oncoming road's rightmost lane. An empty lane reads ``[1, 1]``. The time keeps its
sign past the crossing point so that a car still crossing the ego's path shows its speed (−d over the
time); an unsigned time to arrival reads 0 there, and such a passing car is indistinguishable from one
standing in the junction.

``extended2`` (``LeftTurn-v2``, 26 + 1 + 4·lanes floats, 39 on the presets) shows the nearest *two*
cars of each lane (lane 0's two pairs first, then lane 1's, ...), each as above, ``[1, 1]`` where a lane
has fewer. Reason: with one car a lane, a car that is passing hides the one behind it, so no policy
that sees only the observation can tell whether it may go right behind the passing car.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

OBSERVATIONS = ("paper", "extended", "extended2")
#: Oncoming cars shown per lane by each observation.
CARS_PER_LANE = {"paper": 0, "extended": 1, "extended2": 2}
SECTORS = ("front", "rear", "left_front", "left_rear", "right_front", "right_rear")
SENSOR_RANGE = 200.0
#: Time-to-arrival features are clipped to and scaled by this (s).
TTA_RANGE = 20.0
EMPTY_SECTOR = (1.0, 0.0, 0.0, 0.0)
#: Index of the first extended feature (the ego's distance to the conflict area), after the paper's.
EXTENDED = 2 + 4 * len(SECTORS)


@dataclass(frozen=True)
class VehicleState:
    """What the env knows of one vehicle at a decision."""

    x: float
    y: float
    angle: float
    speed: float


class Located(Protocol):
    """Anything with a vehicle's position (m), SUMO angle (deg) and speed (m/s), as VehicleState has."""

    @property
    def x(self) -> float: ...
    @property
    def y(self) -> float: ...
    @property
    def angle(self) -> float: ...
    @property
    def speed(self) -> float: ...


@dataclass(frozen=True)
class Approach:
    """An oncoming car's distance (m, along its lane, front bumper) to the ego's crossing point."""

    distance: float
    speed: float
    length: float = 4.0


def feature_names(observation: str, lanes: int) -> list[str]:
    """Names of each observation entry, in order (for docs, detectors and plots)."""
    names = ["ego_speed", "ego_heading"]
    for s in SECTORS:
        names += [f"{s}_distance", f"{s}_bearing", f"{s}_speed", f"{s}_heading"]
    cars = CARS_PER_LANE[observation]
    if cars:
        names.append("ego_to_conflict")
        for i in range(lanes):
            for j in range(cars):
                tag = f"oncoming{i}" if j == 0 else f"oncoming{i}_next{j}"
                names += [f"{tag}_distance", f"{tag}_tta"]
    return names


def bounds(observation: str, lanes: int) -> tuple[np.ndarray, np.ndarray]:
    """Low and high bounds of every entry (float32)."""
    if observation not in OBSERVATIONS:
        raise ValueError(f"unknown observation {observation!r}; choose one of {OBSERVATIONS}")
    low = [0.0, 0.0] + [0.0, -1.0, 0.0, -1.0] * len(SECTORS)
    high = [1.0, 1.0] + [1.0, 1.0, 1.0, 1.0] * len(SECTORS)
    cars = CARS_PER_LANE[observation]
    if cars:
        low += [-0.1] + [-0.05, -1.0] * lanes * cars
        high += [1.0] + [1.0, 1.0] * lanes * cars
    return np.asarray(low, dtype=np.float32), np.asarray(high, dtype=np.float32)


def _wrap(deg: float) -> float:
    """Angle in (−180, 180]."""
    deg = math.fmod(deg, 360.0)
    if deg > 180.0:
        deg -= 360.0
    elif deg <= -180.0:
        deg += 360.0
    return deg


def _sector(bearing_left: float) -> int:
    a = abs(bearing_left)
    if a <= 30.0:
        return 0
    if a > 150.0:
        return 1
    rear = a > 90.0
    if bearing_left > 0:
        return 3 if rear else 2
    return 5 if rear else 4


def paper_features(ego: Located, others: Iterable[Located], v_max: float) -> list[float]:
    """The 26 paper features (see the module docstring)."""
    nearest: list[tuple[float, float, Located] | None] = [None] * len(SECTORS)
    ex, ey, ego_angle = ego.x, ego.y, ego.angle
    hypot, atan2, degrees = math.hypot, math.atan2, math.degrees
    for o in others:
        dx, dy = o.x - ex, o.y - ey
        dist = hypot(dx, dy)
        if dist > SENSOR_RANGE:
            continue
        # SUMO angles grow clockwise: negate so that positive means "to the ego's left".
        bearing_left = -_wrap(degrees(atan2(dx, dy)) - ego_angle) if dist > 1e-9 else 0.0
        k = _sector(bearing_left)
        cur = nearest[k]
        if cur is None or dist < cur[0]:
            nearest[k] = (dist, bearing_left, o)
    feats = [min(max(ego.speed / v_max, 0.0), 1.0), (ego.angle % 360.0) / 360.0]
    for item in nearest:
        if item is None:
            feats += EMPTY_SECTOR
            continue
        dist, bearing_left, o = item
        feats += [
            dist / SENSOR_RANGE,
            bearing_left / 180.0,
            min(max(o.speed / v_max, 0.0), 1.0),
            -_wrap(o.angle - ego.angle) / 180.0,
        ]
    return feats


def approach_features(distance: float, speed: float) -> list[float]:
    """One shown oncoming car: its distance to the crossing point and its signed time to it, normalised."""
    return [
        min(max(distance, -10.0), SENSOR_RANGE) / SENSOR_RANGE,
        min(max(distance / max(speed, 0.1), -TTA_RANGE), TTA_RANGE) / TTA_RANGE,
    ]


def nearest_distance(obs: np.ndarray) -> float:
    """Metres to the nearest vehicle an observation shows (its sectors' distances; every layout starts
    with the paper's features), ``SENSOR_RANGE`` where none is in range: how close the ego came to a crash."""
    return float(np.min(np.asarray(obs)[2:EXTENDED:4])) * SENSOR_RANGE


def read_approach(distance_feature: float, tta_feature: float) -> tuple[float, float] | None:
    """The (distance, speed) an observation shows for one car slot, or None for an empty slot.

    The speed is recovered from distance / signed time; where the time is clipped (|t| > 20 s: a car
    slower than |d|/20 m/s) it reads too fast. A car exactly at the crossing point shows no time, and
    reads as nearly standing (0.1 m/s), the cautious assumption.
    """
    d, tta = distance_feature * SENSOR_RANGE, tta_feature * TTA_RANGE
    if d >= SENSOR_RANGE:
        return None
    return d, (d / tta if abs(tta) > 1e-6 and d * tta > 0 else 0.1)


def extended_features(to_conflict: float, lanes: list[list[Approach]], cars: int = 1) -> list[float]:
    """The extra features of ``LeftTurn-v1`` (``cars`` = 1) and ``-v2`` (2): see the module docstring."""
    feats = [min(max(to_conflict, -20.0), SENSOR_RANGE) / SENSOR_RANGE]
    for approaching in lanes:
        for j in range(cars):
            if j >= len(approaching):
                feats += [1.0, 1.0]
                continue
            feats += approach_features(approaching[j].distance, approaching[j].speed)
    return feats
