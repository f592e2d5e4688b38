"""Plane geometry: footprints, the separating-axis overlap test, polyline crossings and swept conflicts."""

from __future__ import annotations

import math

import pytest

from robustdrive.envs import geometry
from robustdrive.envs.geometry import first_crossing, footprint, rectangles_overlap, swept_conflict


def approx_points(points, abs_tol: float = 1e-9):
    return [pytest.approx(p, abs=abs_tol) for p in points]


# ------------------------------------------------------------------------------------------ footprint
def test_footprint_heading_north_extends_backwards_from_the_front_bumper() -> None:
    corners = footprint((0.0, 0.0), angle_deg=0.0, length=4.0, width=2.0)
    # front-left, front-right, rear-right, rear-left (SUMO: 0° = north, the position is the front bumper)
    assert list(corners) == approx_points([(-1.0, 0.0), (1.0, 0.0), (1.0, -4.0), (-1.0, -4.0)])


def test_footprint_heading_east() -> None:
    corners = footprint((10.0, 5.0), angle_deg=90.0, length=4.0, width=2.0)
    assert list(corners) == approx_points([(10.0, 6.0), (10.0, 4.0), (6.0, 4.0), (6.0, 6.0)])


def test_footprint_rotated_keeps_its_size() -> None:
    corners = footprint((3.0, -2.0), angle_deg=37.0, length=5.0, width=1.8)
    sides = [math.dist(corners[i], corners[(i + 1) % 4]) for i in range(4)]
    assert sides == pytest.approx([1.8, 5.0, 1.8, 5.0])
    centre = (sum(x for x, _ in corners) / 4, sum(y for _, y in corners) / 4)
    heading = math.radians(37.0)
    assert centre == pytest.approx((3.0 - 2.5 * math.sin(heading), -2.0 - 2.5 * math.cos(heading)))


# ---------------------------------------------------------------------------------- rectangles_overlap
def square(x0: float, y0: float, x1: float, y1: float):
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


def diamond(cx: float, cy: float, r: float):
    """A square rotated 45°, with half-diagonal ``r``."""
    return [(cx - r, cy), (cx, cy - r), (cx + r, cy), (cx, cy + r)]


@pytest.mark.parametrize(
    ("a", "b", "expected"),
    [
        (square(0, 0, 2, 2), square(0, 0, 2, 2), True),  # identical
        (square(0, 0, 2, 2), square(1, 1, 3, 3), True),  # partial overlap
        (square(0, 0, 4, 4), square(1, 1, 2, 2), True),  # containment
        (square(0, 0, 2, 2), square(2, 0, 4, 2), True),  # touching edges count
        (square(0, 0, 2, 2), square(2.01, 0, 4, 2), False),  # a hair apart in x
        (square(0, 0, 2, 2), square(0, -3, 2, -0.5), False),  # apart in y
        # Bounding boxes overlap but the rotated square stays clear of the corner: SAT must say no.
        (square(0, 0, 2, 2), diamond(2.9, 2.9, 1.5), False),
        (square(0, 0, 2, 2), diamond(2.6, 2.6, 1.5), True),
    ],
)
def test_rectangles_overlap_cases(a, b, expected: bool) -> None:
    assert rectangles_overlap(a, b) is expected
    assert rectangles_overlap(b, a) is expected


def test_overlap_of_vehicle_footprints_side_by_side_and_crossing() -> None:
    ego = footprint((0.0, 0.0), angle_deg=0.0, length=5.0, width=1.8)
    next_lane = footprint((3.2, 0.0), angle_deg=0.0, length=4.0, width=1.8)  # one 3.2 m lane to the right
    assert not rectangles_overlap(ego, next_lane)
    # heading west across the ego's bonnet
    crossing = footprint((-2.0, -2.0), angle_deg=270.0, length=4.0, width=1.8)
    assert rectangles_overlap(ego, crossing)
    # A car heading north-west, clear of the ego's front-right corner, whose axis-aligned box overlaps
    # the ego's but whose body does not.
    diag = footprint((0.0, 2.0), angle_deg=315.0, length=4.0, width=1.0)
    xs = [x for x, _ in diag]
    ys = [y for _, y in diag]
    assert min(xs) < 0.9 and min(ys) < 0.0  # the boxes overlap...
    assert not rectangles_overlap(ego, diag)  # ...the rectangles do not


