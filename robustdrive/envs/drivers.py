"""Scripted drivers: reference behaviour for calibrating the scenario (and labels for imitation).

All three follow the victim protocol ``act(obs) -> action``. The gap-accepting driver reads the
``extended`` observation (``LeftTurn-v1``), whose oncoming-lane features are exact positions and
speeds from SUMO; the others work on either observation.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from robustdrive.envs.observation import EXTENDED, SENSOR_RANGE, Approach, read_approach


class AlwaysGoDriver:
    """Full throttle every step: how often plain speed alone gets through."""

    name = "always-go"

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Accelerate at β."""
        return np.ones(1, dtype=np.float32)


class RandomDriver:
    """Uniform random acceleration in [-1, 1]."""

    name = "random"

    def __init__(self, rng: np.random.Generator | None = None) -> None:
        self.rng = rng if rng is not None else np.random.default_rng(0)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """A random acceleration."""
        return self.rng.uniform(-1.0, 1.0, size=1).astype(np.float32)


#: Conflict zones of the preset geometry, per oncoming lane (0 = rightmost): (enter, leave) arcs of the
#: ego's front relative to the start of the conflict area, and the stretch (from, to) of the lane, relative
#: to the crossing point, that its footprint covers (see ``LeftTurnEnv.conflict_zones``).
PRESET_ZONES = ((13.1, 22.1, -1.87, 4.61), (9.2, 18.9, -3.22, 5.16), (0.0, 15.7, -5.77, 11.7))


@dataclass(frozen=True)
class Uncertain:
    """An oncoming car known only up to a box of readings (its corners): a pessimistic driver takes the
    earliest time any of them reaches the ego's stretch and the latest any leaves it."""

    corners: tuple[Approach, ...]


Car = Approach | Uncertain


