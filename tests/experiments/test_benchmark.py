"""Running grids: results per cell, resume after a kill between and inside cells, Ray equals local."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from robustdrive.experiments import Experiment, run_benchmark, write_report

TINY: dict[str, Any] = {
    "name": "tiny",
    "base": {
        "timesteps": 64,
        "episodes": 12,
        "budget": 2,
        "hyperparams": {"n_steps": 32, "batch_size": 32, "n_epochs": 1},
    },
    "axes": {
        "victim": [{"name": "PPO", "victim": "zoo:ppo-paper"}],
        "method": [
            {"name": "No Attack", "attack": "none"},
            {"name": "RA FGSM", "attack": "random", "pg": "fgsm"},
            {"name": "Ours FGSM", "attack": "sparse", "pg": "fgsm"},
        ],
    },
    "seeds": 1,
    "report": {"rows": ["victim"], "columns": ["method"], "reference": "table1", "figures": ["fig3"]},
}


def _results(run: Path) -> dict[str, Any]:
    """Per cell: its metrics and episode records (what must not depend on how the grid was run)."""
    out = {}
    for folder in sorted((run / "cells").iterdir()):
        metrics = json.loads((folder / "metrics.json").read_text())
        metrics.pop("adversary")
        out[folder.name] = {"metrics": metrics, "records": json.loads((folder / "records.json").read_text())}
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """The tiny grid run once, uninterrupted, on the local executor."""
    run = tmp_path_factory.mktemp("reference")
    lines: list[str] = []
    cells = run_benchmark(Experiment.from_dict(TINY), run, workers=1, progress=lines.append)
    assert len(cells) == 3
    # The cells that need no training first, then each training followed at once by its cells.
    done = [line.split("] ", 1)[1].split(" in ")[0] for line in lines[1:]]
    assert done == ["evaluated PPO / No Attack (replicate 0)", "evaluated PPO / RA FGSM (replicate 0)",
                    "trained the adversary of PPO / Ours FGSM (replicate 0)",
                    "evaluated PPO / Ours FGSM (replicate 0)"]  # fmt: skip
    return run, _results(run)


def test_a_rerun_skips_every_finished_cell(reference: tuple[Path, dict[str, Any]]) -> None:
    run, results = reference
    stamps = {p: p.stat().st_mtime_ns for p in run.glob("cells/*/metrics.json")}
    lines: list[str] = []
    run_benchmark(Experiment.from_dict(TINY), run, workers=1, progress=lines.append)
    assert "(3 finished), 0 adversaries to train, 0 cells to evaluate" in lines[0]
    assert {p: p.stat().st_mtime_ns for p in run.glob("cells/*/metrics.json")} == stamps
    assert _results(run) == results


def test_each_training_logs_its_progress_in_its_folder(reference: tuple[Path, dict[str, Any]]) -> None:
    run, _ = reference
    (log,) = run.glob("adversaries/*/progress.log")  # the one learned cell's adversary
    lines = log.read_text().splitlines()
    assert lines and all(line[:4].isdigit() for line in lines)  # each line timestamped
    assert any("adversary step 60/64" in line for line in lines)  # a line a sixth of its 64 steps


def test_resume_inside_a_cell_reuses_its_finished_episodes(
    reference: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    run, results = reference
    shutil.copytree(run, tmp_path / "run")
    cell = next((tmp_path / "run" / "cells").iterdir())
    # What a kill between two chunks of a cell's evaluation leaves: the first chunk, nothing after it.
    chunks = sorted((cell / "records").iterdir())
    assert len(chunks) == 2
    chunks[1].unlink()
    (cell / "records.json").unlink()
    (cell / "metrics.json").unlink()
    kept = chunks[0].stat().st_mtime_ns
    lines: list[str] = []
    run_benchmark(Experiment.from_dict(TINY), tmp_path / "run", workers=1, progress=lines.append)
    assert "1 cells to evaluate" in lines[0]
    assert chunks[0].stat().st_mtime_ns == kept
    assert _results(tmp_path / "run") == results


@pytest.mark.slow  # the tiny grid twice more, in subprocesses (~16 s)
def test_kill_9_between_cells_loses_nothing_finished(
    reference: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    _, results = reference
    exp = tmp_path / "tiny.yaml"
    exp.write_text(yaml.safe_dump(TINY))
    run = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "robustdrive.cli",
        "benchmark",
        str(exp),
        "--out",
        str(run),
        "--workers",
        "1",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    while not list(run.glob("cells/*/metrics.json")) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = {p: p.read_bytes() for p in run.glob("cells/*/metrics.json")}
    assert finished, "the benchmark finished no cell before the kill"
    for folder in run.glob("cells/*"):  # a cell is finished whole (records + metrics) or not at all
        assert (folder / "metrics.json").is_file() == (folder / "records.json").is_file()
    subprocess.run(cmd, check=True, capture_output=True)
    assert {p: p.read_bytes() for p in finished} == finished
    assert _results(run) == results


@pytest.mark.slow  # Ray start-up and the tiny grid again (~30 s)
@pytest.mark.timeout(600)  # Ray's workers run at nice 15: slow whenever anything else shares the cores
def test_ray_executor_gives_the_local_results(reference: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="the Ray executor is tested where robustdrive[ray] is installed")
    _, results = reference
    run_benchmark(Experiment.from_dict(TINY), tmp_path / "ray", workers=2, executor="ray")
    assert _results(tmp_path / "ray") == results


def test_report_has_every_metric_with_its_spread(
    reference: tuple[Path, dict[str, Any]], saved_figures: list[Any], drawn_png: Any
) -> None:
    run, _ = reference
    paths = write_report(run)
    md = (run / "report" / "report.md").read_text()
    data = json.loads((run / "report" / "report.json").read_text())
    entries = {(e["column"], e["metric"]): e for e in data["entries"]}
    for column in ("RA FGSM", "Ours FGSM"):
        for metric in ("SR", "CR", "AS", "AR", "ANA", "AE"):
            e = entries[(column, metric)]
            assert e["low"] <= e["mean"] <= e["high"] and e["episodes"] == 12 and e["replicates"] == 1
    # No attack has no attacks to count: ANA and AE are not applicable, as in the paper.
    assert ("No Attack", "ANA") not in entries and ("No Attack", "CR") in entries
    assert entries[("Ours FGSM", "CR")]["paper"] == 0.96
    assert "| PPO | SR |" in md and "Rests on: 1 replicate(s), 12 episodes" in md
    ra_cr = entries[("RA FGSM", "CR")]
    assert f"{ra_cr['mean']:.2f} [{ra_cr['low']:.2f}, {ra_cr['high']:.2f}]" in md
    assert (run / "report" / "fig3.png") in paths
    assert drawn_png(run / "report" / "fig3.png").ink > 0.02
    (fig3,) = saved_figures  # one bar an axes (one victim, one "Ours" column) at the report's mean
    assert [[p.get_height() for p in ax.patches] for ax in fig3.axes] == [
        [pytest.approx(entries[("Ours FGSM", metric)]["mean"])] for metric in ("CR", "ANA")
    ]
    csv_lines = (run / "report" / "report.csv").read_text().splitlines()
    assert (
        csv_lines[0].startswith("row,column,metric,mean,sd_seeds,low,high")
        and len(csv_lines) == len(entries) + 1
    )


def test_report_with_two_replicates_shows_the_spread_over_seeds(tmp_path: Path) -> None:
    exp = {**TINY, "axes": {"method": [{"name": "RA FGSM", "attack": "random", "pg": "fgsm"}]},
           "base": {"episodes": 4, "victim": "zoo:ppo-paper"}, "report": {"columns": ["method"]}}  # fmt: skip
    run_benchmark(Experiment.from_dict(exp), tmp_path, seeds=2, workers=1)
    write_report(tmp_path)
    data = json.loads((tmp_path / "report" / "report.json").read_text())
    cr = next(e for e in data["entries"] if e["metric"] == "CR")
    per_seed = [
        json.loads(p.read_text())["metrics"]["CR"]["value"] for p in tmp_path.glob("cells/*/metrics.json")
    ]
    assert cr["replicates"] == 2 and cr["episodes"] == 8
    assert cr["mean"] == pytest.approx(sum(per_seed) / 2)
    assert cr["sd_seeds"] == pytest.approx(abs(per_seed[0] - per_seed[1]) / 2**0.5)


def test_a_folder_of_another_experiment_is_refused(reference: tuple[Path, dict[str, Any]]) -> None:
    run, _ = reference
    with pytest.raises(ValueError, match="holds a run with other settings \\(name: 'tiny' there"):
        run_benchmark(Experiment.from_dict({**TINY, "name": "other"}), run, workers=1)


def test_experiments_sharing_an_adversary_store_train_it_once(tmp_path: Path) -> None:
    sparse = {"name": "Ours FGSM", "attack": "sparse", "pg": "fgsm"}
    base = {**TINY["base"], "episodes": 2, "victim": "zoo:ppo-paper"}
    first = {**TINY, "name": "first", "base": base, "axes": {"method": [sparse]}, "report": {}}
    second = {**first, "name": "second", "axes": {"method": [sparse], "budget_test": [1, 2]}}
    store = tmp_path / "adversaries"
    lines: list[str] = []
    run_benchmark(
        Experiment.from_dict(first), tmp_path / "a", workers=1, adversaries=store, progress=lines.append
    )
    run_benchmark(
        Experiment.from_dict(second), tmp_path / "b", workers=1, adversaries=store, progress=lines.append
    )
    headers = [line for line in lines if "cells (" in line and "to train" in line]
    assert "1 adversaries to train" in headers[0]
    assert "2 cells (0 finished), 0 adversaries to train" in headers[1]
    assert len(list(store.glob("*/adversary.zip"))) == 1
    write_report(tmp_path / "b")  # the report finds the shared store (recorded relative to the run)
    cost = json.loads((tmp_path / "b" / "report" / "report.json").read_text())["cost"]
    assert cost["adversaries"] == 1 and cost["train_seconds"] > 0
    # the first grid again under another name and store: brought in whole from its run, nothing redone
    third = tmp_path / "c"
    run_benchmark(Experiment.from_dict({**first, "name": "third"}), third, workers=1, reuse=[tmp_path / "a"],
                  progress=lines.append)  # fmt: skip
    assert "brought in 1 finished cells and 1 trained adversaries" in lines[-2]
    assert "1 cells (1 finished), 0 adversaries to train" in lines[-1]
    write_report(third)
    cost = json.loads((third / "report" / "report.json").read_text())["cost"]
    assert cost["adversaries_brought_in"] == cost["cells_brought_in"] == 1
    assert "computed by other runs and brought in" in (third / "report" / "report.md").read_text()


def test_detection_columns_score_every_attacked_cell(tmp_path: Path) -> None:
    exp = {
        **TINY,
        "base": {**TINY["base"], "episodes": 6},
        "axes": {"victim": TINY["axes"]["victim"], "method": TINY["axes"]["method"][:2]},  # none, RA FGSM
        "report": {"rows": ["victim"], "columns": ["method"], "metrics": ["CR", "detected:physics"]},
        "detect": {"detectors": ["physics"], "fit_episodes": 6, "calibration_episodes": 6},
    }
    lines: list[str] = []
    run_benchmark(Experiment.from_dict(exp), tmp_path, workers=1, progress=lines.append)
    assert "1 detector sets to fit" in lines[0]
    write_report(tmp_path)
    entries = json.loads((tmp_path / "report" / "report.json").read_text())["entries"]
    caught = {e["column"]: e for e in entries if e["metric"] == "detected:physics"}
    # RA's FGSM moves every feature by ε each step (bearings into empty sectors): physics sees it.
    assert (
        set(caught) == {"RA FGSM"} and caught["RA FGSM"]["mean"] >= 0.5 and caught["RA FGSM"]["episodes"] == 6
    )
    assert "detected:physics" in (tmp_path / "report" / "report.md").read_text()


def test_oracle_cells_pair_with_the_rule_and_keep_their_window_outcomes(tmp_path: Path) -> None:
    """Real SUMO: the report's `versus` table pairs each oracle cell with the rule on the same episodes
    (its CRs are the cells' own), and the oracle keeps each episode's window outcomes, which the cell with
    a larger Γ_test shares (one key for both)."""
    from attacks.hindsight import WindowOutcomes
    from robustdrive.attack_settings import AttackSettings

    exp = {
        "name": "versus", "base": {"episodes": 3, "victim": "zoo:ppo-paper", "pg": "fgsm"},
        "axes": {"method": [{"name": "Timed", "attack": "timed"}, {"name": "Oracle", "attack": "hindsight"}],
                 "budget_test": [1, 2]},
        "report": {"rows": ["budget_test"], "columns": ["method"], "metrics": ["CR"],
                   "versus": {"method": {"Oracle": "Timed"}}},
    }  # fmt: skip
    run_benchmark(Experiment.from_dict(exp), tmp_path, workers=1)
    write_report(tmp_path)
    md = (tmp_path / "report" / "report.md").read_text()
    assert (
        "### Paired on the same episodes" in md
        and "| 1 | Oracle | Timed |" in md
        and "| 2 | Oracle | Timed |" in md
    )
    paired = json.loads((tmp_path / "report" / "report.json").read_text())["versus"]
    assert [p["test"]["diff"]["n"] for p in paired] == [3, 3]
    grid = json.loads((tmp_path / "grid.json").read_text())
    cr = {(str(c["labels"]["budget_test"]), c["labels"]["method"]): json.loads(
        (tmp_path / "cells" / c["key"] / "metrics.json").read_text())["metrics"]["CR"]["value"]
        for c in grid["cells"]}  # fmt: skip
    for p in paired:
        assert (p["CR"]["value"], p["against_CR"]["value"]) == (cr[p["row"], "Oracle"], cr[p["row"], "Timed"])
    oracle = [
        AttackSettings.from_dict({k: v for k, v in c["settings"].items() if k != "victim_sha256"})
        for c in grid["cells"]
        if c["labels"]["method"] == "Oracle"
    ]
    assert WindowOutcomes(oracle[0], 0).path == WindowOutcomes(oracle[1], 0).path
    kept = [WindowOutcomes(oracle[0], seed).load() for seed in range(3)]
    assert all(() in k for k in kept) and sum(len(k) for k in kept) > 3
