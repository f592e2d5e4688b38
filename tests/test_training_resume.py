"""Victim training survives an interrupt: checkpoints in the run folder, Ctrl-C, and --resume."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import BaseCallback

from robustdrive import cli
from robustdrive.victims import inspect_sb3
from robustdrive.victims.training import (
    CHECKPOINT,
    DEMONSTRATIONS,
    TrainingInterrupted,
    VictimConfig,
    load_victim_config,
    resume_victim,
    train_victim,
)

#: Small settings per algorithm (PPO learns from whole rollouts: 60 steps, 5 of them in 300).
FAST = {
    "ppo": {"n_steps": 60, "batch_size": 30, "n_epochs": 1},
    "sac": {"learning_starts": 50},
    "fni": {"learning_starts": 50, "model_train_freq": 50, "model_gradient_steps": 20},
}


def _config(algo: str, **overrides: Any) -> VictimConfig:
    base = load_victim_config(algo, timesteps=300, checkpoint_every=100, curve_every=0, eval_episodes=2)
    hyperparams = {**base.hyperparams, **FAST[algo]}
    return VictimConfig.from_dict({**base.__dict__, "hyperparams": hyperparams, **overrides})


class StopAt(BaseCallback):
    """Raises KeyboardInterrupt at a step, as Ctrl-C would."""

    def __init__(self, step: int) -> None:
        super().__init__()
        self.step = step

    def _on_step(self) -> bool:
        if self.num_timesteps == self.step:
            raise KeyboardInterrupt
        return True


class BufferSize(BaseCallback):
    """Records the replay buffer's size when (resumed) training starts."""

    size = -1

    def _on_training_start(self) -> None:
        self.size = self.model.replay_buffer.size()

    def _on_step(self) -> bool:
        return True


@pytest.mark.parametrize(
    "algo", ["ppo", pytest.param("sac", marks=pytest.mark.slow), pytest.param("fni", marks=pytest.mark.slow)]
)
def test_interrupted_run_resumes_to_its_total_timesteps(tmp_path: Path, algo: str) -> None:
    with pytest.raises(TrainingInterrupted) as stop:
        train_victim(_config(algo), tmp_path, command="test", callback=StopAt(230))
    run = stop.value.run
    # PPO's interrupted rollout is lost: it resumes from that rollout's start, with the weights it had then.
    saved_at = 180 if algo == "ppo" else 230
    assert stop.value.timesteps == saved_at and "--resume" in str(stop.value)
    state = json.loads((run / CHECKPOINT).read_text())
    assert state["timesteps"] == saved_at and state["train_seconds"] > 0
    assert not (run / "metrics.json").exists()
    assert [p.name for p in (run / "checkpoints").iterdir()] == [f"step-{saved_at:08d}"]  # older ones gone
    if algo != "ppo":
        with np.load(run / state["dir"] / "replay_buffer.npz") as saved:
            assert len(saved["observations"]) >= 229

    probe = BufferSize()
    assert resume_victim(run, command="test resume", callback=probe if algo != "ppo" else None) == run
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["episodes"] == 2 and metrics["train_seconds"] >= state["train_seconds"]
    assert inspect_sb3(run / "model.zip")["num_timesteps"] == 300
    assert json.loads((run / CHECKPOINT).read_text())["timesteps"] == 300
    if algo != "ppo":
        assert probe.size >= 229  # the replay buffer came back with the model
    meta = json.loads((run / "meta.json").read_text())
    assert [r["from_timesteps"] for r in meta["resumed"]] == [saved_at]
    assert (run / "command.txt").read_text().splitlines() == ["test", "test resume"]
    assert len(list((run / "tb").iterdir())) == 1  # the resumed run logs into the same tensorboard run


@pytest.mark.slow  # learning: two SAC trainings (~13 s)
def test_periodic_checkpoints_leave_training_unchanged(tmp_path: Path) -> None:
    """Checkpointing reads the model and buffer only: the same seed trains the same weights."""
    weights = []
    for every in (0, 60):
        run = train_victim(_config("sac", timesteps=200, checkpoint_every=every), tmp_path / str(every))
        policy = _policy_file(run / "model.zip", tmp_path / f"{every}.pth")
        weights.append(torch.load(policy, weights_only=True))
    for name, tensor in weights[0].items():
        assert torch.equal(tensor, weights[1][name]), name


def _policy_file(model_zip: Path, out: Path) -> Path:
    import zipfile

    with zipfile.ZipFile(model_zip) as zf:
        out.write_bytes(zf.read("policy.pth"))
    return out


def test_what_cannot_be_resumed_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    run.mkdir()
    steps = [
        ("not a train-victim run folder", lambda: None),
        ("no checkpoint", lambda: (run / "config.yaml").write_text("algo: sac\n")),
        ("has finished", lambda: (run / "metrics.json").write_text("{}")),
    ]
    for expected, prepare in steps:
        prepare()
        assert cli.main(["train-victim", "--resume", str(run)]) == 2
        err = capsys.readouterr().err
        assert expected in err and err.count("\n") == 1, err
    assert cli.main(["train-victim", "--resume", str(run), "--seed", "0"]) == 2
    assert "drop --seed" in capsys.readouterr().err


def test_ctrl_c_in_the_cli_prints_how_to_resume(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import robustdrive.victims.training as training

    def interrupted(config: VictimConfig, root: Path, **_: Any) -> Path:
        raise TrainingInterrupted(root / "my run", 1234)

    monkeypatch.setattr(training, "train_victim", interrupted)
    assert cli.main(["train-victim", "--algo", "sac", "--out", str(tmp_path)]) == 130
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "step 1234" in err
    assert f"robustdrive train-victim --resume '{tmp_path / 'my run'}'" in err


class Demonstrations(BaseCallback):
    """Records how many demonstrations the (resumed) model's behaviour term has when training starts."""

    count = -1

    def _on_training_start(self) -> None:
        self.count = len(self.model.demonstrations[0])

    def _on_step(self) -> bool:
        return True


@pytest.mark.slow  # learning: a DAgger clone, an FNI fine-tune, interrupted and resumed (~12 s)
def test_a_resumed_fni_fine_tune_gets_dagger_labels_back_for_its_behaviour_term(
    tmp_path: Path, small_dagger_config: Any
) -> None:
    config = small_dagger_config("fni", timesteps=120, checkpoint_every=50, curve_every=0, eval_episodes=1,
                                 freeze_actor_steps=0, hyperparams=FAST["fni"])  # fmt: skip
    with pytest.raises(TrainingInterrupted) as stop:
        train_victim(config, tmp_path, command="test", callback=StopAt(100))
    run = stop.value.run
    samples = int((run / "imitation.csv").read_text().splitlines()[-1].split(",")[2])
    with np.load(run / DEMONSTRATIONS) as saved:
        assert len(saved["observations"]) == len(saved["actions"]) == samples > 0
    probe = Demonstrations()
    resume_victim(run, command="test resume", callback=probe)
    assert probe.count == samples
    assert inspect_sb3(run / "model.zip")["num_timesteps"] == 120
