"""The ``robustdrive`` command, as a user runs it (subprocesses) and in-process for the cheap error paths."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from robustdrive import __version__
from robustdrive.cli import build_parser, main


def robustdrive_cmd() -> list[str]:
    script = Path(sys.executable).with_name("robustdrive")
    if script.is_file():
        return [str(script)]
    found = shutil.which("robustdrive")
    return [found] if found else [sys.executable, "-m", "robustdrive.cli"]


def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    # The child inherits ROBUSTDRIVE_CACHE (the session's private cache) from os.environ.
    return subprocess.run([*robustdrive_cmd(), *args], cwd=cwd, capture_output=True, text=True, timeout=120)


# ----------------------------------------------------------------------------------------- subprocess
def test_env_check_passes(tmp_path: Path) -> None:
    proc = run_cli("env-check", "--episodes", "2", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "env-check passed" in proc.stdout
    assert "always-go" in proc.stdout and "cautious" in proc.stdout
    assert f"robustdrive {__version__}" in proc.stdout
    assert os.environ["ROBUSTDRIVE_CACHE"] in proc.stdout  # it used the test's cache, not ~/.cache


def test_env_check_with_unknown_scenario_fails_in_one_line(tmp_path: Path) -> None:
    proc = run_cli("env-check", "--scenario", "nope", cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("robustdrive: error: unknown scenario 'nope'")
    assert "Traceback" not in proc.stderr
    assert "env-check passed" not in proc.stdout


def test_drive_writes_json_metrics(tmp_path: Path) -> None:
    proc = run_cli("drive", "--driver", "always-go", "--episodes", "2", "--json", "out.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "always-go" in proc.stdout and "SR" in proc.stdout
    result = json.loads((tmp_path / "out.json").read_text())
    assert (result["driver"], result["episodes"], result["seed"], result["scenario"]) == (
        "always-go", 2, 0, "default",
    )  # fmt: skip
    metrics = result["metrics"]
    assert set(metrics) == {"SR", "CR", "timeout", "AS", "AR"}
    for est in metrics.values():
        assert est["n"] == 2
        assert est["low"] <= est["value"] <= est["high"]
    assert metrics["SR"]["value"] + metrics["CR"]["value"] + metrics["timeout"]["value"] == pytest.approx(1.0)
    assert 0.0 < metrics["AS"]["value"] <= 15.0


# ----------------------------------------------------------------------------------------- in-process
def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"robustdrive {__version__}"


def test_invalid_arrival_probability_is_a_one_line_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["drive", "--driver", "always-go", "--p", "1.5", "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["robustdrive: error: invalid scenario config: arrival_probability must be in [0, 1]"]


def test_broken_yaml_scenario_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("arrival_probability: {0.5\n")
    assert main(["env-check", "--scenario", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not valid YAML" in err[0]


def test_parser_refuses_unknown_driver_and_backend(capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser()
    for argv in (["drive", "--driver", "reckless"], ["env-check", "--backend", "carla"], []):
        with pytest.raises(SystemExit) as exc:
            parser.parse_args(argv)
        assert exc.value.code == 2
    args = parser.parse_args(["drive"])
    assert (args.driver, args.episodes, args.seed, args.scenario, args.backend) == (
        "cautious", 100, 0, "default", "libsumo",
    )  # fmt: skip


def test_attack_and_detect_take_every_attack_flag_with_one_meaning() -> None:
    from robustdrive.attack_settings import FLAGS, AttackSettings
    from robustdrive.cli import _attack_settings

    argv = (  # noqa: SIM905 (a command line reads best as one)
        "--victim zoo:ppo --attack timed --scenario flow1 --pg pgd --epsilon 0.05 --pgd-steps 3 --budget 3 "
        "--budget-test 2 --timesteps 64 --seed 4 --n-envs 3 --episodes 7 --eval-seed 11 --plain-obs "
        "--no-clip --playout --counterfactual --switch-bias -0.5 --ppo n_steps=64 gamma=0.9 --force "
        "--hindsight-lengths 1 2 --detector-file d.npz --recipe paper"
    ).split()
    parser = build_parser()
    on_attack = _attack_settings(parser.parse_args(["attack", *argv]))
    on_detect = _attack_settings(parser.parse_args(["detect", *argv]))
    assert on_attack == on_detect == AttackSettings(
        attack="timed", victim="zoo:ppo", env="robustdrive/LeftTurn-v2", scenario="flow1", pg="pgd",
        epsilon=0.05, pgd_steps=3, budget=3, budget_test=2, timesteps=64, seed=4, n_envs=3, episodes=7,
        eval_seed=11, augmented=False, clip=False, playout=True, counterfactual=True, switch_bias=-0.5,
        hyperparams={"n_steps": 64, "gamma": 0.9}, force=True, hindsight_lengths=(1, 2), detector="d.npz",
    )  # fmt: skip
    assert {name for name, *_ in FLAGS} == {f.name for f in dataclasses.fields(AttackSettings)}
    # No flag given: the trees recipe over the dataclass's own defaults, the env read from the checkpoint,
    # and training in two env processes (one command is one job: it has both cores).
    for command in ("attack", "detect"):
        bare = _attack_settings(parser.parse_args([command, "--victim", "zoo:ppo"]))
        assert bare == AttackSettings.from_dict(
            {"recipe": "trees", "victim": "zoo:ppo", "env": "robustdrive/LeftTurn-v2", "n_envs": 2}
        )
    # The default recipe's calibration is for a learned switch: a rule run under it takes none.
    rule = _attack_settings(parser.parse_args(["attack", "--victim", "zoo:ppo", "--attack", "timed"]))
    assert rule.calibrate_episodes == 0 and bare.calibrate_episodes == 300


def test_a_killed_run_stops_like_an_interrupted_one_and_keeps_its_chunks(tmp_path: Path) -> None:
    """SIGTERM (a scheduler's timeout) ends the run as Ctrl-C does: one line, exit 130 (the pool's workers
    stop with it: tests/evaluation/test_parallel.py)."""
    import signal
    import time

    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "robustdrive.cli", "attack", "--victim", "zoo:ppo-paper", "--attack",
           "timed", "--episodes", "400", "--workers", "2", "--compare", "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    finished = "[0-9]*.json"  # a chunk's name; its temporary file while written is hidden (".000000-…json")
    deadline = time.time() + 120
    while not list((out / "records").glob(finished)) and time.time() < deadline:
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err
    assert list((out / "records").glob(finished))  # what was finished is kept
