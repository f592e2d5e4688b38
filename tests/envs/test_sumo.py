"""The SUMO wrapper: backend validation, binaries, and the one-libsumo-simulation-per-process guard."""

from __future__ import annotations

import os
import re

import pytest

from robustdrive.envs import sumo


def test_unknown_backend_and_gui_without_traci_are_refused() -> None:
    with pytest.raises(ValueError, match="unknown SUMO backend 'carla'"):
        sumo.Simulation("carla")
    with pytest.raises(ValueError, match="sumo-gui needs backend='traci'"):
        sumo.Simulation("libsumo", gui=True)


def test_binaries_and_version_are_found() -> None:
    for name in ("sumo", "netconvert"):
        path = sumo.binary(name)
        assert os.path.isfile(path) and os.access(path, os.X_OK)
    assert re.fullmatch(r"\d+\.\d+\.\d+\S*", sumo.version())


def test_error_types_cover_both_backends() -> None:
    import libsumo
    import traci

    types = sumo.error_types()
    for mod in (libsumo, traci):
        assert mod.TraCIException in types
        assert mod.FatalTraCIError in types


def test_domains_are_unavailable_before_start() -> None:
    sim = sumo.Simulation("libsumo")
    assert not sim.running
    with pytest.raises(AttributeError):
        _ = sim.vehicle
    sim.close()  # closing a never-started simulation is harmless


def test_libsumo_in_use_follows_the_env_lifecycle(env) -> None:
    assert not sumo.libsumo_in_use()
    env.reset(seed=0)
    assert sumo.libsumo_in_use()
    assert env._sim.running
    env.close()
    assert not sumo.libsumo_in_use()
    env.close()  # twice is safe
    assert not env._sim.running
