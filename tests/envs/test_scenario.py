"""Scenario configs, presets, YAML loading, the cache key and the netconvert build cache."""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from robustdrive.envs import PRESETS, ScenarioConfig, VehicleType, load_scenario, scenario, sumo
from robustdrive.envs.scenario import EGO_ROUTE, EGO_TYPE, build_scenario, cache_root


# ------------------------------------------------------------------------------------------- presets
@pytest.mark.parametrize(("preset", "p"), [("default", 0.5), ("flow1", 0.3), ("flow2", 0.7), ("yield", 0.5)])
def test_presets_load_with_their_arrival_probability(preset: str, p: float) -> None:
    config = load_scenario(preset)
    assert config.name == preset
    assert config.arrival_probability == pytest.approx(p)
    # everything else is the shared FNI-RL geometry
    assert config.lanes == 3 and config.lane_width == pytest.approx(3.2)
    assert config.major_arm_length == pytest.approx(486.4)


@pytest.mark.parametrize("preset", ["default", "flow1", "flow2"])
def test_paper_presets_start_the_ego_at_the_fni_rl_distance(preset: str) -> None:
    assert load_scenario(preset).ego_start_distance == pytest.approx(186.4)


def test_yield_preset_starts_the_ego_close_to_the_stop_line() -> None:
    # Close enough that the ego reaches the conflict area before it could time a gap by speed alone
    # (60 m in the first version of the preset, 30 m since the lane-keeping change).
    start = load_scenario("yield").ego_start_distance
    assert 0 < start <= 60.0
    assert start < load_scenario("default").ego_start_distance


def test_preset_list_is_complete() -> None:
    assert set(PRESETS) == {"default", "flow1", "flow2", "yield"}


def test_load_scenario_accepts_configs_dicts_and_yaml_files(tmp_path: Path) -> None:
    config = ScenarioConfig(arrival_probability=0.2)
    assert load_scenario(config) is config
    assert load_scenario({"arrival_probability": 0.2}) == config
    path = tmp_path / "mine.yaml"
    path.write_text("name: mine\narrival_probability: 0.25\nlanes: 2\n")
    loaded = load_scenario(path)
    assert (loaded.name, loaded.arrival_probability, loaded.lanes) == ("mine", 0.25, 2)
    assert load_scenario(str(path)) == loaded
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert load_scenario(empty) == ScenarioConfig()


def test_unknown_preset_is_refused_listing_the_presets() -> None:
    with pytest.raises(ValueError, match=r"unknown scenario 'nope'.*default, flow1, flow2, yield"):
        load_scenario("nope")


def test_broken_yaml_is_refused_in_one_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("name: broken\narrival_probability: [0.5\nlanes: 3\n")
    with pytest.raises(ValueError, match="is not valid YAML") as err:
        load_scenario(path)
    assert "\n" not in str(err.value)
    assert err.value.__cause__ is None


def test_yaml_that_is_not_a_mapping_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "list.yaml"
    path.write_text("- 0.5\n- 0.7\n")
    with pytest.raises(ValueError, match="must be a YAML mapping"):
        load_scenario(path)


def test_yaml_with_unknown_key_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "typo.yaml"
    path.write_text("arival_probability: 0.5\n")
    with pytest.raises(ValueError, match=r"unknown scenario config keys \['arival_probability'\]"):
        load_scenario(path)


