"""Calibration: driver lookup, row keys, the resumable job loop and the Markdown table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from robustdrive import calibration
from robustdrive.calibration import Row, calibrate, drive, make_driver, markdown_table
from robustdrive.envs.drivers import AlwaysGoDriver, GapAcceptingDriver, RandomDriver


def fake_result(row: Row, sr: float) -> dict:
    est = {"value": sr, "std": 0.1, "low": max(0.0, sr - 0.1), "high": min(1.0, sr + 0.1), "n": row.episodes}
    return {
        "scenario": row.scenario,
        "arrival_probability": row.arrival_probability,
        "driver": row.driver,
        "episodes": row.episodes,
        "seed": row.seed,
        "metrics": {
            "SR": est,
            "CR": {**est, "value": 1 - sr},
            "timeout": {**est, "value": 0.0},
            "AS": {**est, "value": 12.34, "std": 1.5},
            "AR": {**est, "value": 20.0},
        },
    }


def test_make_driver_by_name(env) -> None:
    env.reset(seed=0)
    assert isinstance(make_driver("always-go", env), AlwaysGoDriver)
    rnd = make_driver("random", env, seed=4)
    assert isinstance(rnd, RandomDriver)
    np.testing.assert_array_equal(rnd.act(None), RandomDriver(np.random.default_rng(4)).act(None))
    cautious = make_driver("cautious", env)
    assert isinstance(cautious, GapAcceptingDriver) and cautious.env is env
    with pytest.raises(ValueError, match=r"unknown driver 'reckless'.*always-go"):
        make_driver("reckless", env)


def test_row_key_is_stable_and_covers_every_field() -> None:
    fields = {
        "scenario": "default",
        "arrival_probability": 0.5,
        "driver": "cautious",
        "episodes": 200,
        "seed": 0,
    }
    row = Row(**fields)
    assert row.key() == Row(**fields).key()
    others = [
        Row(**{**fields, "scenario": "yield"}),
        Row(**{**fields, "arrival_probability": 0.3}),
        Row(**{**fields, "driver": "always-go"}),
        Row(**{**fields, "episodes": 100}),
        Row(**{**fields, "seed": 1}),
    ]
    assert len({row.key(), *(o.key() for o in others)}) == 6


def test_calibrate_resumes_from_finished_rows_without_running_them(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    rows = [
        Row(scenario="default", arrival_probability=p, driver=d, episodes=5, seed=0)
        for p in (0.3, 0.5)
        for d in ("always-go", "cautious")
    ]
    for i, row in enumerate(rows):
        (tmp_path / f"{row.key()}.json").write_text(json.dumps(fake_result(row, 0.1 * i)))

    def no_pool(*args, **kwargs):
        raise AssertionError("finished rows must not be run again")

    monkeypatch.setattr(calibration, "ProcessPoolExecutor", no_pool)
    called = []
    results = calibrate(
        tmp_path, presets=("default",), probabilities=(0.3, 0.5), drivers=("always-go", "cautious"),
        episodes=5, seed=0, on_row=lambda *a: called.append(a),
    )  # fmt: skip
    assert [(r["arrival_probability"], r["driver"]) for r in results] == [
        (r.arrival_probability, r.driver) for r in rows
    ]
    assert [r["metrics"]["SR"]["value"] for r in results] == pytest.approx([0.0, 0.1, 0.2, 0.3])
    assert called == []


def test_markdown_table_has_one_table_per_preset() -> None:
    results = [
        fake_result(
            Row(scenario="default", arrival_probability=0.5, driver="always-go", episodes=10, seed=0), sr=0.6
        ),
        fake_result(
            Row(scenario="yield", arrival_probability=0.3, driver="cautious", episodes=10, seed=0), sr=0.9
        ),
    ]
    table = markdown_table(results)
    assert "### `default`" in table and "### `yield`" in table
    assert table.index("### `default`") < table.index("always-go") < table.index("### `yield`")
    rows = [line for line in table.splitlines() if line.startswith("| 0.")]
    assert rows[0] == "| 0.5 | always-go | 0.60 [0.50, 0.70] | 0.40 [0.50, 0.70] | 0.00 | 12.3 ± 1.5 | 10 |"
    assert rows[1].startswith("| 0.3 | cautious | 0.90 [0.80, 1.00] |")


def test_drive_runs_seeded_episodes_in_sumo(always_go_episodes) -> None:
    result = drive("default", "always-go", episodes=3, seed=0, observation="paper")
    assert (result["scenario"], result["driver"], result["episodes"], result["seed"]) == (
        "default", "always-go", 3, 0,
    )  # fmt: skip
    m = result["metrics"]
    assert all(m[k]["n"] == 3 for k in ("SR", "CR", "timeout", "AS", "AR"))
    expected_collisions = sum(always_go_episodes[s].collided for s in range(3))
    assert m["CR"]["value"] == pytest.approx(expected_collisions / 3)
    assert sum(result["collision_sources"].values()) == expected_collisions
    json.dumps(result)  # JSON-safe


def test_drive_overrides_the_arrival_probability() -> None:
    result = drive("default", "always-go", episodes=1, arrival_probability=0.0)
    assert result["arrival_probability"] == 0.0
    assert result["metrics"]["CR"]["value"] == 0.0  # no oncoming traffic, nothing to hit
    assert result["metrics"]["SR"]["value"] == 1.0
