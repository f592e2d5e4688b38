"""Victim training in several env processes: the step-counting callbacks still fire where they should."""

from __future__ import annotations

import csv
import itertools
from pathlib import Path

from stable_baselines3.common.callbacks import BaseCallback

from robustdrive.victims.imitation import actor_parameters
from robustdrive.victims.training import VictimConfig, train_victim


class ActorTrainable(BaseCallback):
    """Records, at every step, whether the actor takes gradients."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[tuple[int, bool]] = []

    def _on_step(self) -> bool:
        params = list(actor_parameters(self.model.policy, log_std=True))
        self.seen.append((self.num_timesteps, all(p.requires_grad for p in params)))
        return True


def test_two_env_processes_keep_the_curve_points_and_the_actor_freeze(tmp_path: Path) -> None:
    tiny = {"n_steps": 32, "batch_size": 64, "n_epochs": 1}
    config = VictimConfig(algo="ppo", env="robustdrive/LeftTurn-v0", timesteps=256, n_envs=2,
                          hyperparams=tiny, eval_episodes=2, curve_every=100, curve_episodes=1,
                          checkpoint_every=0, freeze_actor_steps=101)  # fmt: skip
    probe = ActorTrainable()
    run = train_victim(config, tmp_path, command="test", callback=probe)
    with (run / "curve.csv").open() as fh:
        points = [int(float(row["timesteps"])) for row in csv.DictReader(fh)]
    assert points == [100, 200]  # num_timesteps moves 2 a step: each multiple of 100 is met once
    steps = [s for s, _ in probe.seen]
    assert steps[-1] == 256 and {b - a for a, b in itertools.pairwise(steps)} == {2}
    assert all(not trainable for steps, trainable in probe.seen if steps <= 100)
    assert all(trainable for steps, trainable in probe.seen if steps >= 104)
