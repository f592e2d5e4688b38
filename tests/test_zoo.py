"""Every zoo victim ships, loads safely, and reproduces the clean success rate in its metadata."""

from __future__ import annotations

import csv
import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from robustdrive import zoo
from robustdrive.evaluation import episode_metrics
from robustdrive.evaluation.parallel import evaluate_checkpoint
from robustdrive.victims import SB3Victim, inspect_sb3, load_victim


def test_every_zoo_entry_ships_a_checkpoint_and_metadata() -> None:
    assert set(zoo.entries()) <= set(zoo.available()), "run `robustdrive zoo build` for the missing ones"
    for name in zoo.available():
        meta = zoo.metadata(name)
        assert meta["clean"]["episodes"] == 100 and meta["config"]["algo"] == zoo.entries()[name]["algo"]


#: The zoo victim whose recorded SR the default run checks (the README's); the others are ``slow``
#: (100 seeded episodes each, ~17 s on 2 cores).
QUICK_ZOO = "ppo-paper"


@pytest.mark.parametrize(
    "name", [n if n == QUICK_ZOO else pytest.param(n, marks=pytest.mark.slow) for n in sorted(zoo.entries())]
)
def test_zoo_victim_reaches_its_recorded_success_rate(name: str) -> None:
    meta = zoo.metadata(name)
    victim = load_victim(f"zoo:{name}")
    assert isinstance(victim, SB3Victim)
    clean = meta["clean"]
    records = evaluate_checkpoint(f"zoo:{name}", env_id=clean["env"], episodes=100, seed=clean["seeds"][0],
                                  workers=2, env_kwargs={"scenario": clean["scenario"]})  # fmt: skip
    sr = episode_metrics(records)["SR"].value
    recorded = clean["metrics"]["SR"]
    assert recorded["low"] <= sr <= recorded["high"], (sr, recorded)


def test_unknown_zoo_name_lists_the_available_ones() -> None:
    with pytest.raises(ValueError, match="available"):
        load_victim("zoo:no-such-victim")


def test_the_zoo_figures_render_from_the_recorded_curves(tmp_path, saved_figures, drawn_png) -> None:
    """Each figure draws, in both panels (SR, CR), one line a zoo victim with that recorded curve."""
    from robustdrive.plots import zoo_imitation_curves, zoo_learning_curves

    imitated = [n for n in zoo.available() if zoo.metadata(n).get("imitation")]
    assert imitated, "the yielding victims record their DAgger rounds"
    figures = ((zoo_learning_curves, "curves.png", "curve", "timesteps"),
               (zoo_imitation_curves, "imitation.png", "imitation", "round"))  # fmt: skip
    for draw, name, key, x in figures:
        recorded = {n: rows for n in zoo.available()
                    if (rows := list(csv.DictReader(io.StringIO(zoo.metadata(n).get(key, "")))))}  # fmt: skip
        assert len(recorded) >= 2, key
        drawn = drawn_png(draw(tmp_path / name))
        # Victims with the same curve hide each other's line: at least two of the line colours show.
        assert drawn.ink > 0.02 and sum(n >= 100 for n in drawn.cycle_pixels) >= 2, (name, drawn)
        sr, cr = saved_figures.pop().axes
        for ax, metric in ((sr, "SR"), (cr, "CR")):
            lines = {line.get_label(): line for line in ax.get_lines()}
            assert set(lines) == {f"zoo:{n}" for n in recorded}, (name, metric)
            for n, rows in recorded.items():
                line = lines[f"zoo:{n}"]
                np.testing.assert_allclose(np.asarray(line.get_xdata(), float), [int(r[x]) for r in rows])
                np.testing.assert_allclose(
                    np.asarray(line.get_ydata(), float), [float(r[metric]) for r in rows]
                )


def test_a_hardened_entry_drives_in_its_base_victims_env() -> None:
    """The env and scenario an entry lists (taken from its base) are those its build was evaluated in."""
    table = zoo.entries()
    hardened = {name: entry for name, entry in table.items() if "harden" in entry}
    assert hardened, "the zoo ships hardened victims (configs/zoo.yaml: harden: BASE)"
    for name, entry in hardened.items():
        base, clean = table[entry["harden"]], zoo.metadata(name)["clean"]
        keys = ("algo", "env", "scenario")
        assert [entry[k] for k in keys] == [base[k] for k in keys], name
        assert (clean["env"], clean["scenario"]) == (entry["env"], entry["scenario"]), name


def test_zoo_list_shows_each_victims_recorded_rates(capsys) -> None:
    from robustdrive.cli import main

    assert main(["zoo", "list"]) == 0
    lines = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()}
    assert set(lines) == {f"zoo:{name}" for name in zoo.entries()}
    sr = zoo.metadata("ppo")["clean"]["metrics"]["SR"]["value"]
    ppo = lines["zoo:ppo"]
    assert f"SR {sr:.2f}" in ppo and " CR " in ppo and "LeftTurn-v2" in ppo


@pytest.mark.slow  # learning: a 64-step PPO and its evaluation (~7 s)
def test_zoo_build_ships_a_slim_checkpoint_and_keeps_the_full_one_in_its_run_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from robustdrive.victims.training import VictimConfig, train_victim
    from robustdrive.zoo import builder

    def tiny(config: VictimConfig, root: Path, command: str) -> Path:  # the recorded settings, in seconds
        hyperparams = {**config.hyperparams, "n_steps": 64, "batch_size": 32, "n_epochs": 1}
        small = {"timesteps": 64, "eval_episodes": 1, "curve_every": 0, "hyperparams": hyperparams}
        return train_victim(VictimConfig.from_dict({**config.__dict__, **small}), root, command=command)

    monkeypatch.setattr(builder, "train_victim", tiny)
    dest = tmp_path / "zoo"
    dest.mkdir()
    assert builder.build(["ppo-paper"], tmp_path / "runs", dest) == ["ppo-paper"]
    (run,) = (tmp_path / "runs" / "ppo-paper").iterdir()
    assert run.name.startswith("LeftTurn-v0__ppo__0__")
    full, slim = run / "model.zip", dest / "ppo-paper.zip"
    with zipfile.ZipFile(full) as zf:
        assert "policy.optimizer.pth" in zf.namelist()  # the training checkpoint, for fine-tuning
    assert inspect_sb3(slim)["slim"] and not inspect_sb3(full)["slim"]
    obs = np.random.default_rng(0).uniform(-1, 1, (500, 26)).astype(np.float32)
    np.testing.assert_array_equal(load_victim(slim).act(obs), load_victim(full).act(obs))
    meta = json.loads((dest / "ppo-paper.json").read_text())
    assert meta["clean"]["episodes"] == 1 and meta["config"]["timesteps"] == 64


@pytest.mark.parametrize("name", sorted(zoo.entries()))
def test_every_shipped_zoo_checkpoint_is_slim(name: str) -> None:
    """The zoo ships what a victim acts with; training checkpoints stay in run folders (docs/victims.md)."""
    from robustdrive.victims.sb3 import SLIM_ENTRIES, SLIM_MARKER, UNUSED_PARTS

    path = zoo.resolve(f"zoo:{name}")
    info = inspect_sb3(path)
    assert info["slim"] and info["algo"] == zoo.entries()[name]["algo"]
    with zipfile.ZipFile(path) as zf:
        assert sorted(zf.namelist()) == sorted([*SLIM_ENTRIES, SLIM_MARKER])
        state = torch.load(io.BytesIO(zf.read("policy.pth")), weights_only=True)
    assert state and not any(k.startswith(UNUSED_PARTS[info["algo"]]) for k in state)
    assert path.stat().st_size < 600_000