# ---------------------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"arrival_probability": 1.01}, "arrival_probability must be in"),
        ({"arrival_probability": -0.1}, "arrival_probability must be in"),
        ({"other_flow_probability": 2.0}, "other_flow_probability must be in"),
        ({"lanes": 0}, "lanes must be >= 1"),
        ({"step_length": 0.0}, "step_length must be in"),
        ({"step_length": 2.0}, "step_length must be in"),
        ({"ego_start_distance": 0.0}, "ego_start_distance must be > 0"),
        ({"warmup": -1.0}, "warmup must be >= 0"),
        ({"state_pool_size": 0}, "state_pool_size must be >= 1"),
        ({"state_offset_window": -1.0}, "state_offset_window must be >= 0"),
        ({"background_types": ()}, "background_types needs at least one type"),
    ],
)
def test_invalid_values_are_refused_naming_the_field(changes: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ScenarioConfig(**changes)
    with pytest.raises(ValueError, match=message):
        ScenarioConfig().replace(**changes)


def test_all_invalid_fields_are_reported_together() -> None:
    with pytest.raises(ValueError, match=r"lanes must be >= 1; warmup must be >= 0"):
        ScenarioConfig(lanes=0, warmup=-5.0)


def test_unknown_vehicle_type_key_is_refused() -> None:
    with pytest.raises(ValueError, match=r"unknown background vehicle type keys \['colour'\]"):
        ScenarioConfig.from_dict({"background_types": [{"id": "car", "colour": "red"}]})


def test_dict_round_trip_keeps_every_field() -> None:
    config = ScenarioConfig(
        name="two-types",
        arrival_probability=0.4,
        background_types=(VehicleType(id="car", share=0.75), VehicleType(id="truck", length=8.0, share=0.25)),
    )
    data = json.loads(json.dumps(config.to_dict()))  # JSON-safe
    assert ScenarioConfig.from_dict(data) == config


# ----------------------------------------------------------------------------------------- cache key
def test_cache_key_is_stable_and_ignores_the_name() -> None:
    a = ScenarioConfig(name="a")
    key = a.cache_key("1.28.0")
    assert len(key) == 16 and all(c in "0123456789abcdef" for c in key)
    assert a.cache_key("1.28.0") == key
    assert ScenarioConfig(name="b").cache_key("1.28.0") == key
    assert ScenarioConfig.from_dict(a.to_dict()).cache_key("1.28.0") == key


@pytest.mark.parametrize(
    "changes",
    [
        {"arrival_probability": 0.51},
        {"lanes": 2},
        {"ego_start_distance": 60.0},
        {"warmup": 49.0},
        {"step_length": 0.05},
        {"background_types": (VehicleType(length=4.5),)},
    ],
)
def test_cache_key_changes_with_any_simulation_field(changes: dict) -> None:
    base = ScenarioConfig()
    assert base.replace(**changes).cache_key("1.28.0") != base.cache_key("1.28.0")


def test_cache_key_changes_with_sumo_version_and_format(monkeypatch: pytest.MonkeyPatch) -> None:
    config = ScenarioConfig()
    key = config.cache_key("1.28.0")
    assert config.cache_key("1.29.0") != key
    monkeypatch.setattr(scenario, "FORMAT_VERSION", scenario.FORMAT_VERSION + 1)
    assert config.cache_key("1.28.0") != key


def test_cache_root_follows_the_environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("ROBUSTDRIVE_CACHE", str(tmp_path))
    assert cache_root() == tmp_path
    monkeypatch.delenv("ROBUSTDRIVE_CACHE")
    assert cache_root() == Path.home() / ".cache" / "robustdrive"


def test_session_cache_is_private(robustdrive_cache: Path) -> None:
    assert cache_root() == Path(robustdrive_cache)
    assert Path(os.environ["ROBUSTDRIVE_CACHE"]) != Path.home() / ".cache" / "robustdrive"


# --------------------------------------------------------------------------------------------- build
def test_build_scenario_builds_once_and_then_reuses_the_cache(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = ScenarioConfig(name="cached", arrival_probability=0.42)
    netconvert, version = sumo.binary("netconvert"), sumo.version()
    files = build_scenario(config, netconvert=netconvert, sumo_version=version, root=tmp_path)
    assert files.directory == tmp_path / "scenarios" / config.cache_key(version)
    assert files.net.is_file() and files.routes.is_file()
    assert files.states == files.directory / "states"
    saved = json.loads((files.directory / "scenario.json").read_text())
    assert saved == json.loads(json.dumps(config.to_dict()))
    assert [p.name for p in (tmp_path / "scenarios").iterdir()] == [files.directory.name]  # no temp dirs
    mtimes = (files.net.stat().st_mtime_ns, files.routes.stat().st_mtime_ns)

    def no_netconvert(*args, **kwargs):
        raise AssertionError("netconvert ran again although the scenario is cached")

    monkeypatch.setattr(scenario.subprocess, "run", no_netconvert)
    again = build_scenario(
        config.replace(name="same-but-renamed"), netconvert=netconvert, sumo_version=version, root=tmp_path
    )
    assert again == files
    assert (files.net.stat().st_mtime_ns, files.routes.stat().st_mtime_ns) == mtimes


def test_build_scenario_reports_a_failing_netconvert_and_leaves_no_cache(tmp_path: Path) -> None:
    fake = tmp_path / "netconvert"
    fake.write_text("#!/bin/sh\necho 'Error: something is wrong with the edges' >&2\nexit 1\n")
    fake.chmod(0o755)
    root = tmp_path / "cache"
    with pytest.raises(RuntimeError, match=r"netconvert failed .*something is wrong with the edges"):
        build_scenario(ScenarioConfig(), netconvert=str(fake), sumo_version="1.28.0", root=root)
    assert list((root / "scenarios").iterdir()) == []


def test_built_net_routes_the_ego_left_from_its_leftmost_lane(tmp_path: Path) -> None:
    config = ScenarioConfig()
    files = build_scenario(
        config, netconvert=sumo.binary("netconvert"), sumo_version=sumo.version(), root=tmp_path
    )
    net = ET.parse(files.net).getroot()
    assert net.find("junction[@id='J']").get("type") == "priority"
    left = [c for c in net.findall("connection") if c.get("from") == "S_in" and c.get("to") == "W_out"]
    assert [(c.get("fromLane"), c.get("toLane")) for c in left] == [("2", "1")]
    assert {e.get("id") for e in net.findall("edge") if not e.get("id").startswith(":")} == {
        f"{arm}_{d}" for arm in "NSWE" for d in ("in", "out")
    }


# ------------------------------------------------------------------------------------ generated files
def test_routes_split_the_arrival_probability_between_types_and_ignore_the_ego() -> None:
    config = ScenarioConfig(
        arrival_probability=0.6,
        background_types=(VehicleType(id="car", share=0.75), VehicleType(id="truck", length=8.0, share=0.25)),
    )
    root = ET.fromstring(scenario._routes_xml(config))
    vtypes = {v.get("id"): v for v in root.findall("vType")}
    assert set(vtypes) == {EGO_TYPE, "car", "truck"}
    assert float(vtypes[EGO_TYPE].get("maxSpeed")) == config.ego_max_speed
    assert float(vtypes["truck"].get("length")) == 8.0
    routes = {r.get("id"): r.get("edges") for r in root.findall("route")}
    assert routes[EGO_ROUTE] == "S_in W_out"
    flows = {f.get("id"): f for f in root.findall("flow")}
    assert float(flows["oncoming_car"].get("probability")) == pytest.approx(0.45)
    assert float(flows["oncoming_truck"].get("probability")) == pytest.approx(0.15)
    assert flows["oncoming_car"].get("route") == "r_NS"
    for flow in flows.values():
        params = {p.get("key"): p.get("value") for p in flow.findall("param")}
        assert params == {"junctionModel.ignoreTypes": EGO_TYPE}
    others = [f for f in flows if f.startswith("other_")]
    assert len(others) == 10  # 12 movements minus the oncoming one and the ego's own
    assert all(float(flows[f].get("probability")) == pytest.approx(0.001) for f in others)


def test_routes_without_other_traffic() -> None:
    root = ET.fromstring(scenario._routes_xml(ScenarioConfig(other_flow_probability=0.0)))
    assert [f.get("id") for f in root.findall("flow")] == ["oncoming_car"]


def test_one_lane_connections() -> None:
    root = ET.fromstring(scenario._connections_xml(ScenarioConfig(lanes=1)))
    left = [c for c in root.findall("connection") if c.get("to") == "W_out"]
    assert [(c.get("fromLane"), c.get("toLane")) for c in left] == [("0", "0")]
