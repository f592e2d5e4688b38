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
reload, ~15 ms an episode, but it is not reproducible: some SUMO random streams survive ``load`` and
are not in a saved state, so the continued traffic depended on what the process had simulated before.)
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
from dataclasses import dataclass, field
from typing import Any, SupportsFloat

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
        self._ego: dict[int, Any] = {}
        self._near: dict[str, dict[int, Any]] = {}
        self._cleared = False
        self._episode_over = False
        self._exit_length = math.inf

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode (see the module docstring for how seeds map to traffic)."""
        super().reset(seed=seed)
        try:
            self._load()
            extra = int(
                self.np_random.integers(0, max(1, round(self.scenario.state_offset_window / self.dt)))
            )
            for _ in range(extra):
                self._sim.step()
            self._insert_ego()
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
        """Run the sub-steps of one decision; return what ended the episode (see ``_check``), or None."""
        tc = self._tc
        vehicle = self._sim.vehicle
        for _ in range(self.config.substeps):
            self._speed_cmd = min(max(self._speed_cmd + accel * self.beta * self.dt, 0.0), self.v_max)
            vehicle.setSpeed(EGO_ID, self._speed_cmd)
            self._sim.step()
            source = self._check(tc)
            if source is not None:
                return source
        return None

    def _check(self, tc: Any) -> str | None:
        """After one sub-step: a collision source (SUMO's report, the ego vanished, a footprint
        overlap), ``"arrived"`` if the ego drove off the end of its route, or None."""
        sim = self._sim
        if sim.simulation.getCollidingVehiclesNumber() > 0:
            for c in sim.simulation.getCollisions():
                if EGO_ID in (c.collider, c.victim):
                    return "sumo"
        ego = sim.vehicle.getSubscriptionResults(EGO_ID)
        if not ego:
            last = self._ego
            reach_end = self._exit_length - self.v_max * self.dt - 1.0
            if last and last[tc.VAR_ROAD_ID] == EGO_OUT and last[tc.VAR_LANEPOSITION] >= reach_end:
                return "arrived"
            return "vanished"
        self._ego = ego
        self._near = sim.vehicle.getContextSubscriptionResults(EGO_ID) or {}
        ex, ey = ego[tc.VAR_POSITION]
        length, width = self.scenario.ego_length, self.scenario.ego_width
        reach = self.config.collision_radius
        ego_box: tuple[geometry.Point, ...] | None = None
        for vid, v in self._near.items():
            if vid == EGO_ID:
                continue
            x, y = v[tc.VAR_POSITION]
            if abs(x - ex) > reach or abs(y - ey) > reach:
                continue
            if ego_box is None:
                ego_box = geometry.footprint((ex, ey), ego[tc.VAR_ANGLE], length, width)
            ol, ow = self._dims_of(v[tc.VAR_TYPE])
            if geometry.rectangles_overlap(ego_box, geometry.footprint((x, y), v[tc.VAR_ANGLE], ol, ow)):
                return "footprint"
        if ego[tc.VAR_ROAD_ID] == EGO_OUT and ego[tc.VAR_LANEPOSITION] >= self.config.clear_distance:
            self._cleared = True
        return None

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
            "sim_time": float(self._sim.simulation.getTime()),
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
        others = [
            VehicleState(v[tc.VAR_POSITION][0], v[tc.VAR_POSITION][1], v[tc.VAR_ANGLE], v[tc.VAR_SPEED])
            for vid, v in self._near.items()
            if vid != EGO_ID
        ]
        feats = observation.paper_features(me, others, self.v_max)
        cars = observation.CARS_PER_LANE[self.config.observation]
        if cars:
            s_ego = self._depart_pos + ego[tc.VAR_DISTANCE]
            feats += observation.extended_features(self._entry_arc - s_ego, self.lane_approaches(), cars)
        return np.asarray(feats, dtype=np.float32)

    def vehicle_positions(self) -> dict[str, tuple[float, float]]:
        """Positions (m) of the ego (``EGO_ID``) and every vehicle in sensor range at the last step."""
        tc = self._tc
        out = {vid: tuple(v[tc.VAR_POSITION]) for vid, v in self._near.items()}
        if self._ego:
            out[EGO_ID] = tuple(self._ego[tc.VAR_POSITION])
        return out

    def lane_approaches(self) -> list[list[Approach]]:
        """Per oncoming lane (0 = rightmost): every car within sensor range not yet past the ego's path.

        Sorted nearest first. A car stays relevant until its rear has left the stretch of its lane that
        the ego's footprint covers (see :class:`ConflictZone`). The extended observation shows the first
        car of each lane; privileged scripted drivers read the whole list.
        """
        tc = self._tc
        lanes: list[list[Approach]] = [[] for _ in self._lane_paths]
        for vid, v in self._near.items():
            if vid == EGO_ID:
                continue
            lane = v[tc.VAR_LANE_ID]
            for i, path in enumerate(self._lane_paths):
                off = path.offsets.get(lane)
                if off is None:
                    continue
                d = self._crossings[i] - (off + v[tc.VAR_LANEPOSITION])
                length = self._dims_of(v[tc.VAR_TYPE])[0]
                if d > -(self._zones[i].lane_to + length):
                    lanes[i].append(Approach(d, v[tc.VAR_SPEED], length))
        for cars in lanes:
            cars.sort(key=lambda a: a.distance)
        return lanes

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

    def _load(self) -> None:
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

    def _start(self, seed: int) -> None:
        first = not self._sim.running
        self._sim.start(self._sumo_args(seed))
        if first:
            self._tc = self._sim.constants
            self._read_geometry()
        self._ego_present = False
        self._dims.clear()

    def _insert_ego(self) -> None:
        tc = self._tc
        vehicle = self._sim.vehicle
        lane = self.scenario.lanes - 1
        vehicle.add(
            EGO_ID, EGO_ROUTE, typeID=EGO_TYPE, depart="now", departLane=str(lane),
            departPos=f"{self._depart_pos:.3f}", departSpeed="0",
        )  # fmt: skip
        # A car already on the ego's arm can block the insertion for a while (SUMO keeps it pending
        # until the car behind could still brake for it); give it INSERT_WAIT seconds.
        for _ in range(round(INSERT_WAIT / self.dt)):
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
        vehicle.setSpeedMode(EGO_ID, 0)
        vehicle.setLaneChangeMode(EGO_ID, 0)
        vehicle.setSpeed(EGO_ID, 0.0)
        vars_ = [
            tc.VAR_POSITION,
            tc.VAR_ANGLE,
            tc.VAR_SPEED,
            tc.VAR_ROAD_ID,
            tc.VAR_LANEPOSITION,
            tc.VAR_DISTANCE,
        ]
        vehicle.subscribe(EGO_ID, vars_)
        vehicle.subscribeContext(
            EGO_ID, tc.CMD_GET_VEHICLE_VARIABLE, observation.SENSOR_RANGE,
            [tc.VAR_POSITION, tc.VAR_ANGLE, tc.VAR_SPEED, tc.VAR_LANE_ID, tc.VAR_LANEPOSITION, tc.VAR_TYPE],
        )  # fmt: skip
        self._sim.step()  # subscriptions deliver results from the next step on
        self._ego_present = True
        self._speed_cmd = 0.0
        if self._check(tc) is not None:
            raise EgoInsertionError(
                "the ego collided at insertion; check the scenario's traffic near its start"
            )

    def _remove_ego(self) -> None:
        vehicle = self._sim.vehicle
        if EGO_ID in vehicle.getIDList():
            vehicle.unsubscribeContext(EGO_ID, self._tc.CMD_GET_VEHICLE_VARIABLE, observation.SENSOR_RANGE)
            vehicle.unsubscribe(EGO_ID)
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
        """Conflict points of the ego's path with each oncoming lane, from the loaded net."""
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
