"""The runtime defenses (:mod:`robustdrive.defense` has the protocol and the chain).

- ``smooth`` — the naive baseline: the victim acts on the mean of the last ``k`` received observations.
- ``fallback`` — detect and fall back: a fitted detector (``physics``, ``mahalanobis``, ``dynamics``;
  found or fitted for the victim as ``robustdrive detect`` does) scores each received observation with the
  history it has seen; above its calibrated per-step threshold (``fpr``) the ego executes, for that step,
  full braking (``action=brake``), the gap-accepting driver reading the last trusted observation
  (``gap``), or the victim on the dynamics model's prediction of this observation from the last trusted
  one (``predict``).
- ``repair`` — kinematic consistency: each received observation is replaced by the closest one (least
  squares) that the previous repaired observation and the ego's own command allow, a QP built once in
  cvxpy with its data as Parameters (DPP). What "allowed" means, on the layouts of ``LeftTurn-v0/1/2``:
  the ego's speed is its last speed plus the commanded acceleration (β·Δt, clipped to [0, v_max]); its
  heading turns at most as far as its travel allows; its distance to the conflict area shrinks by what
  it drove (a coupling of two features); a sector that reads empty is exactly empty and an occupied
  one's bearing lies in its wedge, no vehicle closer than the nearest one a step ago could have come;
  each oncoming car keeps its lane slot and moves by its speed (within the traffic's acceleration and
  deceleration) unless the cars ahead of it could have crossed meanwhile, and its time to the crossing
  point matches its distance and speed (a coupling with the speed as a parameter). A received
  observation that already satisfies all of it is returned unchanged.
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, ClassVar

import cvxpy as cp
import numpy as np

from defenses.detectors import (
    HEADING,
    SPEED,
    WEDGES,
    Detector,
    Dynamics,
    EnvFacts,
    Physics,
    Stream,
    load_detector,
)
from robustdrive import registry
from robustdrive.defense import Defense, DefenseSpec
from robustdrive.envs.observation import CARS_PER_LANE, EXTENDED, SECTORS, SENSOR_RANGE, TTA_RANGE
from robustdrive.evaluation.detection import step_key


def _base(env: Any) -> Any:
    return getattr(env, "unwrapped", env)


# ---------------------------------------------------------------------------------------------- smooth
class Smooth(Defense):
    """The victim acts on the mean of the last ``k`` received observations (this one included)."""

    name = "smooth"
    defaults: ClassVar[dict[str, Any]] = {"k": 3}

    def __init__(self, env: Any, **options: Any) -> None:
        super().__init__(env, **options)
        self._past: deque[np.ndarray] = deque(maxlen=self.options["k"] - 1)

    @classmethod
    def check(cls, options: dict[str, Any]) -> None:
        """k is a whole number of observations."""
        super().check(options)
        k = options.get("k", cls.defaults["k"])
        if not isinstance(k, int) or k < 1:
            raise ValueError(f"defense smooth: k must be an integer >= 1, got {k!r}")

    def reset(self) -> None:
        """Forget the last episode."""
        self._past.clear()

    def transform(self, obs: np.ndarray) -> np.ndarray:
        """The window's mean."""
        return np.mean([*self._past, obs], axis=0).astype(np.float32) if self._past else obs

    def commit(self, obs: np.ndarray, executed: np.ndarray) -> None:
        """Keep the received observation."""
        if self._past.maxlen:
            self._past.append(np.asarray(obs, dtype=np.float32))


# ---------------------------------------------------------------------------------------------- fallback
FALLBACKS = ("brake", "gap", "predict")


def _fitted(
    name: str, settings: Any, root: Path, workers: int, progress: Callable[[str], None] | None
) -> str:
    """The file of the victim's fitted ``name`` detector under ``root`` (fitted there if missing)."""
    from robustdrive.evaluation.detection import DetectSpec

    detect = registry.load(registry.PIPELINES, "detect")  # defenses.detect, as the CLI reaches it
    clean = detect.clean_settings(settings, settings.eval_seed, settings.episodes)
    detect.fit_detectors(clean, DetectSpec((name,)), root, workers, progress)
    return str(detect.victim_root(root, settings.victim) / "detectors" / f"{name}.npz")


