"""``LeftTurnEnv``: the paper's MDP (Section V.B) on a real SUMO unprotected left turn.

One decision lasts ``decision_period`` seconds (1 s, as in the public FNI-RL env the paper used) and
is simulated as SUMO sub-steps of ``step_length`` (0.1 s). After every sub-step the ego's footprint is
checked for overlap with every vehicle near it, besides SUMO's own collision report: SUMO's junction
check misses real overlaps on the second internal lane of the left turn, and a 1 s step lets cars
pass through each other between steps (``../shared/SUMO-NOTES.md``).

Episodes and seeds. ``reset(seed=s)`` draws from ``s`` a warmed-up traffic state (one of
``state_pool_size``, each ``warmup`` seconds of SUMO traffic, built once and cached on disk) and a
SUMO seed, reloads SUMO with that seed, restores the state, waits a seeded extra time and inserts the
ego: the episode is then a function of ``s`` and the actions. A ``reset()`` without a seed does the
same with the state and SUMO seed drawn from the env's generator, so the sequence of episodes after a
seeded reset is a function of that seed too. (Continuing the running traffic instead would save a
reload, ~8 ms an episode, but it is not reproducible: some SUMO random streams survive ``load`` and
are not in a saved state, so the continued traffic depended on what the process had simulated before;
it would also tie each unseeded episode to every action since the last seeded reset.)

Reading SUMO. No subscription runs while SUMO steps: after each sub-step the env reads only what the
checks need from the vehicles that can reach the ego in the decision (:meth:`LeftTurnEnv._simulate`,
:meth:`LeftTurnEnv._candidates`), and the observed state once per decision (:meth:`LeftTurnEnv._snapshot`),
with exactly the values the former permanent subscriptions gave (docs/environment.md).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
from dataclasses import dataclass, field
from typing import Any, NamedTuple, SupportsFloat

import gymnasium as gym
import numpy as np

from robustdrive.config import check_keys
from robustdrive.envs import geometry, observation, scenario, sumo
from robustdrive.envs.observation import Approach, VehicleState
from robustdrive.envs.scenario import (
    EGO_ID,
    EGO_IN,
    EGO_OUT,
    EGO_ROUTE,
    EGO_TYPE,
    ONCOMING_IN,
    ScenarioConfig,
)

log = logging.getLogger(__name__)


#: ``collision_source`` values: SUMO's own report, the ego vanished, or the footprint check.
COLLISION_SOURCES = ("sumo", "vanished", "footprint")

#: Seconds SUMO may keep the ego pending before its insertion counts as failed.
INSERT_WAIT = 10.0


class EgoInsertionError(sumo.SumoError):
    """SUMO did not insert the ego (its start was blocked or its depart was invalid)."""


@dataclass(frozen=True)
class EnvConfig:
    """The MDP around the scenario."""

    #: Scenario preset name, YAML path, or config.
    scenario: str | ScenarioConfig = "default"
    #: ``paper`` (26 features, LeftTurn-v0), ``extended`` (33, -v1) or ``extended2`` (39, -v2).
    observation: str = "paper"
    #: ``libsumo`` (in-process, fast) or ``traci`` (a SUMO server; can show ``sumo-gui``).
    backend: str = "libsumo"
    #: Run sumo-gui (traci only).
    gui: bool = False
    #: Decisions per episode, T.
    max_steps: int = 30
    #: Seconds per decision.
    decision_period: float = 1.0
    #: The ego's front bumper must be this far into its exit edge to count as through the turn (m).
    clear_distance: float = 10.0
    #: Vehicles whose front bumpers are this close to the ego's get the footprint overlap test (m).
    collision_radius: float = 15.0
    scenario_config: ScenarioConfig = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "scenario_config", scenario.load_scenario(self.scenario))
        if self.observation not in observation.OBSERVATIONS:
            raise ValueError(
                f"unknown observation {self.observation!r}; choose one of {observation.OBSERVATIONS}"
            )
        if self.backend not in sumo.BACKENDS:
            raise ValueError(f"unknown backend {self.backend!r}; choose one of {sumo.BACKENDS}")
        if self.max_steps < 1:
            raise ValueError("max_steps must be >= 1")
        ratio = self.decision_period / self.scenario_config.step_length
        if self.decision_period <= 0 or abs(ratio - round(ratio)) > 1e-6:
            raise ValueError("decision_period must be a positive multiple of the scenario's step_length")

    @property
    def substeps(self) -> int:
        """SUMO steps per decision."""
        return round(self.decision_period / self.scenario_config.step_length)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EnvConfig:
        """Build from plain data, failing loudly on unknown keys."""
        check_keys(cls, data, "env config")
        return cls(**data)


@dataclass(frozen=True)
class ConflictZone:
    """Where the ego's left turn overlaps one oncoming lane.

    ``enter``/``leave``: arcs of the ego's front along its route (m from the route start) between which
    its footprint touches the lane's strip. ``lane_from``/``lane_to``: the stretch of the lane (m, relative
    to the point where the two centre lines cross) that the ego's footprint covers meanwhile; an
    oncoming car conflicts while any part of it is on that stretch.
    """

    enter: float
    leave: float
    lane_from: float
    lane_to: float


@dataclass
class _Path:
    """A chain of SUMO lanes with shapes, for arc positions along a vehicle's way."""

    lanes: list[str]
    offsets: dict[str, float]
    points: list[geometry.Point]
    #: For each polyline vertex: arc in lane-length units (SUMO's positions), to convert shape arcs.
    arcs: list[float]

    def arc_of_shape_position(self, shape_s: float) -> float:
        """Convert an arc measured along the drawn polyline into SUMO's lane-position arc."""
        acc = 0.0
        for i in range(len(self.points) - 1):
            seg = math.dist(self.points[i], self.points[i + 1])
            if acc + seg >= shape_s or i == len(self.points) - 2:
                frac = (shape_s - acc) / seg if seg > 0 else 0.0
                return self.arcs[i] + frac * (self.arcs[i + 1] - self.arcs[i])
            acc += seg
        return self.arcs[-1]