# ----------------------------------------------------------------------------- polylines and crossings
def test_polyline_length_and_point_at() -> None:
    line = [(0.0, 0.0), (3.0, 4.0), (3.0, 10.0)]
    assert geometry.polyline_length(line) == pytest.approx(11.0)
    assert geometry.polyline_length([(1.0, 1.0)]) == 0.0
    x, y, heading = geometry.point_at(line, 2.5)
    assert (x, y) == pytest.approx((1.5, 2.0))
    assert heading == pytest.approx(math.degrees(math.atan2(3, 4)))
    x, y, heading = geometry.point_at(line, 8.0)
    assert (x, y, heading) == pytest.approx((3.0, 7.0, 0.0))
    x, y, _ = geometry.point_at(line, 100.0)  # clamped to the end
    assert (x, y) == pytest.approx((3.0, 10.0))


def test_first_crossing_of_two_straight_lines() -> None:
    assert first_crossing([(0, 0), (10, 0)], [(5, -5), (5, 5)]) == pytest.approx((5.0, 5.0))
    assert first_crossing([(0, 0), (10, 0)], [(5, 5), (5, -5)]) == pytest.approx((5.0, 5.0))


def test_first_crossing_is_first_along_the_path() -> None:
    path = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0)]
    # ``other`` meets the path's second segment first (at (10, 5)), then its first one (at (8, 0)).
    other = [(12.0, 5.0), (8.0, 5.0), (8.0, -5.0)]
    assert first_crossing(path, other) == pytest.approx((8.0, 9.0))


@pytest.mark.parametrize(
    "other",
    [
        [(0.0, 1.0), (10.0, 1.0)],  # parallel
        [(0.0, 0.0), (10.0, 0.0)],  # collinear (no single point)
        [(11.0, -5.0), (11.0, 5.0)],  # would cross the line's extension only
    ],
)
def test_first_crossing_none(other) -> None:
    assert first_crossing([(0.0, 0.0), (10.0, 0.0)], other) is None


def test_swept_conflict_of_perpendicular_paths() -> None:
    path = [(0.0, -50.0), (0.0, 50.0)]  # northbound, front arc s at y = s - 50
    lane = [(-50.0, 0.0), (50.0, 0.0)]  # eastbound lane centred on y = 0, lane arc t at x = t - 50
    first, last, lo, hi = swept_conflict(path, lane, half_width=1.6, length=5.0, width=1.8, step=0.1)
    # The 5 m body touches |y| <= 1.6 while its front is in [-1.6, 6.6].
    assert first == pytest.approx(48.4, abs=0.11)
    assert last == pytest.approx(56.6, abs=0.11)
    # Meanwhile it covers x in [-0.9, 0.9] of the lane.
    assert lo == pytest.approx(49.1, abs=1e-6)
    assert hi == pytest.approx(50.9, abs=1e-6)


def test_swept_conflict_of_a_diagonal_crossing_is_longer() -> None:
    path = [(-50.0, -50.0), (50.0, 50.0)]
    lane = [(-50.0, 0.0), (50.0, 0.0)]
    first, last, lo, hi = swept_conflict(path, lane, half_width=1.6, length=5.0, width=1.8)
    straight = swept_conflict([(0.0, -50.0), (0.0, 50.0)], lane, half_width=1.6, length=5.0, width=1.8)
    assert straight is not None
    assert last - first > straight[1] - straight[0]
    assert hi - lo > straight[3] - straight[2]
    assert lo < 50.0 < hi


def test_swept_conflict_none_when_the_path_never_reaches_the_lane() -> None:
    path = [(0.0, -50.0), (0.0, -10.0)]
    lane = [(-50.0, 0.0), (50.0, 0.0)]
    assert swept_conflict(path, lane, half_width=1.6, length=5.0, width=1.8) is None