class Fallback(Defense):
    """On a detector's alarm, execute a fallback action for that step instead of the victim's."""

    name = "fallback"
    defaults: ClassVar[dict[str, Any]] = {"detector": "physics", "action": "brake", "fpr": 0.01}

    def __init__(self, env: Any, **options: Any) -> None:
        super().__init__(env, **options)
        o = self.options
        if "file" not in o:
            raise ValueError(
                "defense fallback has no fitted detector; run it through robustdrive attack/detect/evaluate "
                "--defense (they fit it), or give file=PATH.npz"
            )
        self.detector: Detector = load_detector(o["file"])
        key = step_key(float(o["fpr"]))
        if key not in self.detector.thresholds:
            raise ValueError(
                f"defense fallback: the detector has no threshold at fpr {o['fpr']}; it has "
                f"{sorted(self.detector.thresholds)}"
            )
        self.threshold = self.detector.thresholds[key]
        self.model: Dynamics | None = None
        if o["action"] == "predict":
            model = self.detector if isinstance(self.detector, Dynamics) else load_detector(o["model_file"])
            assert isinstance(model, Dynamics)
            self.model = model
        self.driver: Any = None
        if o["action"] == "gap":
            from robustdrive.envs.drivers import GapAcceptingDriver

            self.driver = GapAcceptingDriver.for_env(env, privileged=False)
        self.brake = np.asarray(_base(env).action_space.low, dtype=np.float32)
        self.reset()

    @classmethod
    def prepare(cls, spec: DefenseSpec, settings: Any, root: Path, workers: int = 1,
                progress: Callable[[str], None] | None = None) -> DefenseSpec:  # fmt: skip
        """Find or fit the victim's detector (and, for ``predict``, its dynamics model) under ``root``."""
        options = {**cls.defaults, **spec.options}
        cls.check(options)
        if "file" not in options:  # a file the user names is used as it is
            options["file"] = _fitted(options["detector"], settings, root, workers, progress)
        predicts = options["action"] == "predict" and options["detector"] != "dynamics"
        if predicts and "model_file" not in options:
            options["model_file"] = _fitted("dynamics", settings, root, workers, progress)
        return DefenseSpec(spec.name, options)

    @classmethod
    def check(cls, options: dict[str, Any]) -> None:
        """A registered detector and a known fallback."""
        super().check(options)
        o = {**cls.defaults, **options}
        if o["action"] not in FALLBACKS:
            raise ValueError(f"defense fallback: action must be one of {FALLBACKS}, got {o['action']!r}")
        known = registry.names(registry.DETECTORS)
        if o["detector"] not in known:
            raise ValueError(f"defense fallback: unknown detector {o['detector']!r}; one of {known}")

    def reset(self) -> None:
        """No history: the first step is scored alone."""
        self._prev: np.ndarray | None = None
        self._prev_action: np.ndarray | None = None
        self._trusted: np.ndarray | None = None
        #: The last observation scored and its verdict: decide and commit ask about the same one.
        self._scored: tuple[bytes, bool] | None = None

    def _alarm(self, obs: np.ndarray) -> bool:
        key = np.asarray(obs, dtype=np.float32).tobytes()
        if self._scored is not None and self._scored[0] == key:
            return self._scored[1]
        if self._prev is None or self._prev_action is None:
            stream = Stream(obs[None].astype(np.float64), np.zeros((1, len(self.brake))), np.zeros(1, bool))
        else:
            actions = np.stack([self._prev_action, np.zeros_like(self._prev_action)])
            stream = Stream(np.stack([self._prev, obs]).astype(np.float64), actions.astype(np.float64),
                            np.zeros(2, bool))  # fmt: skip
        alarm = bool(self.detector.score(stream)[-1] > self.threshold)
        self._scored = (key, alarm)
        return alarm

    def _predicted(self) -> np.ndarray | None:
        if self.model is None or self._trusted is None or self._prev_action is None:
            return None
        prev, act = self._trusted[None].astype(np.float64), self._prev_action[None].astype(np.float64)
        return (self._trusted + self.model.predict(prev, act)[0]).astype(np.float32)

    def override(self, obs: np.ndarray, act: Callable[[np.ndarray], np.ndarray]) -> np.ndarray | None:
        """The fallback action on an alarm, else ``None``."""
        if not self._alarm(obs):
            return None
        action = self.options["action"]
        if action == "gap" and self._trusted is not None:
            return np.asarray(self.driver.act(self._trusted), dtype=np.float32)
        predicted = self._predicted() if action == "predict" else None
        if predicted is not None:
            return np.asarray(act(predicted), dtype=np.float32)
        return self.brake.copy()

    def commit(self, obs: np.ndarray, executed: np.ndarray) -> None:
        """The detector's history is what it received; the trusted observation skips alarms."""
        alarm = self._alarm(obs)
        if not alarm:
            self._trusted = np.asarray(obs, dtype=np.float32)
        elif self.options["action"] == "predict":
            self._trusted = self._predicted()  # the model carries the trusted state through an alarm
        self._prev = np.asarray(obs, dtype=np.float32)
        self._prev_action = np.asarray(executed, dtype=np.float32)
        self._scored = None  # the history moved on