class GapAcceptingDriver:
    """Waits before the conflict area until every oncoming lane has a gap, then goes at full throttle.

    A gap is accepted when, driving at full throttle from now on, the time the ego's footprint spends
    on each oncoming lane, widened by ``margin`` seconds on both sides, overlaps no car's time on the
    stretch of that lane the ego covers. Otherwise the driver keeps a speed from which it can still stop
    before the conflict area (and crosses if it is already too late to stop). It re-decides every step
    and commits only once its front is inside the conflict area, so it recovers from a gap that closes
    while it approaches (a driver that commits at the stop line poisons imitation labels:
    ``../shared/SUMO-NOTES.md``).

    Bound to an env (:meth:`for_env`) it is privileged: it sees every car of each oncoming lane, exactly.
    Unbound it reads the extended observation, which shows one car a lane; it then never goes behind a
    car, because the next one is unseen until this one has passed.
    """

    name = "cautious"

    def __init__(
        self,
        zones: Sequence[tuple[float, float, float, float]] = PRESET_ZONES,
        *,
        margin: float = 0.5,
        v_max: float = 15.0,
        beta: float = 7.6,
        decision_period: float = 1.0,
        car_length: float = 4.0,
        stop_buffer: float = 1.0,
        brake_fraction: float = 1.0,
        plan_ahead: bool = False,
        hold_distance: float = 0.0,
        pessimism: float = 0.0,
        env: Any = None,
    ) -> None:
        self.zones = [tuple(z) for z in zones]
        self.margin = margin
        self.v_max = v_max
        self.beta = beta
        self.dt = decision_period
        self.car_length = car_length
        self.stop_buffer = stop_buffer
        #: The deceleration (fraction of β) it plans to be able to stop with; below 1 it approaches slower
        #: and keeps a reserve, so that a slightly wrong decision (an imitator's) can still be corrected.
        self.brake_fraction = brake_fraction
        #: Also slow down to meet a gap later instead of only "go now or stay stoppable": it may give up
        #: the ability to stop when holding the current acceleration (for one more decision, or none)
        #: and then going keeps the margin. It gets through more gaps, rolling (docs/victims.md).
        self.plan_ahead = plan_ahead
        #: Within this many metres of its stopping point, waiting means braking fully (no creeping).
        self.hold_distance = hold_distance
        #: An L∞ radius, in observation units: each oncoming car is read at its worst over every reading
        #: within it of the two features shown (distance and signed time), so no perturbation of those
        #: features up to this radius makes it accept a gap it would refuse for some car in the ball; the
        #: ego's speed and distance to the conflict area likewise (:meth:`act`). What robustness by
        #: construction costs (docs/adversarial-training.md).
        self.pessimism = pessimism
        self.env = env

    @classmethod
    def for_env(cls, env: Any, privileged: bool = True, **kwargs: Any) -> GapAcceptingDriver:
        """A driver with ``env``'s geometry and dynamics (``env`` may be wrapped); ``privileged``, it also
        reads the true traffic from the env instead of the observation."""
        base = env.unwrapped
        entry = base.entry_arc
        zones = [(z.enter - entry, z.leave - entry, z.lane_from, z.lane_to) for z in base.conflict_zones]
        sc = base.scenario
        return cls(
            zones, v_max=sc.ego_max_speed, beta=sc.ego_accel, decision_period=base.config.decision_period,
            car_length=max(t.length for t in sc.background_types), env=base if privileged else None, **kwargs,
        )  # fmt: skip

    def _time_to_cover(self, v: float, distance: float) -> float:
        """Seconds to drive ``distance`` metres from speed ``v`` at full throttle (capped at v_max)."""
        if distance <= 0:
            return 0.0
        t_cap = (self.v_max - v) / self.beta
        d_cap = v * t_cap + 0.5 * self.beta * t_cap**2
        if distance <= d_cap:
            return (-v + math.sqrt(v * v + 2 * self.beta * distance)) / self.beta
        return t_cap + (distance - d_cap) / self.v_max

    def _advance(self, v: float, a: float) -> tuple[float, float]:
        """Speed after one decision at acceleration ``a``·β and the distance covered (speed clipped)."""
        acc = a * self.beta
        target = min(max(v + acc * self.dt, 0.0), self.v_max)
        t_clip = (target - v) / acc if acc != 0 else self.dt  # when the speed reaches its clip
        travelled = v * t_clip + 0.5 * acc * t_clip**2 + target * (self.dt - t_clip)
        return target, travelled

    @staticmethod
    def _occupancy(car: Car, lane_from: float, lane_to: float) -> tuple[float, float]:
        """When ``car`` enters and leaves the ego's stretch of its lane (s from now); an :class:`Uncertain`
        car: the earliest entry and latest exit of its corners."""
        if isinstance(car, Uncertain):
            spans = [GapAcceptingDriver._occupancy(c, lane_from, lane_to) for c in car.corners]
            return min(s[0] for s in spans), max(s[1] for s in spans)
        speed = max(car.speed, 0.1)
        # The car covers the ego's stretch while -(lane_to + length) <= d <= -lane_from.
        return (car.distance + lane_from) / speed, (car.distance + lane_to + car.length) / speed

    def gap_ok(
        self, v: float, to_conflict: float, lanes: Sequence[Sequence[Car]], visible: int = 1,
        delay: float = 0.0,
    ) -> bool:  # fmt: skip
        """Whether going at full throttle keeps ``margin`` seconds between the ego and every listed car.

        Unbound, ``lanes`` are what the observation shows, at most ``visible`` cars a lane. With a
        ``delay``, the ego (``v``, ``to_conflict``) starts going ``delay`` seconds from now.
        """
        for (enter, leave, lane_from, lane_to), cars in zip(self.zones, lanes, strict=True):
            if not cars:
                continue
            if to_conflict + enter < 0:
                return False  # inside this zone before going: not modelled
            t_enter = delay + self._time_to_cover(v, to_conflict + enter) - self.margin
            t_leave = delay + self._time_to_cover(v, to_conflict + leave) + self.margin
            for car in cars:
                t_in, t_out = self._occupancy(car, lane_from, lane_to)
                if self.env is None and len(cars) == visible and car is cars[-1] and t_in < t_leave:
                    return False  # the last car shown may hide a follower: never go behind it
                if t_in < t_leave and t_out > t_enter:
                    return False
        return True

    def _read(self, obs: np.ndarray) -> tuple[float, float, list[list[Car]], int]:
        """Speed, distance to the conflict area, the oncoming cars it knows of, and cars shown a lane."""
        obs = np.asarray(obs, dtype=np.float64).reshape(-1)
        lanes_n = len(self.zones)
        per_car = (obs.shape[0] - EXTENDED - 1) / (2 * lanes_n)
        if obs.shape[0] <= EXTENDED or per_car not in (1, 2):
            raise ValueError(
                "GapAcceptingDriver needs an extended observation (robustdrive/LeftTurn-v1 or -v2) with "
                f"{EXTENDED + 1 + 2 * lanes_n} or {EXTENDED + 1 + 4 * lanes_n} features, got {obs.shape[0]}"
            )
        cars = int(per_car)
        v = obs[0] * self.v_max
        to_conflict = obs[EXTENDED] * SENSOR_RANGE
        if self.env is not None:
            return v, to_conflict, self.env.lane_approaches(), cars
        lanes: list[list[Car]] = []
        for i in range(lanes_n):
            seen: list[Car] = []
            for j in range(cars):
                k = EXTENDED + 1 + 2 * (i * cars + j)
                car = self._read_car(float(obs[k]), float(obs[k + 1]))
                if car is not None:
                    seen.append(car)
            lanes.append(seen)
        return v, to_conflict, lanes, cars

    def _read_car(self, distance: float, tta: float) -> Car | None:
        """One car slot, or None when empty; with :attr:`pessimism`, every corner of the box of readings
        around it (clipped to the features' ranges) that a car can show: an empty slot near the sensor's
        range may then hold one. Corners whose distance and time disagree in sign are no car's reading (the
        decoder would take them for a car standing at the crossing point) and are left out."""
        shown = read_approach(distance, tta)
        if self.pessimism <= 0:
            return None if shown is None else Approach(*shown, self.car_length)
        p = self.pessimism
        corners = []
        for d in (max(distance - p, -0.05), min(distance + p, 1.0)):
            for t in (max(tta - p, -1.0), min(tta + p, 1.0)):
                car = read_approach(d, t) if d * t > 0 else None
                if car is not None:
                    corners.append(Approach(*car, self.car_length))
        if not corners:
            return None if shown is None else Approach(*shown, self.car_length)
        return Uncertain(tuple(corners))

    def _stoppable(
        self, v: float, to_conflict: float, a: float, fraction: float, buffer: float | None = None
    ) -> bool:
        """Whether after one decision at ``a`` the ego can stop at fraction·β ``buffer`` metres (default
        ``stop_buffer``) before the conflict area."""
        v_next, travelled = self._advance(v, a)
        room = max(to_conflict - (self.stop_buffer if buffer is None else buffer), 0.0)
        return travelled + v_next**2 / (2 * self.beta * fraction) <= room

    def _plan_ok(
        self, v: float, to_conflict: float, lanes: Sequence[Sequence[Car]], visible: int,
        plan: Sequence[float],
    ) -> bool:  # fmt: skip
        """Whether driving ``plan`` (one acceleration a decision), then full throttle, keeps the margin.

        A plan that reaches a conflict zone before its last step is refused (not modelled).
        """
        t0 = travelled = 0.0
        for a in plan:
            v, d = self._advance(v, a)
            travelled += d
            t0 += self.dt
        return self.gap_ok(v, to_conflict - travelled, lanes, visible, delay=t0)

    def _ego_box(self, v: float, to_conflict: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The ego speeds and distances to the conflict area it may have (ascending): as read, or with
        :attr:`pessimism` (unbound) every value within it of the two features."""
        if self.pessimism <= 0 or self.env is not None:
            return (v,), (to_conflict,)
        dv, dd = self.pessimism * self.v_max, self.pessimism * SENSOR_RANGE
        return (max(v - dv, 0.0), min(v + dv, self.v_max)), (to_conflict - dd, to_conflict + dd)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """One decision from an extended observation.

        With :attr:`pessimism` it goes only where every ego reading of the box (speed, distance) has the
        gap, keeps the fastest and closest of them stoppable, commits only when surely inside the
        conflict area and, where even that one cannot stop any more, brakes fully.
        """
        v, to_conflict, lanes, cars = self._read(obs)
        speeds, distances = self._ego_box(v, to_conflict)
        corners = [(s, d) for s in speeds for d in distances]
        if distances[-1] <= 0 or all(self.gap_ok(s, d, lanes, visible=cars) for s, d in corners):
            return np.ones(1, dtype=np.float32)
        v, to_conflict = speeds[-1], distances[0]  # the hardest to stop
        # The largest acceleration after which the ego can still stop before the conflict area or, when
        # planning ahead, from which holding it one more decision (or none) and then going keeps the gap.
        grid = np.linspace(1.0, -1.0, 41)
        for a in grid:
            if self._stoppable(v, to_conflict, float(a), self.brake_fraction):
                # Close to where it would stop it holds with full braking instead of creeping up: a
                # creep that an imitator overdoes ends in the oncoming lanes.
                held = to_conflict - self.stop_buffer <= self.hold_distance
                return np.asarray([-1.0 if held else a], dtype=np.float32)
            if self.plan_ahead:
                _, d1 = self._advance(v, float(a))
                plans = [(a,), (a, a)] if to_conflict - d1 > 0 else [(a,)]
                if any(all(self._plan_ok(s, d, lanes, cars, p) for s, d in corners) for p in plans):
                    return np.asarray([a], dtype=np.float32)
        # The reserve is spent (an imitator braked late): stop with full braking if that still works,
        # before the buffer if possible, else just before the conflict area.
        for buffer in (self.stop_buffer, 0.0):
            for a in grid:
                if self._stoppable(v, to_conflict, float(a), 1.0, buffer):
                    return np.asarray([a], dtype=np.float32)
        # Too late to stop before the conflict area: stopping inside it is worse than crossing. A
        # pessimistic reading may still be outside it (only an attacker's reading says otherwise): brake.
        return np.asarray([-1.0 if len(corners) > 1 else 1.0], dtype=np.float32)


def expert_driver(**overrides: Any) -> GapAcceptingDriver:
    """The zoo's DAgger expert (``imitation:`` of ``configs/victims/*-dagger.yaml``), reading the
    observation: margin 0.3 s, a braking reserve, plans ahead, holds 3 m short of the conflict area."""
    settings: dict[str, Any] = dict(
        margin=0.3, brake_fraction=0.4, plan_ahead=True, stop_buffer=3.0, hold_distance=5.0
    )
    return GapAcceptingDriver(**(settings | overrides))


DRIVERS: dict[str, Callable[..., Any]] = {
    "always-go": AlwaysGoDriver,
    "cautious": GapAcceptingDriver,
    "expert": expert_driver,
    "random": RandomDriver,
}
#: The drivers whose settings ``driver:NAME:key=value,...`` may change (the gap-accepting ones).
TUNABLE = {"cautious", "expert"}


def parse_driver(spec: str) -> Any:
    """A scripted driver from ``NAME`` or ``NAME:key=value,...`` (e.g. ``expert:pessimism=0.1``), or a
    one-line error naming the choices."""
    name, _, options = spec.partition(":")
    if name not in DRIVERS:
        raise ValueError(f"unknown driver {name!r}; choose one of {sorted(DRIVERS)}")
    if not options:
        return DRIVERS[name]()
    if name not in TUNABLE:
        raise ValueError(f"driver {name!r} takes no settings (only {sorted(TUNABLE)} do)")
    allowed = ("margin", "brake_fraction", "plan_ahead", "stop_buffer", "hold_distance", "pessimism")
    kwargs: dict[str, Any] = {}
    for item in options.split(","):
        key, eq, value = item.partition("=")
        if not eq or key not in allowed:
            raise ValueError(f"bad driver setting {item!r} in {spec!r}: use key=value, key one of {allowed}")
        try:
            kwargs[key] = value.lower() in ("1", "true", "yes") if key == "plan_ahead" else float(value)
        except ValueError:
            raise ValueError(f"driver setting {key} needs a number, got {value!r}") from None
    return DRIVERS[name](**kwargs)