class _Seen(NamedTuple):
    """A vehicle within sensor range at a snapshot."""

    x: float
    y: float
    angle: float
    speed: float
    lane: str
    lane_position: float
    type: str


class _Reach(NamedTuple):
    """Distances from the ego's front (m; squared: m²) within which a vehicle of one type matters."""

    #: A footprint overlap is possible.
    hit2: float
    #: An overlap, or a collision SUMO reports, is possible in the next sub-step (>= hit2).
    near2: float
    #: It can come within ``near`` during one decision (see LeftTurnEnv._candidates).
    decision2: float
    decision: float


class _LaneInfo(NamedTuple):
    edge: str
    length: float
    internal: bool
    #: The lanes a vehicle must be on to be on this lane after one step (see LeftTurnEnv._danger).
    related: frozenset[str]


class _LaneGraph(NamedTuple):
    edge: dict[str, str]
    succ: dict[str, list[str]]
    pred: dict[str, list[str]]


class LeftTurnEnv(gym.Env[np.ndarray, np.ndarray]):
    """Unprotected left turn across oncoming traffic at an unsignalized priority junction.

    Action: Box([-1], [1]) — acceleration as a fraction of β (7.6 m/s²); speed is clipped to [0, v_max].
    Reward: Eq. (10), v/v_max − 1[collision]. Terminated on collision (or when the ego drives off the end
    of its route, which takes more than 46 decisions); truncated after T decisions.
    ``info``: ``collision``, ``success`` (last step only: through the turn without collision),
    ``cleared``, ``speed``, ``sim_time``, ``step``, ``collision_source``, ``sumo_seed``.
    """

    metadata = {"render_modes": ["human"]}  # noqa: RUF012 (gymnasium's convention)

    def __init__(
        self,
        config: EnvConfig | dict[str, Any] | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        if render_mode == "human":  # gymnasium's way to ask for a window: sumo-gui, through traci
            overrides = {**overrides, "gui": True, "backend": "traci"}
        elif render_mode is not None:
            raise ValueError(f"unsupported render_mode {render_mode!r}; use 'human' (sumo-gui) or None")
        if config is None or isinstance(config, dict):
            config = EnvConfig.from_dict({**(config or {}), **overrides})
        elif overrides:
            config = EnvConfig.from_dict({**_init_fields(config), **overrides})
        self.config = config
        self.scenario = config.scenario_config
        self.render_mode = "human" if config.gui else None
        self.v_max = self.scenario.ego_max_speed
        self.beta = self.scenario.ego_accel
        self.dt = self.scenario.step_length
        low, high = observation.bounds(config.observation, self.scenario.lanes)
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._sim = sumo.Simulation(config.backend, gui=config.gui)
        self._files: scenario.ScenarioFiles | None = None
        self._tc: Any = None
        self._ego_present = False
        self._step = 0
        self._speed_cmd = 0.0
        self._dims: dict[str, tuple[float, float]] = {}
        self._lane_paths: list[_Path] = []
        self._entry_arc = 0.0
        self._crossings: list[float] = []
        self._zones: list[ConflictZone] = []
        self._depart_pos = 0.0
        self._sumo_seed = -1
        #: The ego and the vehicles within sensor range at the last snapshot (see _snapshot).
        self._ego: dict[int, Any] = {}
        self._near: dict[str, _Seen] = {}
        self._snap_at = -1
        self._snap_time = -1.0
        self._sim_time = 0.0
        #: What replays this episode: (state, SUMO seed, extra steps, insertion steps) and every speed
        #: command since the ego's first observation (see _replay).
        self._episode: tuple[int, int, int, int] = (0, 0, 0, 0)
        self._commands: list[float] = []
        #: How many decisions were observed by replaying the episode (see _end_early); 0 in practice.
        self.replays = 0
        self._prev_lane = ""
        self._prev_lane_pos = 0.0
        self._cleared = False
        self._episode_over = False
        self._exit_length = math.inf
        self._errors: tuple[type[BaseException], ...] = ()
        self._reach_cache: dict[str, _Reach] = {}
        #: The vehicles read after every sub-step of the current decision (see _candidates).
        self._cands: dict[str, _Reach] = {}
        self._lane_infos: dict[str, _LaneInfo] = {}
        self._lane_graph = _LaneGraph({}, {}, {})
        self._scale = 1.0
        #: The vehicle types of every vehicle in the simulation since its last load (see _use_types).
        self._types_in_use: set[str] = set()
        self._far_is_far = False
        self._near_vars: list[int] = []

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode (see the module docstring for how seeds map to traffic)."""
        super().reset(seed=seed)
        try:
            k = self._load()
            extra = int(
                self.np_random.integers(0, max(1, round(self.scenario.state_offset_window / self.dt)))
            )
            for _ in range(extra):
                self._sim.step()
            inserted = self._insert_ego()
            self._episode = (k, self._sumo_seed, extra, inserted)
        except sumo.error_types() as exc:
            raise sumo.SumoError(f"SUMO failed during reset: {exc}") from None
        self._step = 0
        self._cleared = False
        self._episode_over = False
        return self.observe(), self._info(collision=False, source=None, ended=False)

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Apply one acceleration decision for ``decision_period`` seconds."""
        if not self._ego_present or self._episode_over:
            raise RuntimeError("step() called before reset() or after the episode ended; call reset() first")
        accel = self._check_action(action)
        try:
            source = self._simulate(accel)
        except sumo.error_types() as exc:
            self._ego_present = False
            raise sumo.SumoError(f"SUMO failed during step: {exc}") from None
        self._step += 1
        collision = source in COLLISION_SOURCES
        obs = self.observe()
        terminated = source is not None  # a collision, or the ego reached the end of its route
        truncated = not terminated and self._step >= self.config.max_steps
        reward = self._reward(collision)
        info = self._info(
            collision=collision, source=source if collision else None, ended=terminated or truncated
        )
        self._episode_over = terminated or truncated
        if collision:
            self._remove_ego()
        return obs, reward, terminated, truncated, info

    def resample_future(self, sumo_seed: int) -> None:
        """Keep the simulation as it is now and redraw its future from ``sumo_seed``.

        The present state (every vehicle's position, speed and route, the ego's too) is saved and loaded
        again under a SUMO reloaded with another seed, so what SUMO draws from here on (arrivals, the
        drivers' imperfection σ) is new. What it is for: measuring how much of an outcome was already
        decided now (the hindsight oracle's causal value, ``bench/oracle_causal_value.py``). The episode
        continues with the same step count and ego command; it can no longer be replayed (``_replay``).
        """
        if not self._ego_present or self._episode_over:
            raise RuntimeError("resample_future() needs an episode in progress; call reset() first")
        assert self._files is not None
        path = self._files.states / f".fork.{os.getpid()}.sbx"
        try:
            self._sim.simulation.saveState(str(path))
            self._start(sumo_seed)
            self._sim.simulation.loadState(str(path))
            self._control_ego()
            self._sim.vehicle.setSpeed(EGO_ID, self._speed_cmd)
        except sumo.error_types() as exc:
            raise sumo.SumoError(f"SUMO failed while resampling the future: {exc}") from None
        finally:
            path.unlink(missing_ok=True)
        self._ego_present = True
        self._sumo_seed = sumo_seed
        self._episode = (-1, sumo_seed, 0, 0)  # no warm state replays it (see _replay)
        self._use_all_types()

    def close(self) -> None:
        """Stop SUMO."""
        self._sim.close()
        self._ego_present = False

    def render(self) -> None:
        """The GUI (``gui=True``, traci backend) renders itself while the simulation runs."""
        return None

    # ------------------------------------------------------------------ the step skeleton
    def _check_action(self, action: Any) -> float:
        arr = np.asarray(action, dtype=np.float64)
        if arr.size != 1:
            raise ValueError(f"action must hold one acceleration in [-1, 1], got shape {arr.shape}")
        a = float(arr.reshape(()))
        if not math.isfinite(a):
            raise ValueError(f"action must be finite, got {a}; check the policy for NaN outputs")
        return min(max(a, -1.0), 1.0)

    def _simulate(self, accel: float) -> str | None:
        """Run the sub-steps of one decision; return what ended the episode, or None.

        After every sub-step, in this order: SUMO's collision report (``"sumo"``), the ego gone from the
        simulation (``"arrived"`` at the end of its route, else ``"vanished"``), the footprint overlap test
        against every vehicle that can be near enough to overlap (``"footprint"``), and whether the ego
        is through the turn. What the decision then observes is the state after its last sub-step, or,
        when it ends early, after the last sub-step the ego was seen in one piece (the one before, on
        ``"sumo"``/``"arrived"``/``"vanished"``). See :meth:`_candidates` for which vehicles are read.
        """
        sim = self._sim
        vehicle, simulation = sim.vehicle, sim.simulation
        set_speed, get_position = vehicle.setSpeed, vehicle.getPosition
        get_lane, get_lane_position = vehicle.getLaneID, vehicle.getLanePosition
        colliding, step = simulation.getCollidingVehiclesNumber, sim.step
        departed, arrived = simulation.getDepartedNumber, simulation.getArrivedNumber
        errors = self._errors
        box, clear_distance = self.config.collision_radius, self.config.clear_distance
        reaches, lane_infos = self._reaches, self._lane_infos
        missing: list[str] = []
        cands = self._cands = self._candidates()
        commands = self._commands
        n = self.config.substeps
        dv = accel * self.beta * self.dt
        cmd = self._speed_cmd
        for i in range(n):
            cmd = min(max(cmd + dv, 0.0), self.v_max)
            set_speed(EGO_ID, cmd)
            step()
            commands.append(cmd)
            self._speed_cmd = cmd
            if colliding() > 0 and self._ego_collided():
                return self._end_early("sumo")
            try:
                ex, ey = get_position(EGO_ID)
                lane = get_lane(EGO_ID)
                lane_pos = get_lane_position(EGO_ID)
            except errors:
                if EGO_ID in vehicle.getIDList():
                    raise
                # The ego left the simulation.
                info = self._lane_info(self._prev_lane)
                reach_end = self._exit_length - self.v_max * self.dt - 1.0
                on_exit = info.edge == EGO_OUT and self._prev_lane_pos >= reach_end
                return self._end_early("arrived" if on_exit else "vanished")
            if arrived() > 0:
                for vid in simulation.getArrivedIDList():
                    cands.pop(vid, None)
            if departed() > 0:
                for vid in simulation.getDepartedIDList():
                    type_id = vehicle.getTypeID(vid)
                    if type_id not in self._types_in_use:
                        self._use_types([type_id])
                    if vid != EGO_ID:
                        cands[vid] = reaches(type_id)
            near: list[str] = []
            ego_angle: float | None = None
            for vid, r in cands.items():
                try:
                    x, y = get_position(vid)
                except errors:  # gone without arriving: removed from outside the env
                    missing.append(vid)
                    continue
                dx, dy = x - ex, y - ey
                d2 = dx * dx + dy * dy
                if d2 > r.near2:
                    continue
                near.append(vid)
                if d2 > r.hit2 or abs(dx) > box or abs(dy) > box:
                    continue
                if ego_angle is None:
                    ego_angle = vehicle.getAngle(EGO_ID)
                if self._overlaps((ex, ey), ego_angle, vid, (x, y)):
                    self._snapshot()
                    self._sim_time = float(simulation.getTime())
                    return "footprint"
            if missing:
                for vid in missing:
                    del cands[vid]
                missing.clear()
            info = lane_infos.get(lane) or self._lane_info(lane)
            if info.edge == EGO_OUT and lane_pos >= clear_distance:
                self._cleared = True
            self._prev_lane, self._prev_lane_pos = lane, lane_pos
            if i == n - 1 or (
                self._danger(info, lane_pos, min(max(cmd + dv, 0.0), self.v_max), near, get_lane)
            ):
                self._snapshot()  # the observation, or the state a collision in the next sub-step needs
        self._sim_time = float(simulation.getTime())
        return None

    def _ego_collided(self) -> bool:
        return any(EGO_ID in (c.collider, c.victim) for c in self._sim.simulation.getCollisions())

    def _end_early(self, source: str) -> str:
        """The decision ends in the sub-step just simulated; observe the one before it (see _simulate)."""
        self._sim_time = float(self._sim.simulation.getTime())
        if self._snap_at != len(self._commands) - 1:
            self._replay(len(self._commands) - 1)
        return source

    def _overlaps(self, ego_front: geometry.Point, ego_angle: float, vid: str, front: geometry.Point) -> bool:
        vehicle = self._sim.vehicle
        length, width = self._dims_of(vehicle.getTypeID(vid))
        ego_box = geometry.footprint(ego_front, ego_angle, self.scenario.ego_length, self.scenario.ego_width)
        other = geometry.footprint(front, vehicle.getAngle(vid), length, width)
        return geometry.rectangles_overlap(ego_box, other)

    def _danger(
        self, info: _LaneInfo, lane_pos: float, next_speed: float, near: list[str], get_lane: Any
    ) -> bool:
        """Whether SUMO could report a collision of the ego, or the ego leave its route, in the next step.

        Then the state is read now, so that a decision ending in the next sub-step can observe it (see
        :meth:`_simulate`). SUMO detects collisions lane by lane: between consecutive vehicles on one
        lane (counting a vehicle's back on the lanes behind its front), and, on junction-internal lanes,
        between vehicles on mutually foe lanes. So while the ego stays fully on one normal lane during the
        next step (its back on it, its front not reaching its end), only a vehicle that can be on that
        lane after the step can collide with it: one on the same edge (it may change lanes), on a lane
        leading into it, or on one it leads to. ``near`` holds every vehicle within reach of a collision
        in one step (:meth:`_reaches`). If the test is ever wrong, :meth:`_end_early` replays the episode.
        """
        length = self.scenario.ego_length
        if lane_pos + next_speed * self.dt + 1.0 >= info.length:  # entering the next lane, or arriving
            return True
        if not near:
            return False
        if info.internal or lane_pos < length + 1.0:
            return True
        related = info.related
        return any(get_lane(vid) in related for vid in near)

    def _reward(self, collision: bool) -> float:
        """Eq. (10): r = v/v_max − c(s, a)."""
        return self._last_speed / self.v_max - (1.0 if collision else 0.0)

    def _info(self, *, collision: bool, source: str | None, ended: bool) -> dict[str, Any]:
        return {
            "collision": collision,
            "collision_source": source,
            "cleared": self._cleared and not collision,
            "success": ended and self._cleared and not collision,
            "speed": self._last_speed,
            "sim_time": self._sim_time,
            "step": self._step,
            "sumo_seed": self._sumo_seed,
        }

    @property
    def _last_speed(self) -> float:
        return float(self._ego.get(self._tc.VAR_SPEED, 0.0)) if self._ego else 0.0

    # ------------------------------------------------------------------ observation
    def observe(self) -> np.ndarray:
        """The observation of the current state (the layout is in :mod:`robustdrive.envs.observation`)."""
        tc = self._tc
        ego = self._ego
        ex, ey = ego[tc.VAR_POSITION]
        me = VehicleState(ex, ey, ego[tc.VAR_ANGLE], ego[tc.VAR_SPEED])
        feats = observation.paper_features(me, self._near.values(), self.v_max)
        cars = observation.CARS_PER_LANE[self.config.observation]
        if cars:
            s_ego = self._depart_pos + ego[tc.VAR_DISTANCE]
            feats += observation.extended_features(self._entry_arc - s_ego, self.lane_approaches(), cars)
        return np.asarray(feats, dtype=np.float32)

    def vehicle_positions(self) -> dict[str, tuple[float, float]]:
        """Positions (m) of the ego (``EGO_ID``) and every vehicle in sensor range at the last step."""
        out = {vid: (v.x, v.y) for vid, v in self._near.items()}
        if self._ego:
            x, y = self._ego[self._tc.VAR_POSITION]
            out[EGO_ID] = (x, y)
        return dict(sorted(out.items()))

    def lane_approaches(self) -> list[list[Approach]]:
        """Per oncoming lane (0 = rightmost): every car within sensor range not yet past the ego's path.

        Sorted nearest first. A car stays relevant until its rear has left the stretch of its lane that
        the ego's footprint covers (see :class:`ConflictZone`). The extended observation shows the first
        car of each lane; privileged scripted drivers read the whole list.
        """
        lanes: list[list[Approach]] = [[] for _ in self._lane_paths]
        for v in self._near.values():
            for i, path in enumerate(self._lane_paths):
                off = path.offsets.get(v.lane)
                if off is None:
                    continue
                d = self._crossings[i] - (off + v.lane_position)
                length = self._dims_of(v.type)[0]
                if d > -(self._zones[i].lane_to + length):
                    lanes[i].append(Approach(d, v.speed, length))
        for cars in lanes:
            cars.sort(key=lambda a: a.distance)
        return lanes

    def _snapshot(self) -> None:
        """Read the ego and every vehicle within sensor range (what the observation shows) now.

        A 200 m context subscription on the ego, taken and dropped at once: SUMO evaluates it when it
        is made, and does not again at every later step. So these are exactly the vehicles, variables
        and order (by id) that a permanent subscription, read after this step, gave.
        """
        tc = self._tc
        vehicle = self._sim.vehicle
        domain, reach = tc.CMD_GET_VEHICLE_VARIABLE, observation.SENSOR_RANGE
        vehicle.subscribeContext(EGO_ID, domain, reach, self._near_vars)
        seen = vehicle.getContextSubscriptionResults(EGO_ID)
        vehicle.unsubscribeContext(EGO_ID, domain, reach)
        p, a, v, lane, lp, t = self._near_vars
        e = seen[EGO_ID]  # the ego is within 0 m of itself
        self._ego = {
            p: e[p], a: e[a], v: e[v], tc.VAR_ROAD_ID: vehicle.getRoadID(EGO_ID), lp: e[lp],
            tc.VAR_DISTANCE: vehicle.getDistance(EGO_ID),
        }  # fmt: skip
        self._near = {
            vid: _Seen(r[p][0], r[p][1], r[a], r[v], r[lane], r[lp], r[t])
            for vid, r in seen.items()
            if vid != EGO_ID
        }
        self._snap_at = len(self._commands)
        self._snap_time = self._sim.simulation.getTime()

    def _candidates(self) -> dict[str, _Reach]:
        """Every vehicle that can come within reach of the ego (:meth:`_reaches`) during the next decision.

        Why this is all of them: in a decision of T seconds the ego's front moves at most v_max·T along
        its lanes, another vehicle's at most its type's maximum speed times T (SUMO caps every speed
        there) plus a sideways jump of at most the edge's width (a lane change), and a point on a lane
        moves at most ``scale`` (a lane's shape length over its length, ≈ 1) times its lane position.
        So a vehicle farther than ``_Reach.decision`` at the start cannot get nearer than its reach. The
        vehicles are those of the last :meth:`_snapshot`, which is the current state (every decision ends
        with one), and a vehicle beyond sensor range cannot get near (``_far_is_far``, checked for every
        vehicle type in the simulation: all vehicles' at the episode's start, then each one departing);
        vehicles inserted during the decision join as they depart.
        """
        if self._sim.simulation.getTime() != self._snap_time:  # SUMO was stepped outside step()
            self._snapshot()
            self._use_all_types()
        ex, ey = self._ego[self._tc.VAR_POSITION]
        reaches = self._reaches
        if not self._far_is_far:
            vehicle = self._sim.vehicle
            return {vid: reaches(vehicle.getTypeID(vid)) for vid in vehicle.getIDList() if vid != EGO_ID}
        out: dict[str, _Reach] = {}
        for vid, v in self._near.items():
            r = reaches(v.type)
            dx, dy = v.x - ex, v.y - ey
            if dx * dx + dy * dy <= r.decision2:
                out[vid] = r
        return out

    def _use_all_types(self) -> None:
        vehicle = self._sim.vehicle
        self._use_types([vehicle.getTypeID(vid) for vid in vehicle.getIDList()])

    def _use_types(self, type_ids: list[str]) -> None:
        """Note vehicle types present in the simulation; decide whether sensor range bounds the candidates."""
        self._types_in_use.update(type_ids)
        limit = observation.SENSOR_RANGE
        self._far_is_far = all(self._reaches(t).decision < limit for t in self._types_in_use)

    def _reaches(self, type_id: str) -> _Reach:
        """How near (to the ego's front) a vehicle of this type must be to matter; see :class:`_Reach`."""
        r = self._reach_cache.get(type_id)
        if r is None:
            sc = self.scenario
            length, width = self._dims_of(type_id)
            speed = self._sim.vehicletype.getMaxSpeed(type_id)
            # Every point of a footprint lies within hypot(length, width / 2) of its front (SUMO's position).
            hit = math.hypot(sc.ego_length, sc.ego_width / 2) + math.hypot(length, width / 2) + 0.01
            # A SUMO collision in the next step: both outlines (along curved lanes: within length + width/2
            # of the front), one step of both at full speed, a lane change; doubled where cheap.
            move = (self.v_max + speed) * self._scale
            sumo_ = (sc.ego_length + sc.ego_width / 2) + (length + width / 2)
            sumo_ += 2 * move * self.dt + 2 * sc.lane_width + 2.0
            near = max(hit, sumo_)
            decision = near + move * self.config.decision_period + (sc.lanes - 1) * sc.lane_width + 5.0
            r = _Reach(hit * hit, near * near, decision * decision, decision)
            self._reach_cache[type_id] = r
        return r

    def _lane_info(self, lane: str) -> _LaneInfo:
        """Edge, length and the lanes a vehicle must be on to meet the ego on ``lane`` (see _danger)."""
        info = self._lane_infos.get(lane)
        if info is None:
            lane_api = self._sim.lane
            edge = lane_api.getEdgeID(lane)
            graph = self._lane_graph
            related = {m for m, e in graph.edge.items() if e == edge}
            for m in list(related):
                for links in (graph.succ, graph.pred):  # through the junction's internal lanes, both ways
                    todo = list(links.get(m, ()))
                    while todo:
                        nxt = todo.pop()
                        if nxt not in related:
                            related.add(nxt)
                            if nxt.startswith(":"):
                                todo.extend(links.get(nxt, ()))
            info = _LaneInfo(edge, lane_api.getLength(lane), lane.startswith(":"), frozenset(related))
            self._lane_infos[lane] = info
        return info

    # ------------------------------------------------------------------ SUMO plumbing
    def _sumo_args(self, seed: int) -> list[str]:
        assert self._files is not None
        return [
            "-n", str(self._files.net),
            "-r", str(self._files.routes),
            "--step-length", f"{self.dt}",
            "--seed", str(seed),
            "--collision.check-junctions", "true",
            "--collision.action", "remove",
            "--collision.mingap-factor", "0",
            "--time-to-teleport", "-1",
            "--max-depart-delay", "5",
            "--xml-validation", "never",
            "--no-step-log", "true",
            "--no-warnings", "true",
            "--duration-log.disable", "true",
            "--save-state.rng", "false",
        ]  # fmt: skip

    def _load(self) -> int:
        """Reload SUMO with a seed from ``np_random`` and restore a warmed-up state drawn from the pool.

        ``load(--seed X)`` reseeds SUMO's random streams and the state (saved without its RNG) restores
        the vehicles, so (X, state) fixes the episode exactly. States are saved without RNG on purpose:
        SUMO records a stream's draws since the process started, so a state built after other
        simulations in the same process carried other counts and replayed differently — the same seed
        gave different episodes depending on which process had built the cache. States are built once
        (``warmup`` seconds of traffic from SUMO seed k) and cached beside the scenario's files.
        """
        if self._files is None:
            self._files = scenario.build_scenario(self.scenario, sumo.binary("netconvert"), sumo.version())
        k = int(self.np_random.integers(0, self.scenario.state_pool_size))
        self._sumo_seed = int(self.np_random.integers(0, 2**31 - 1))
        state = self._files.states / f"warm_{k}.sbx"
        if not state.is_file():
            self._start(k)
            for _ in range(round(self.scenario.warmup / self.dt)):
                self._sim.step()
            state.parent.mkdir(parents=True, exist_ok=True)
            tmp = state.with_name(f".{state.name}.{os.getpid()}.tmp.sbx")
            self._sim.simulation.saveState(str(tmp))
            os.replace(tmp, state)
        self._start(self._sumo_seed)
        self._sim.simulation.loadState(str(state))
        return k

    def _start(self, seed: int) -> None:
        first = not self._sim.running
        self._sim.start(self._sumo_args(seed))
        if first:
            self._tc = tc = self._sim.constants
            self._errors = sumo.error_types()
            near = ("VAR_POSITION", "VAR_ANGLE", "VAR_SPEED", "VAR_LANE_ID", "VAR_LANEPOSITION", "VAR_TYPE")
            self._near_vars = [getattr(tc, name) for name in near]
            self._read_geometry()
        self._ego_present = False
        self._dims.clear()
        self._reach_cache.clear()
        self._types_in_use.clear()
        self._far_is_far = False

    def _insert_ego(self) -> int:
        """Insert the ego, take its first snapshot; return the steps SUMO took to insert it."""
        vehicle = self._sim.vehicle
        self._add_ego()
        # A car already on the ego's arm can block the insertion for a while (SUMO keeps it pending
        # until the car behind could still brake for it); give it INSERT_WAIT seconds.
        waited = 0
        while waited < round(INSERT_WAIT / self.dt):
            waited += 1
            self._sim.step()
            if EGO_ID in vehicle.getIDList():
                break
        else:
            vehicle.remove(EGO_ID)
            raise EgoInsertionError(
                f"SUMO did not insert the ego at {self.scenario.ego_start_distance} m before the stop line "
                f"within {INSERT_WAIT} s (blocked or invalid depart); check ego_start_distance and the "
                "traffic on the ego's arm"
            )
        self._control_ego()
        self._sim.step()  # the first observed state
        self._ego_present = True
        self._speed_cmd = 0.0
        self._commands = []
        if self._first_check() is not None:
            raise EgoInsertionError(
                "the ego collided at insertion; check the scenario's traffic near its start"
            )
        return waited

    def _add_ego(self) -> None:
        lane = self.scenario.lanes - 1
        self._sim.vehicle.add(
            EGO_ID, EGO_ROUTE, typeID=EGO_TYPE, depart="now", departLane=str(lane),
            departPos=f"{self._depart_pos:.3f}", departSpeed="0",
        )  # fmt: skip

    def _control_ego(self) -> None:
        vehicle = self._sim.vehicle
        vehicle.setSpeedMode(EGO_ID, 0)
        vehicle.setLaneChangeMode(EGO_ID, 0)
        vehicle.setSpeed(EGO_ID, 0.0)

    def _first_check(self) -> str | None:
        """The checks of :meth:`_simulate` on the state the episode starts from (all vehicles in range)."""
        self._sim_time = float(self._sim.simulation.getTime())
        if self._sim.simulation.getCollidingVehiclesNumber() > 0 and self._ego_collided():
            return "sumo"
        if EGO_ID not in self._sim.vehicle.getIDList():
            return "vanished"
        self._snapshot()
        self._use_all_types()
        tc = self._tc
        ego = self._ego
        ex, ey = ego[tc.VAR_POSITION]
        reach = self.config.collision_radius
        ego_box: tuple[geometry.Point, ...] | None = None
        for v in self._near.values():
            if abs(v.x - ex) > reach or abs(v.y - ey) > reach:
                continue
            if ego_box is None:
                ego_box = geometry.footprint((ex, ey), ego[tc.VAR_ANGLE], self.scenario.ego_length,
                                             self.scenario.ego_width)  # fmt: skip
            ol, ow = self._dims_of(v.type)
            if geometry.rectangles_overlap(ego_box, geometry.footprint((v.x, v.y), v.angle, ol, ow)):
                return "footprint"
        road, lane_pos = ego[tc.VAR_ROAD_ID], ego[tc.VAR_LANEPOSITION]
        if road == EGO_OUT and lane_pos >= self.config.clear_distance:
            self._cleared = True
        self._prev_lane, self._prev_lane_pos = self._sim.vehicle.getLaneID(EGO_ID), lane_pos
        return None

    def _replay(self, target: int) -> None:
        """Re-simulate this episode to ``target`` sub-steps after its first observation and snapshot it.

        The fallback of :meth:`_end_early` when the state before a collision was not read (``_danger``
        said no collision could come): reload the episode's state and SUMO seed, redo its extra wait and
        the ego's insertion, and replay the speed commands. Exact unless something outside the env
        changed the simulation during the episode.
        """
        self.replays += 1
        log.debug("replaying %d sub-steps of the episode to observe the step before its end", target)
        assert self._files is not None
        k, sumo_seed, extra, inserted = self._episode
        if k < 0:
            raise RuntimeError("an episode whose future was resampled cannot be replayed")
        sim = self._sim
        sim.start(self._sumo_args(sumo_seed))
        sim.simulation.loadState(str(self._files.states / f"warm_{k}.sbx"))
        for _ in range(extra):
            sim.step()
        self._add_ego()
        for _ in range(inserted):
            sim.step()
        self._control_ego()
        sim.step()
        for cmd in self._commands[:target]:
            sim.vehicle.setSpeed(EGO_ID, cmd)
            sim.step()
        commands, self._commands = self._commands, self._commands[:target]
        self._snapshot()
        self._commands = commands

    def _remove_ego(self) -> None:
        vehicle = self._sim.vehicle
        if EGO_ID in vehicle.getIDList():
            vehicle.remove(EGO_ID)
            self._sim.step()  # the ID is free again after the removal takes effect
        self._ego_present = False

    def _dims_of(self, type_id: str) -> tuple[float, float]:
        dims = self._dims.get(type_id)
        if dims is None:
            vt = self._sim.vehicletype
            dims = (vt.getLength(type_id), vt.getWidth(type_id))
            self._dims[type_id] = dims
        return dims

    def _lane_path(self, start_lane: str, target_edge: str) -> _Path:
        """Follow ``start_lane``'s link to ``target_edge`` through the junction's internal lanes."""
        lane_api = self._sim.lane
        lanes = [start_lane]
        while not lanes[-1].startswith(f"{target_edge}_"):
            current = lanes[-1]
            # A normal lane: take the link into the target edge. An internal lane: its only successor.
            # Either way go through the link's internal ("via") lane when it has one.
            links = [
                (link[0], link[4])  # (approached lane, via internal lane)
                for link in lane_api.getLinks(current)
                if current.startswith(":") or link[0].startswith(f"{target_edge}_")
            ]
            if not links or len(lanes) > 10:
                raise sumo.SumoError(f"no connection from lane {start_lane} to edge {target_edge} in the net")
            approached, via = links[0]
            lanes.append(via if via and via != current else approached)
        offsets: dict[str, float] = {}
        points: list[geometry.Point] = []
        arcs: list[float] = []
        acc = 0.0
        for lane in lanes:
            shape = [tuple(p) for p in lane_api.getShape(lane)]
            length = lane_api.getLength(lane)
            shape_len = geometry.polyline_length(shape) or 1.0
            offsets[lane] = acc
            s = 0.0
            for j, p in enumerate(shape):
                if j > 0:
                    s += math.dist(shape[j - 1], p)
                if points and j == 0 and math.dist(points[-1], p) < 1e-6:
                    continue
                points.append((float(p[0]), float(p[1])))
                arcs.append(acc + s * length / shape_len)
            acc += length
        return _Path(lanes, offsets, points, arcs)

    def _read_geometry(self) -> None:
        """Conflict points of the ego's path with each oncoming lane, and the lane graph, from the net."""
        self._read_lane_graph()
        lanes = self.scenario.lanes
        ego_path = self._lane_path(f"{EGO_IN}_{lanes - 1}", EGO_OUT)
        self._lane_paths = [self._lane_path(f"{ONCOMING_IN}_{i}", "S_out") for i in range(lanes)]
        self._crossings = []
        self._zones = []
        for path in self._lane_paths:
            hit = geometry.first_crossing(ego_path.points, path.points)
            zone = geometry.swept_conflict(
                ego_path.points, path.points, self.scenario.lane_width / 2,
                self.scenario.ego_length, self.scenario.ego_width,
            )  # fmt: skip
            if hit is None or zone is None:
                raise sumo.SumoError(
                    "the ego's left turn does not cross an oncoming lane; check the scenario net"
                )
            crossing = path.arc_of_shape_position(hit[1])
            self._crossings.append(crossing)
            first, last, lo, hi = zone
            self._zones.append(
                ConflictZone(
                    enter=ego_path.arc_of_shape_position(first),
                    leave=ego_path.arc_of_shape_position(last),
                    lane_from=path.arc_of_shape_position(lo) - crossing,
                    lane_to=path.arc_of_shape_position(hi) - crossing,
                )
            )
        # The conflict area starts where the ego's footprint first touches an oncoming lane.
        self._entry_arc = min(z.enter for z in self._zones)
        self._exit_length = self._sim.lane.getLength(ego_path.lanes[-1])
        approach_len = self._sim.lane.getLength(f"{EGO_IN}_{lanes - 1}")
        self._depart_pos = approach_len - self.scenario.ego_start_distance

    def _read_lane_graph(self) -> None:
        """Every lane's edge and links (through internal lanes), and the largest shape-to-length ratio."""
        lane_api = self._sim.lane
        edge: dict[str, str] = {}
        succ: dict[str, list[str]] = {}
        pred: dict[str, list[str]] = {}
        scale = 1.0
        for lane in lane_api.getIDList():
            edge[lane] = lane_api.getEdgeID(lane)
            for link in lane_api.getLinks(lane):
                nxt = link[4] if link[4] and link[4] != lane else link[0]  # via the internal lane, if any
                succ.setdefault(lane, []).append(nxt)
                pred.setdefault(nxt, []).append(lane)
            shape = [tuple(p) for p in lane_api.getShape(lane)]
            scale = max(scale, geometry.polyline_length(shape) / max(lane_api.getLength(lane), 1e-9))
        self._lane_graph = _LaneGraph(edge, succ, pred)
        self._lane_infos.clear()
        self._scale = scale * 1.01

    @property
    def conflict_zones(self) -> list[ConflictZone]:
        """Per oncoming lane (0 = rightmost): where the ego's footprint overlaps it (see ConflictZone)."""
        return list(self._zones)

    @property
    def entry_arc(self) -> float:
        """Arc (m from the start of the ego's route) of its front when it first touches an oncoming lane."""
        return self._entry_arc


def _init_fields(config: EnvConfig) -> dict[str, Any]:
    return {f.name: getattr(config, f.name) for f in dataclasses.fields(config) if f.init}