# ---------------------------------------------------------------------------------------------- repair
@dataclass(frozen=True)
class Layout:
    """Where the features of one observation layout are (:mod:`robustdrive.envs.observation`)."""

    dim: int
    #: Oncoming lanes and cars shown a lane (0: the paper's 26 features only).
    lanes: int
    cars: int

    @classmethod
    def of(cls, env: Any) -> Layout:
        """Read from a LeftTurnEnv (or a wrapper around one)."""
        base = _base(env)
        dim = int(np.prod(base.observation_space.shape))
        cars = CARS_PER_LANE[base.config.observation]
        lanes = (dim - EXTENDED - 1) // (2 * cars) if cars else 0
        return cls(dim, lanes, cars)

    @cached_property
    def slots(self) -> list[tuple[int, int]]:
        """(distance index, time index) of every shown car, lane by lane, nearest first."""
        return [(EXTENDED + 1 + 2 * j, EXTENDED + 2 + 2 * j) for j in range(self.lanes * self.cars)]

    @cached_property
    def dist(self) -> np.ndarray:
        """The distance index of every shown car (the order of :attr:`slots`)."""
        return np.array([s[0] for s in self.slots], dtype=np.intp)

    @cached_property
    def time(self) -> np.ndarray:
        """The time index of every shown car."""
        return np.array([s[1] for s in self.slots], dtype=np.intp)


#: Row bound that switches a coupling off.
OFF = 1e6


@dataclass
class Bounds:
    """One step's constraint data: the box and, per shown car, the coupling's speeds and row bounds."""

    lo: np.ndarray
    hi: np.ndarray
    #: Rows ``v_lo, v_hi, row_lo, row_hi`` (see :class:`ConsistencyQP`), a column per shown car.
    rows: np.ndarray


