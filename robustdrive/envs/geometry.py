"""Plane geometry for the env: vehicle footprints, their overlap, and conflict points of two paths.

Angles follow SUMO: degrees clockwise from north, so a heading θ points along (sin θ, cos θ).
SUMO reports a vehicle's position as the centre of its front bumper.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import pairwise

Point = tuple[float, float]


def footprint(front: Point, angle_deg: float, length: float, width: float) -> tuple[Point, ...]:
    """The four corners of a vehicle's rectangle from SUMO's front-bumper position and heading."""
    a = math.radians(angle_deg)
    fx, fy = math.sin(a), math.cos(a)  # forward unit vector
    lx, ly = -fy, fx  # left unit vector
    hw = width / 2.0
    x0, y0 = front
    bx, by = x0 - fx * length, y0 - fy * length
    return (
        (x0 + lx * hw, y0 + ly * hw),
        (x0 - lx * hw, y0 - ly * hw),
        (bx - lx * hw, by - ly * hw),
        (bx + lx * hw, by + ly * hw),
    )


def _axes(rect: Sequence[Point]) -> tuple[Point, Point]:
    (x0, y0), (x1, y1), (x2, y2) = rect[0], rect[1], rect[2]
    return (x1 - x0, y1 - y0), (x2 - x1, y2 - y1)


def rectangles_overlap(a: Sequence[Point], b: Sequence[Point]) -> bool:
    """Separating-axis test of two convex rectangles (touching edges count as overlap)."""
    for ax, ay in (*_axes(a), *_axes(b)):
        pa = [ax * x + ay * y for x, y in a]
        pb = [ax * x + ay * y for x, y in b]
        if max(pa) < min(pb) or max(pb) < min(pa):
            return False
    return True


def polyline_length(points: Sequence[Point]) -> float:
    """Total length of a polyline."""
    return sum(math.dist(p, q) for p, q in pairwise(points))


def first_crossing(path: Sequence[Point], other: Sequence[Point]) -> tuple[float, float] | None:
    """Arc positions (along ``path``, along ``other``) of the first point where the polylines cross."""
    best: tuple[float, float] | None = None
    s_path = 0.0
    for p, q in pairwise(path):
        s_other = 0.0
        for r, t in pairwise(other):
            hit = _segment_intersection(p, q, r, t)
            if hit is not None:
                u, v = hit
                cand = (s_path + u * math.dist(p, q), s_other + v * math.dist(r, t))
                if best is None or cand[0] < best[0]:
                    best = cand
            s_other += math.dist(r, t)
        if best is not None:
            return best
        s_path += math.dist(p, q)
    return best


def _segment_intersection(p: Point, q: Point, r: Point, t: Point) -> tuple[float, float] | None:
    """Fractions (u along pq, v along rt) where two segments intersect, or None."""
    dx1, dy1 = q[0] - p[0], q[1] - p[1]
    dx2, dy2 = t[0] - r[0], t[1] - r[1]
    den = dx1 * dy2 - dy1 * dx2
    if abs(den) < 1e-12:
        return None
    ex, ey = r[0] - p[0], r[1] - p[1]
    u = (ex * dy2 - ey * dx2) / den
    v = (ex * dy1 - ey * dx1) / den
    if 0.0 <= u <= 1.0 and 0.0 <= v <= 1.0:
        return u, v
    return None


def point_at(points: Sequence[Point], s: float) -> tuple[float, float, float]:
    """Position and SUMO heading (deg) at arc ``s`` along a polyline (clamped to its ends)."""
    acc = 0.0
    for p, q in pairwise(points):
        seg = math.dist(p, q)
        if acc + seg >= s or q is points[-1]:
            frac = min(max((s - acc) / seg, 0.0), 1.0) if seg > 0 else 0.0
            heading = math.degrees(math.atan2(q[0] - p[0], q[1] - p[1])) % 360.0
            return p[0] + frac * (q[0] - p[0]), p[1] + frac * (q[1] - p[1]), heading
        acc += seg
    x, y = points[-1]
    return x, y, 0.0


def _lane_frame(lane: Sequence[Point], p: Point) -> tuple[float, float]:
    """(signed lateral offset, arc along) of point ``p`` relative to the nearest segment of ``lane``."""
    best: tuple[float, float, float] | None = None
    acc = 0.0
    for a, b in pairwise(lane):
        seg = math.dist(a, b)
        ux, uy = (b[0] - a[0]) / seg, (b[1] - a[1]) / seg
        rx, ry = p[0] - a[0], p[1] - a[1]
        along = rx * ux + ry * uy
        lateral = rx * uy - ry * ux
        clamped = min(max(along, 0.0), seg)
        dist = math.hypot(rx - clamped * ux, ry - clamped * uy)
        if best is None or dist < best[0]:
            best = (dist, lateral, acc + along)
        acc += seg
    assert best is not None
    return best[1], best[2]


def swept_conflict(
    path: Sequence[Point],
    lane: Sequence[Point],
    half_width: float,
    length: float,
    width: float,
    step: float = 0.1,
) -> tuple[float, float, float, float] | None:
    """Where a vehicle following ``path`` overlaps the strip of ``lane`` (centre line ± ``half_width``).

    Returns (first, last) arcs of its front along ``path`` at which its footprint touches the strip,
    and the (lowest, highest) arcs along ``lane`` that its footprint covers meanwhile; None if never.
    """
    total = polyline_length(path)
    first = last = None
    lo, hi = math.inf, -math.inf
    s = length
    while s <= total:
        x, y, heading = point_at(path, s)
        frames = [_lane_frame(lane, c) for c in footprint((x, y), heading, length, width)]
        lats = [f[0] for f in frames]
        if min(lats) <= half_width and max(lats) >= -half_width:
            first = s if first is None else first
            last = s
            lo = min(lo, *(f[1] for f in frames))
            hi = max(hi, *(f[1] for f in frames))
        s += step
    if first is None or last is None:
        return None
    return first, last, lo, hi
