"""The unprotected-left-turn scenario: config, presets, and the SUMO files built from them.

The geometry follows the public FNI-RL scenario the paper used (one four-arm junction, 3 lanes a
direction of 3.2 m, the ego's arm 186.4 m, the major arms 486.4 m) with two honest changes recorded in
``../shared/SUMO-NOTES.md``: the junction is a ``priority`` junction (N–S major) instead of
``unregulated`` (which never registers junction collisions), and every background flow carries
``junctionModel.ignoreTypes`` for the ego type so that oncoming cars do not brake for an ego that cuts
in front of them (otherwise the ego cannot be hit).

Files are generated with netconvert (found through sumolib) into a cache directory keyed by a hash
of the config, the SUMO version and this module's format version, so repeated runs do not rebuild.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import yaml

from robustdrive.config import check_keys
from robustdrive.io import stable_hash

log = logging.getLogger(__name__)

#: Bump when the generated files change for the same config, so old caches are not reused.
FORMAT_VERSION = 4

EGO_TYPE = "ego"
EGO_ID = "ego"
EGO_ROUTE = "r_ego"
JUNCTION = "J"

#: Edge ids: arm ``X`` has ``X_in`` (towards the junction) and ``X_out`` (away from it).
EGO_IN, EGO_OUT = "S_in", "W_out"
ONCOMING_IN, ONCOMING_OUT = "N_in", "S_out"


@dataclass(frozen=True)
class VehicleType:
    """A background vehicle type (SUMO ``vType``); ``share`` splits the arrival probability between types."""

    id: str = "car"
    #: Maximum acceleration (m/s²).
    accel: float = 1.0
    #: Comfortable deceleration (m/s²).
    decel: float = 1.6
    #: Krauss driver imperfection in [0, 1].
    sigma: float = 0.1
    #: Maximum speed (m/s).
    max_speed: float = 14.0
    #: Length (m); SUMO's position is the front bumper.
    length: float = 4.0
    #: Width (m).
    width: float = 1.8
    #: Fraction of the oncoming arrival probability p given to this type.
    share: float = 1.0
    #: LC2013 eagerness to return to the right lane (``lcKeepRight``); 0 keeps cars on their lane.
    keep_right: float = 1.0


@dataclass(frozen=True)
class ScenarioConfig:
    """Everything that determines the SUMO network, the routes and the traffic of an episode."""

    #: Preset name, for logs and run folders only (not part of the cache key).
    name: str = "custom"
    #: Probability that an oncoming car arrives in each second (the paper's p).
    arrival_probability: float = 0.5
    #: Lanes per direction on every arm.
    lanes: int = 3
    #: Lane width (m).
    lane_width: float = 3.2
    #: Speed limit of the arms (m/s); background cars are limited by their own max speed.
    speed_limit: float = 30.0
    #: Distance from the ego's front bumper at departure to the stop line (m); it departs from rest.
    ego_start_distance: float = 186.4
    #: Length of the oncoming (north) arm and of the ego's exit (west) arm (m).
    major_arm_length: float = 486.4
    #: Length of the other arms (m).
    minor_arm_length: float = 186.4
    #: Ego length (m).
    ego_length: float = 5.0
    #: Ego width (m).
    ego_width: float = 1.8
    #: Ego maximum speed v_max (m/s), also the speed clip of the MDP.
    ego_max_speed: float = 15.0
    #: Ego maximum acceleration and deceleration β (m/s²).
    ego_accel: float = 7.6
    #: Oncoming background vehicle types.
    background_types: tuple[VehicleType, ...] = (VehicleType(),)
    #: Arrival probability per second of each other movement (FNI-RL keeps a trickle of 0.001).
    other_flow_probability: float = 0.001
    #: SUMO simulation step (s): the collision check runs at this resolution.
    step_length: float = 0.1
    #: Simulated seconds of traffic before the ego is inserted.
    warmup: float = 50.0
    #: Number of warmed-up SUMO states an episode is drawn from (one SUMO seed each).
    state_pool_size: int = 1024
    #: An episode also waits a seeded extra time in [0, state_offset_window) s before inserting the ego.
    state_offset_window: float = 5.0

    def __post_init__(self) -> None:
        checks = {
            "arrival_probability must be in [0, 1]": 0.0 <= self.arrival_probability <= 1.0,
            "other_flow_probability must be in [0, 1]": 0.0 <= self.other_flow_probability <= 1.0,
            "lanes must be >= 1": self.lanes >= 1,
            "step_length must be in (0, 1]": 0.0 < self.step_length <= 1.0,
            "ego_start_distance must be > 0 and shorter than the ego's arm": (
                0.0 < self.ego_start_distance < self.ego_arm_length
            ),
            "warmup must be >= 0": self.warmup >= 0.0,
            "state_pool_size must be >= 1": self.state_pool_size >= 1,
            "state_offset_window must be >= 0": self.state_offset_window >= 0.0,
            "background_types needs at least one type": len(self.background_types) > 0,
        }
        failed = [msg for msg, ok in checks.items() if not ok]
        if failed:
            raise ValueError(f"invalid scenario config: {'; '.join(failed)}")

    @property
    def ego_arm_length(self) -> float:
        """Long enough for the ego's start, its own length and the part of the arm the junction takes."""
        return max(self.minor_arm_length, self.ego_start_distance + self.ego_length + 30.0)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ScenarioConfig:
        """Build from plain data (YAML), failing loudly on unknown keys."""
        check_keys(cls, data, "scenario config")
        data = dict(data)
        if "background_types" in data:
            data["background_types"] = tuple(_vehicle_type(t) for t in data["background_types"])
        return cls(**data)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON/YAML-safe) of every field."""
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> ScenarioConfig:
        """A copy with some fields changed (validated like the original)."""
        return dataclasses.replace(self, **changes)

    def cache_key(self, sumo_version: str) -> str:
        """Hash of every field that shapes the simulation, the SUMO version and the file format."""
        data = self.to_dict()
        data.pop("name")
        return stable_hash({"config": data, "sumo": sumo_version, "format": FORMAT_VERSION})


def _vehicle_type(data: Any) -> VehicleType:
    if isinstance(data, VehicleType):
        return data
    check_keys(VehicleType, data, "background vehicle type")
    return VehicleType(**data)


PRESETS = ("default", "flow1", "flow2", "yield")


def load_scenario(spec: str | os.PathLike[str] | ScenarioConfig | dict[str, Any]) -> ScenarioConfig:
    """A scenario from a preset name (default, flow1, flow2, yield), a YAML path, a dict or a config."""
    if isinstance(spec, ScenarioConfig):
        return spec
    if isinstance(spec, dict):
        return ScenarioConfig.from_dict(spec)
    text: str
    path = Path(spec)
    if str(spec) in PRESETS:
        text = resources.files("robustdrive.configs").joinpath(f"scenario/{spec}.yaml").read_text()
    elif path.is_file():
        text = path.read_text()
    else:
        raise ValueError(
            f"unknown scenario {str(spec)!r}: give a preset ({', '.join(PRESETS)}) or a YAML file"
        )
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"scenario {str(spec)!r} is not valid YAML: {exc}".splitlines()[0]) from None
    if not isinstance(data, dict):
        raise ValueError(f"scenario {str(spec)!r} must be a YAML mapping of config keys")
    return ScenarioConfig.from_dict(data)


@dataclass(frozen=True)
class ScenarioFiles:
    """Paths of a built scenario."""

    directory: Path
    net: Path
    routes: Path
    states: Path = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "states", self.directory / "states")


def cache_root() -> Path:
    """``$ROBUSTDRIVE_CACHE`` or ``~/.cache/robustdrive``."""
    env = os.environ.get("ROBUSTDRIVE_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "robustdrive"


def build_scenario(
    config: ScenarioConfig, netconvert: str, sumo_version: str, root: Path | None = None
) -> ScenarioFiles:
    """Write net and routes for ``config`` into its cache directory, unless they are there already."""
    directory = (root or cache_root()) / "scenarios" / config.cache_key(sumo_version)
    files = ScenarioFiles(directory, directory / "net.net.xml", directory / "routes.rou.xml")
    if files.net.is_file() and files.routes.is_file():
        return files
    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".build-", dir=directory.parent))
    try:
        (tmp / "nodes.nod.xml").write_text(_nodes_xml(config))
        (tmp / "edges.edg.xml").write_text(_edges_xml(config))
        (tmp / "connections.con.xml").write_text(_connections_xml(config))
        cmd = [
            netconvert,
            "--node-files", str(tmp / "nodes.nod.xml"),
            "--edge-files", str(tmp / "edges.edg.xml"),
            "--connection-files", str(tmp / "connections.con.xml"),
            "--output-file", str(tmp / "net.net.xml"),
            "--offset.disable-normalization", "true",
            "--no-turnarounds", "true",
            "--junctions.corner-detail", "5",
            "--junctions.limit-turn-speed", "5.5",
            "--rectangular-lane-cut", "false",
            "--no-warnings", "true",
        ]  # fmt: skip
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0 or not (tmp / "net.net.xml").is_file():
            detail = (proc.stderr or proc.stdout).strip().splitlines()
            raise RuntimeError(
                f"netconvert failed building scenario {config.name!r}: "
                f"{detail[-1] if detail else 'no output'}; check the scenario config"
            )
        (tmp / "routes.rou.xml").write_text(_routes_xml(config))
        (tmp / "scenario.json").write_text(json.dumps(config.to_dict(), indent=2, sort_keys=True))
        try:
            tmp.rename(directory)
        except OSError:  # another process built it first: keep theirs
            if not (files.net.is_file() and files.routes.is_file()):
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    log.info("built scenario %s into %s", config.name, directory)
    return files


def _nodes_xml(c: ScenarioConfig) -> str:
    nodes = {
        JUNCTION: (0.0, 0.0, "priority"),
        "S": (0.0, -c.ego_arm_length, "dead_end"),
        "N": (0.0, c.major_arm_length, "dead_end"),
        "W": (-c.major_arm_length, 0.0, "dead_end"),
        "E": (c.minor_arm_length, 0.0, "dead_end"),
    }
    rows = "\n".join(
        f'  <node id="{n}" x="{x:.2f}" y="{y:.2f}" type="{t}"/>' for n, (x, y, t) in nodes.items()
    )
    return f"<nodes>\n{rows}\n</nodes>\n"


def _edges_xml(c: ScenarioConfig) -> str:
    # N–S is the major road (priority 20), E–W the minor one (priority 1): the ego's left turn S→W
    # is a minor link that must yield to oncoming N→S traffic.
    edges = []
    for arm, prio in (("S", 20), ("N", 20), ("W", 1), ("E", 1)):
        edges.append((f"{arm}_in", arm, JUNCTION, prio))
        edges.append((f"{arm}_out", JUNCTION, arm, prio))
    rows = "\n".join(
        f'  <edge id="{e}" from="{a}" to="{b}" priority="{p}" numLanes="{c.lanes}" '
        f'speed="{c.speed_limit:.2f}" width="{c.lane_width:.2f}"/>'
        for e, a, b, p in edges
    )
    return f"<edges>\n{rows}\n</edges>\n"


def _connections_xml(c: ScenarioConfig) -> str:
    # Force the ego's left turn from the leftmost lane onto the exit's lane 1 (or 0 on a one-lane road),
    # so its route and the conflict geometry do not depend on netconvert's lane choice. Once one
    # connection of an edge is given netconvert computes none of the others, so all of S_in's are listed.
    left = c.lanes - 1
    rows = [f'  <connection from="{EGO_IN}" to="{EGO_OUT}" fromLane="{left}" toLane="{min(1, left)}"/>']
    rows += [
        f'  <connection from="{EGO_IN}" to="N_out" fromLane="{i}" toLane="{i}"/>' for i in range(c.lanes)
    ]
    rows.append(f'  <connection from="{EGO_IN}" to="E_out" fromLane="0" toLane="0"/>')
    return "<connections>\n" + "\n".join(rows) + "\n</connections>\n"


def _routes_xml(c: ScenarioConfig) -> str:
    ignore = f'<param key="junctionModel.ignoreTypes" value="{EGO_TYPE}"/>'
    lines = ["<routes>"]
    lines.append(
        f'  <vType id="{EGO_TYPE}" vClass="passenger" length="{c.ego_length}" width="{c.ego_width}" '
        f'accel="{c.ego_accel}" decel="{c.ego_accel}" emergencyDecel="{max(9.0, c.ego_accel)}" '
        f'maxSpeed="{c.ego_max_speed}" sigma="0" minGap="2.5" speedFactor="1" '
        f'laneChangeModel="LC2013" color="red"/>'
    )
    for t in c.background_types:
        lines.append(
            f'  <vType id={quoteattr(t.id)} vClass="passenger" length="{t.length}" width="{t.width}" '
            f'accel="{t.accel}" decel="{t.decel}" sigma="{t.sigma}" maxSpeed="{t.max_speed}" '
            f'laneChangeModel="LC2013" lcKeepRight="{t.keep_right}" carFollowModel="Krauss"/>'
        )
    lines.append(f'  <route id="{EGO_ROUTE}" edges="{EGO_IN} {EGO_OUT}"/>')
    movements = [("N", "S")] + [
        (a, b) for a in "NSWE" for b in "NSWE" if a != b and (a, b) not in {("N", "S"), ("S", "W")}
    ]
    for a, b in movements:
        lines.append(f'  <route id="r_{a}{b}" edges="{a}_in {b}_out"/>')
    flows: list[tuple[str, str, str, float]] = [
        (f"oncoming_{t.id}", t.id, "r_NS", c.arrival_probability * t.share) for t in c.background_types
    ]
    if c.other_flow_probability > 0:
        first = c.background_types[0].id
        flows += [(f"other_{a}{b}", first, f"r_{a}{b}", c.other_flow_probability) for a, b in movements[1:]]
    for fid, vtype, route, prob in flows:
        if prob <= 0:
            continue
        lines.append(
            f'  <flow id={quoteattr(fid)} type={quoteattr(vtype)} route="{route}" begin="0" end="1e9" '
            f'probability="{min(prob, 1.0):.6f}" departLane="random" departSpeed="max">{ignore}</flow>'
        )
    lines.append("</routes>")
    return "\n".join(lines) + "\n"