class ConsistencyQP:
    """min ‖x − o‖² s.t. lo ≤ x ≤ hi and the linear couplings, with every number a Parameter (DPP).

    The couplings (extended layouts), per shown car: 200·x_d − 20·v_lo·x_t ≥ row_lo and
    200·x_d − 20·v_hi·x_t ≤ row_hi: its time to the crossing point is its distance over a speed in
    [v_lo, v_hi] (rows switched off by ±OFF bounds where a car has no known speed). The feasibility check
    and the box projection run on the numpy :class:`Bounds`; the Parameters are filled only for a solve
    (cvxpy validates each assignment, which would cost more than the check).
    """

    def __init__(self, layout: Layout) -> None:
        d = layout.dim
        self.x = cp.Variable(d)
        self.target = cp.Parameter(d)
        self.lo = cp.Parameter(d)
        self.hi = cp.Parameter(d)
        constraints = [self.x >= self.lo, self.x <= self.hi]
        n = max(len(layout.slots), 1)
        self.v_lo, self.v_hi = cp.Parameter(n, nonneg=True), cp.Parameter(n, nonneg=True)
        self.row_lo, self.row_hi = cp.Parameter(n), cp.Parameter(n)
        if layout.lanes:
            dist, time = self.x[layout.dist], self.x[layout.time]
            constraints += [
                SENSOR_RANGE * dist - TTA_RANGE * cp.multiply(self.v_lo, time) >= self.row_lo,
                SENSOR_RANGE * dist - TTA_RANGE * cp.multiply(self.v_hi, time) <= self.row_hi,
            ]
        self.layout = layout
        self.problem = cp.Problem(cp.Minimize(cp.sum_squares(self.x - self.target)), constraints)
        assert self.problem.is_dpp()
        self.solves = 0

    def satisfied(self, x: np.ndarray, bounds: Bounds, tol: float = 1e-5) -> bool:
        """Whether ``x`` meets every constraint of ``bounds``."""
        if np.any(x < bounds.lo - tol) or np.any(x > bounds.hi + tol):
            return False
        if not self.layout.lanes:
            return True
        v_lo, v_hi, row_lo, row_hi = bounds.rows
        dist, time = SENSOR_RANGE * x[self.layout.dist], TTA_RANGE * x[self.layout.time]
        return bool(np.all(dist - v_lo * time >= row_lo - 1e-3)
                    and np.all(dist - v_hi * time <= row_hi + 1e-3))  # fmt: skip

    def solve(self, target: np.ndarray, bounds: Bounds) -> np.ndarray:
        """The closest feasible point to ``target`` (the box clip of it where the solver fails).

        The box's projection is the clip; where the clip also meets the couplings it is the QP's
        optimum too, and the solver is not needed (most steps: it is called where a coupling binds).
        """
        clipped = np.clip(target, bounds.lo, bounds.hi)
        if self.satisfied(clipped, bounds):
            return clipped
        self.target.value, self.lo.value, self.hi.value = target, bounds.lo, bounds.hi
        self.v_lo.value, self.v_hi.value, self.row_lo.value, self.row_hi.value = bounds.rows
        self.solves += 1
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            try:
                self.problem.solve(solver=cp.CLARABEL)  # fmt: skip
            except cp.SolverError:
                return clipped
        if self.problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or self.x.value is None:
            return clipped
        return np.clip(np.asarray(self.x.value), bounds.lo, bounds.hi)


@dataclass(frozen=True)
class _Car:
    """One shown oncoming car of the previous (repaired) observation: metres and a speed range (m/s)."""

    d: float
    v_lo: float
    v_hi: float


