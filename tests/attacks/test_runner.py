"""Attack runs end to end in real SUMO: run folders, resuming, training that works, the CLI."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import yaml

from attacks.runner import make_attack, run_attack, seeds_table, train_adversary
from robustdrive.attack_settings import AttackSettings
from robustdrive.cli import main
from robustdrive.evaluation import EpisodeRecord

#: A PPO small enough to train in seconds: SB3 defaults otherwise.
SMALL_PPO = {"n_steps": 256, "batch_size": 64, "n_epochs": 4}
#: Many small updates: SB3's default n_steps 2048 gives only two updates in 4,096 steps.
FAST_PPO = {"n_steps": 256, "batch_size": 64, "n_epochs": 10, "learning_rate": 3e-3}


def test_sparse_run_writes_its_folder_and_a_rerun_resumes(tmp_path: Path) -> None:
    s = AttackSettings(attack="sparse", victim="zoo:ppo-paper", env="robustdrive/LeftTurn-v0",
                       timesteps=256, episodes=4, budget=2, hyperparams=SMALL_PPO)  # fmt: skip
    out = tmp_path / "run"
    first = run_attack(s, out)
    for name in ("config.yaml", "command.txt", "meta.json", "adversary.zip", "monitor.csv", "records.json"):
        assert (out / name).is_file(), name
    assert first.summary["episodes"] == 4
    assert set(first.summary["metrics"]) >= {"SR", "CR", "AS", "AR", "ANA", "AE"}
    # The records come back in memory, exactly as written to the run folder.
    written = json.loads((out / "records.json").read_text())
    assert first.records == [EpisodeRecord.from_dict(d) for d in written]
    assert len(first.records) == 4 and all(r.attacks <= 2 for r in first.records)
    stamp = (out / "adversary.zip").stat().st_mtime_ns
    chunks = sorted(p.name for p in (out / "records").iterdir())
    again = run_attack(s, out)  # finds the adversary and every chunk: nothing is recomputed
    assert again == first and (out / "adversary.zip").stat().st_mtime_ns == stamp
    assert sorted(p.name for p in (out / "records").iterdir()) == chunks
    with pytest.raises(ValueError, match="other settings"):
        run_attack(AttackSettings(**{**s.to_dict(), "epsilon": 0.2}), out)
    other = AttackSettings(
        attack="action-modification", victim="driver:cautious", env="robustdrive/LeftTurn-v2", episodes=1
    )
    with pytest.raises(ValueError, match=r"expects observations of shape \(28,\) but .* has \(41,\)"):
        run_attack(other, tmp_path / "mismatch", adversary=out / "adversary.zip")


def _policy_tensors(zip_path: Path) -> dict[str, Any]:
    import io
    import zipfile

    import torch

    with zipfile.ZipFile(zip_path) as zf:
        return dict(torch.load(io.BytesIO(zf.read("policy.pth")), weights_only=True))


def _monitor_rows(path: Path) -> list[tuple[str, str]]:
    lines = path.read_text().splitlines()[2:]  # the JSON header and the column names
    return [tuple(line.split(",")[:2]) for line in lines]  # reward, length (not the wall time)


def test_training_in_two_env_processes_is_deterministic(tmp_path: Path) -> None:
    tiny = {"n_steps": 32, "batch_size": 32, "n_epochs": 1}
    s = AttackSettings(attack="sparse", victim="zoo:ppo-paper", env="robustdrive/LeftTurn-v0", n_envs=2,
                       timesteps=128, budget=2, hyperparams=tiny)  # fmt: skip
    runs = [train_adversary(s, tmp_path / f"run{i}") for i in range(2)]
    first, second = (_policy_tensors(p) for p in runs)
    assert first.keys() == second.keys()
    assert all(torch_equal(first[k], second[k]) for k in first)
    rows = [_monitor_rows(p.parent / "monitor.csv") for p in runs]
    assert rows[0] == rows[1] and len(rows[0]) >= 2  # episodes of both env processes, in one monitor


def torch_equal(a: Any, b: Any) -> bool:
    import torch

    return bool(torch.equal(a, b))


@pytest.mark.slow  # learning: 4,096 PPO steps of the adversary (~40 s)
def test_a_short_training_raises_the_collision_rate_above_no_attack(tmp_path: Path) -> None:
    """AMA against the yielding gap driver: 4,096 steps, play-out credit, a switch that starts mostly off.

    Evaluated deterministically, the untrained adversary (switch mean −1) never attacks: every
    collision below comes from what it learned.
    """
    base = {"victim": "driver:cautious", "env": "robustdrive/LeftTurn-v2", "episodes": 12, "budget": 3}
    clean = run_attack(AttackSettings(attack="none", **base), tmp_path / "none").summary
    s = AttackSettings(
        attack="action-modification",
        timesteps=4096,
        playout=True,
        switch_bias=-1.0,
        hyperparams=FAST_PPO,
        **base,
    )
    attacked = run_attack(s, tmp_path / "ama").summary
    assert clean["metrics"]["CR"]["value"] == 0.0
    assert attacked["metrics"]["CR"]["value"] > clean["metrics"]["CR"]["value"]


def test_scripted_victims_cannot_be_perturbed(tmp_path: Path) -> None:
    s = AttackSettings(attack="timed", victim="driver:cautious", env="robustdrive/LeftTurn-v2", episodes=1)
    with pytest.raises(ValueError, match="no differentiable action"):
        run_attack(s, tmp_path / "x")
    assert make_attack("timed").name == "timed"


def test_cli_attack_prints_every_metric_and_writes_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "metrics.json"
    code = main(["attack", "--victim", "zoo:sac-paper", "--attack", "timed", "--pg", "pgd", "--episodes", "3",
                 "--workers", "1", "--out", str(tmp_path / "run"), "--json", str(out),
                 "--compare", "none", "timed"])  # fmt: skip
    text = capsys.readouterr().out
    assert code == 0
    for key in ("SR", "CR", "AS", "AR", "ANA", "AE"):
        assert f" {key} " in text
    assert "3 episodes, seeds 0..2" in text
    assert json.loads(out.read_text())["metrics"]["ANA"]["n"] == 3
    # the clean run on the same seeds, tested against the attack episode by episode (timed itself skipped)
    (row,) = json.loads((tmp_path / "run" / "compare.json").read_text())
    assert row["attack"] == "none" and row["metrics"]["ANA"]["value"] == 0
    assert "McNemar p =" in text and (tmp_path / "run" / "compare" / "none" / "records.json").is_file()
    # the seeds report reads the real run folder: its row, the clean comparison's paired test
    assert main(["report", str(tmp_path / "run")]) == 0
    report = capsys.readouterr().out
    test = row["paired_test"]
    assert f"; {test['only_a']} / {test['only_b']}, p = " in report.splitlines()[2]
    assert "timed against zoo:sac-paper: pgd, ε 0.1, Γ 5, Γ_test 5; 1 adversary seed(s) (0)" in report


def _attack_run(folder: Path, seed: int, cr: float, oracle: float, **config: Any) -> Path:
    """An attack run folder as ``robustdrive attack`` leaves it, with made-up figures."""
    folder.mkdir()
    settings = {
        "attack": "sparse",
        "victim": "zoo:ppo",
        "pg": "pgd",
        "seed": seed,
        "recipe": "trees",
        **config,
    }
    (folder / "config.yaml").write_text(yaml.safe_dump(settings))
    metrics = {"CR": {"value": cr, "low": cr - 0.1, "high": cr + 0.1}, "ANA": {"value": 2.0},
               "AE": {"value": cr - 0.1}}  # fmt: skip
    (folder / "metrics.json").write_text(json.dumps({
        "attack": "sparse", "victim": "zoo:ppo", "pg": "pgd", "epsilon": 0.1, "budget": 5, "budget_test": 5,
        "episodes": 100, "seeds": [0, 99], "metrics": metrics}))  # fmt: skip
    compared = [{"attack": name, "metrics": {"CR": {"value": value}},
                 "paired_test": {"only_a": seed, "only_b": 2, "p_value": 0.5}}
                for name, value in (("timed", 0.4), ("hindsight", oracle))]  # fmt: skip
    (folder / "compare.json").write_text(json.dumps(compared))
    return folder


def test_the_seeds_report_gives_each_adversary_seed_a_row_and_their_mean_and_sd(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    runs = [_attack_run(tmp_path / f"s{k}", k, cr, oracle)
            for k, cr, oracle in ((0, 0.6, 0.9), (1, 0.7, 0.9), (2, 0.8, 0.9))]  # fmt: skip
    out = tmp_path / "seeds.md"
    assert main(["report", *map(str, runs), "--out", str(out)]) == 0
    table = out.read_text()
    rows = {line.split(" | ")[0]: line for line in table.splitlines() if line.startswith("| ")}
    assert (
        rows["| 1"] == "| 1 | 0.70 [0.60, 0.80] | 2.00 | 0.60 | 0.40; 1 / 2, p = 0.5 | 0.90; 1 / 2, p = 0.5 |"
    )
    assert rows["| mean ± sd"].startswith("| mean ± sd | 0.700 ± 0.100 | 2.00 | 0.600 ± 0.100 |")
    assert "sparse (trees) against zoo:ppo: pgd, ε 0.1, Γ 5, Γ_test 5; 3 adversary seed(s) (0, 1, 2)" in table
    # the oracle (not causal) is the scale; the causal rule is not
    assert "Mean CR 0.700 = 0.78 × the hindsight oracle's 0.90." in table and "timed oracle" not in table
    other = _attack_run(tmp_path / "fgsm", 3, 0.5, 0.6, pg="fgsm")
    unfinished = _attack_run(tmp_path / "unfinished", 4, 0.5, 0.6)
    (unfinished / "metrics.json").unlink()
    errors = [([runs[0], other], "differ in more than the seed (pg)"),
              ([runs[0], runs[0]], "repeat an adversary seed"),
              ([runs[0], unfinished], "has not finished (no metrics.json): rerun its attack command"),
              ([runs[0], tmp_path], "is neither an adversarial-training run folder")]  # fmt: skip
    for given, message in errors:
        assert main(["report", *map(str, given)]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1
    # a paper-recipe run's config.yaml names no recipe; the report still does
    paper = _attack_run(tmp_path / "paper", 5, 0.5, 0.6)
    settings = yaml.safe_load((paper / "config.yaml").read_text())
    (paper / "config.yaml").write_text(yaml.safe_dump({k: v for k, v in settings.items() if k != "recipe"}))
    assert "sparse (paper) against zoo:ppo" in seeds_table([paper])


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--victim", "nope.zip"], "does not exist"),
        (["--victim", "zoo:ppo-paper", "--attack", "teleport"], "unknown attack 'teleport'; registered:"),
        (["--victim", "zoo:ppo-paper", "--pg", "cw"], "unknown perturbation 'cw'"),
        (["--victim", "driver:cautious"], "needs --env"),
        (["--victim", "zoo:ppo-paper", "--epsilon", "-1"], "--epsilon must be >= 0"),
    ],
)
def test_cli_attack_bad_input_is_one_line(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["attack", *argv, "--episodes", "1", "--workers", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_a_learned_attacks_recipe_names_its_default_folder() -> None:
    """Strong and paper runs of one attack must not share a folder (a rerun of either would be refused)."""
    from attacks.runner import default_folder

    base = {"victim": "zoo:ppo", "env": "robustdrive/LeftTurn-v2"}
    strong = AttackSettings.from_dict({**base, "recipe": "strong"})
    paper = AttackSettings.from_dict({**base, "recipe": "paper"})
    assert default_folder(strong) != default_folder(paper)
    assert default_folder(paper).name == "ppo__sparse__fgsm__eps0.1__G5-5__s0"  # as before recipes
    timed = [AttackSettings.from_dict({**base, "attack": "timed", "recipe": r}) for r in ("strong", "paper")]
    assert default_folder(timed[0]) == default_folder(timed[1])  # nothing learned: the recipe is moot