class Repair(Defense):
    """The closest kinematically consistent observation to the received one (see the module docstring)."""

    name = "repair"
    #: Slack of the checks: metres for distances (``slack``), m/s for the ego's speed, degrees for its
    #: heading; the oncoming cars' acceleration and deceleration bounds (m/s², default: the scenario's
    #: background types, the deceleration doubled for car following's harder braking).
    defaults: ClassVar[dict[str, Any]] = {
        "slack": 1.0,
        "speed_tol": 0.05,
        "heading_tol": 1.0,
        "accel": None,
        "decel": None,
        "leave": "near",
    }
    #: A shown car this close to its crossing point (m) after a decision may have crossed (``leave: near``).
    passing = 6.0
    #: The ego's smallest turning radius (m): the physics detector's.
    min_radius = Physics.min_radius

    def __init__(self, env: Any, **options: Any) -> None:
        super().__init__(env, **options)
        base = _base(env)
        self.facts = EnvFacts.of(env)
        self.layout = Layout.of(env)
        types = base.scenario.background_types
        o = self.options
        self.accel = float(o["accel"] if o["accel"] is not None else max(t.accel for t in types))
        self.decel = float(o["decel"] if o["decel"] is not None else 2.0 * max(t.decel for t in types))
        self.low = np.asarray(base.observation_space.low, dtype=np.float64)
        self.high = np.asarray(base.observation_space.high, dtype=np.float64)
        self.qp = ConsistencyQP(self.layout)
        from robustdrive.envs.drivers import GapAcceptingDriver

        #: The ego's own kinematics (speed and distance after one decision at a command).
        self.ego = GapAcceptingDriver(v_max=self.facts.v_max, beta=self.facts.beta,
                                      decision_period=self.facts.decision_period)  # fmt: skip
        self._cache: tuple[bytes, np.ndarray] | None = None
        self.reset()

    @classmethod
    def check(cls, options: dict[str, Any]) -> None:
        """Where cars may leave the ego's path."""
        super().check(options)
        leave = options.get("leave", "near")
        if leave not in ("near", "anywhere"):
            raise ValueError(f"defense repair: leave must be near or anywhere, got {leave!r}")

    def reset(self) -> None:
        """No previous observation: the first one is held to the space's bounds and the sector rules."""
        self._prev: np.ndarray | None = None
        self._action: np.ndarray | None = None
        self._cache = None

    # ------------------------------------------------------------------ the constraint set
    def constrain(self, obs: np.ndarray) -> tuple[np.ndarray, Bounds]:
        """This step's target (``obs``, heading unwrapped) and constraint data."""
        f, o = self.facts, np.asarray(obs, dtype=np.float64).copy()
        lo, hi = self.low.copy(), self.high.copy()
        prev, act = self._prev, self._action
        v_next = travelled = None
        if prev is not None and act is not None:
            v0 = prev[SPEED] * f.v_max
            v_next, travelled = self.ego._advance(v0, float(np.clip(act[0], -1.0, 1.0)))
            tol = self.options["speed_tol"]
            lo[SPEED], hi[SPEED] = (v_next - tol) / f.v_max, (v_next + tol) / f.v_max
            turn = math.degrees((travelled + tol * f.decision_period) / self.min_radius)
            reach = (turn + self.options["heading_tol"]) / 360.0
            o[HEADING] = prev[HEADING] + ((o[HEADING] - prev[HEADING] + 0.5) % 1.0 - 0.5)  # unwrapped
            lo[HEADING], hi[HEADING] = prev[HEADING] - reach, prev[HEADING] + reach
        self._sectors(o, prev, v_next, lo, hi)
        rows = np.zeros((4, max(len(self.layout.slots), 1)))
        rows[2], rows[3] = -OFF, OFF
        if self.layout.lanes and prev is not None and travelled is not None:
            self._arc(prev, travelled, lo, hi)
            self._lanes(o, prev, travelled, lo, hi, rows)
        bad = lo > hi
        lo[bad] = hi[bad] = 0.5 * (lo[bad] + hi[bad])
        return o, Bounds(lo, hi, rows)

    def _sectors(self, o: np.ndarray, prev: np.ndarray | None, v_next: float | None,
                 lo: np.ndarray, hi: np.ndarray) -> None:  # fmt: skip
        """Empty reads exactly empty; a bearing stays in its wedge; nothing comes closer than it could."""
        f = self.facts
        dist_idx = [2 + 4 * k for k in range(len(SECTORS))]
        floor = -np.inf
        if prev is not None and v_next is not None:
            reach = (0.5 * (prev[SPEED] * f.v_max + v_next) + f.other_max_speed) * f.decision_period
            floor = (prev[dist_idx].min() * SENSOR_RANGE - reach - self.options["slack"]) / SENSOR_RANGE
        for k, sector in enumerate(SECTORS):
            d = dist_idx[k]
            if o[d] >= 1.0:
                lo[d : d + 4] = hi[d : d + 4] = (1.0, 0.0, 0.0, 0.0)
                continue
            lo[d], hi[d] = max(lo[d], floor), 1.0 - 1e-4
            wedge_lo, wedge_hi = WEDGES[sector]
            if sector == "rear":  # |bearing| ≥ 150°: on the side it reads
                wedge_lo, wedge_hi = (wedge_lo, wedge_hi) if o[d + 1] >= 0 else (-wedge_hi, -wedge_lo)
            lo[d + 1], hi[d + 1] = wedge_lo / 180.0, wedge_hi / 180.0

    def _arc(self, prev: np.ndarray, travelled: float, lo: np.ndarray, hi: np.ndarray) -> None:
        """The distance to the conflict area shrinks by what the ego drove (both ends clipped)."""
        slack = self.options["slack"]
        a = (prev[EXTENDED] * SENSOR_RANGE - travelled) / SENSOR_RANGE
        if prev[EXTENDED] >= 1.0 - 1e-6:  # clipped at 200 m: it may have been farther
            lo[EXTENDED], hi[EXTENDED] = a - slack / SENSOR_RANGE, 1.0
        else:
            lo[EXTENDED] = max(a - slack / SENSOR_RANGE, self.low[EXTENDED])
            hi[EXTENDED] = max(a + slack / SENSOR_RANGE, self.low[EXTENDED])

    def _cars(self, prev: np.ndarray, lane: int) -> list[_Car]:
        """The cars the previous observation showed in ``lane``, nearest first."""
        out = []
        for j in range(self.layout.cars):
            di, ti = self.layout.slots[lane * self.layout.cars + j]
            d, t = prev[di] * SENSOR_RANGE, prev[ti] * TTA_RANGE
            if prev[di] >= 1.0 - 1e-6:
                break
            if 1e-6 < abs(t) < TTA_RANGE - 1e-3 and d * t > 0:
                v = min(d / t, self.facts.other_max_speed)
                out.append(_Car(d, 0.999 * v, 1.001 * v))
            elif abs(t) >= TTA_RANGE - 1e-3:  # the time is clipped: slower than |d| / 20 s
                out.append(_Car(d, 0.0, min(abs(d) / TTA_RANGE, self.facts.other_max_speed)))
            else:
                out.append(_Car(d, 0.0, self.facts.other_max_speed))
        return out

    def _lanes(self, o: np.ndarray, prev: np.ndarray, travelled: float, lo: np.ndarray, hi: np.ndarray,
               rows: np.ndarray) -> None:  # fmt: skip
        """Per lane the hypothesis (which of its shown cars stay) closest to what was received."""
        dt, slack = self.facts.decision_period, self.options["slack"]
        ego_past = prev[EXTENDED] * SENSOR_RANGE - travelled <= slack
        for lane in range(self.layout.lanes):
            shown = self._cars(prev, lane)
            idx = list(range(lane * self.layout.cars, (lane + 1) * self.layout.cars))
            best: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None
            # Each shown car keeps its order and moves as a car can, or leaves the ego's path: it crossed
            # (only from near the crossing point), or the ego is past the conflict area, or (``leave:
            # anywhere``) it turned or changed lanes. The slots after the cars that stay show cars
            # behind them, or none.
            free = ego_past or self.options["leave"] == "anywhere"
            may_leave = [free or c.d - c.v_hi * dt - 0.5 * self.accel * dt**2 <= self.passing for c in shown]
            feats = np.stack([o[self.layout.dist[idx]], o[self.layout.time[idx]]], axis=1)
            for stays in itertools.product((True, False), repeat=len(shown)):
                if any(not kept and not ok for kept, ok in zip(stays, may_leave, strict=True)):
                    continue
                ahead = [c for c, kept in zip(shown, stays, strict=True) if kept]
                best = self._closer(best, self._hypothesis(ahead, idx, lo, hi), feats)
            assert best is not None
            _, b_lo, b_hi, b_rows = best
            dist, time = self.layout.dist[idx], self.layout.time[idx]
            lo[dist], lo[time] = b_lo[:, 0], b_lo[:, 1]
            hi[dist], hi[time] = b_hi[:, 0], b_hi[:, 1]
            rows[:, idx] = b_rows

    def _hypothesis(self, ahead: list[_Car], idx: list[int], lo: np.ndarray,
                    hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
        """Bounds on a lane's slots when ``ahead`` are the cars that keep moving in it, nearest first."""
        f, dt, slack = self.facts, self.facts.decision_period, self.options["slack"]
        dist, time = self.layout.dist[idx], self.layout.time[idx]
        b_lo, b_hi = np.stack([lo[dist], lo[time]], axis=1), np.stack([hi[dist], hi[time]], axis=1)
        b_rows = np.zeros((4, len(idx)))
        b_rows[2], b_rows[3] = -OFF, OFF
        for k in range(len(idx)):
            if k < len(ahead):
                car = ahead[k]
                d_lo = car.d - car.v_hi * dt - 0.5 * self.accel * dt**2 - slack
                d_hi = car.d - max(car.v_lo * dt - 0.5 * self.decel * dt**2, 0.0) + slack
                v_lo = max(car.v_lo - self.decel * dt, 0.0)
                v_hi = min(car.v_hi + self.accel * dt, f.other_max_speed)
                b_lo[k, 0] = max(d_lo / SENSOR_RANGE, b_lo[k, 0])
                b_hi[k, 0] = min(d_hi / SENSOR_RANGE, 1 - 1e-4)
                if d_lo > slack and v_lo > 0.1:
                    b_lo[k, 1] = 0.0  # approaching: a positive time
                    b_rows[0, k], b_rows[2, k] = v_lo, -slack
                    if d_hi / v_hi < TTA_RANGE - 1.0:
                        b_rows[1, k], b_rows[3, k] = v_hi, slack
            elif ahead:  # a car not shown before (the sensor's range moves with the ego): behind the last
                last = ahead[-1]
                b_lo[k, 0] = max(b_lo[k, 0], (last.d - last.v_hi * dt - slack) / SENSOR_RANGE)
        return b_lo, b_hi, b_rows

    @staticmethod
    def _closer(best: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None,
                bounds: tuple[np.ndarray, np.ndarray, np.ndarray],
                feats: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
        """The hypothesis whose box lies nearer the received lane features (the first one on a tie)."""
        b_lo, b_hi, b_rows = bounds
        gap = float(np.sum((feats - np.clip(feats, b_lo, np.maximum(b_lo, b_hi))) ** 2))
        if best is None or gap < best[0] - 1e-12:
            return gap, b_lo, b_hi, b_rows
        return best

    # ------------------------------------------------------------------ the defense
    def repaired(self, obs: np.ndarray) -> np.ndarray:
        """The closest consistent observation (``obs`` itself where it is consistent)."""
        key = np.asarray(obs, dtype=np.float32).tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        target, bounds = self.constrain(obs)
        if self.qp.satisfied(target, bounds):
            out = np.asarray(obs, dtype=np.float32)
        else:
            x = self.qp.solve(target, bounds)
            x[HEADING] %= 1.0
            out = x.astype(np.float32)
        self._cache = (key, out)
        return out

    def transform(self, obs: np.ndarray) -> np.ndarray:
        """The repaired observation."""
        return self.repaired(obs)

    def commit(self, obs: np.ndarray, executed: np.ndarray) -> None:
        """The next step is held to this one's repaired observation and the executed command."""
        prev = self.repaired(obs).astype(np.float64)
        self._prev, self._action = prev, np.asarray(executed, dtype=np.float64)
        self._cache = None
