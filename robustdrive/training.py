"""Training victims with stable-baselines3, into self-describing run folders.

A run folder holds ``config.yaml`` (fully resolved), ``command.txt``, ``meta.json`` (versions, git
revision), ``model.zip``, ``curve.csv`` (clean SR/CR/speed against training steps), ``metrics.json``
(the final clean evaluation) and ``tb/`` (tensorboard). SUMO for evaluations runs in a subprocess:
libsumo holds one simulation per process, and an evaluation in the training process would reload the
simulation under the training env.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import platform
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from robustdrive.config import check_keys
from robustdrive.evaluation import episode_metrics
from robustdrive.evaluation.rollout import run_episode_vec
from robustdrive.io import atomic_write_text

log = logging.getLogger(__name__)

ALGOS = ("ppo", "sac", "td3")
#: Seeds of the final clean evaluation (as in every report) and of the learning-curve checks.
EVAL_SEED = 0
CURVE_SEED = 100_000


@dataclass(frozen=True)
class VictimConfig:
    """How one victim is trained and evaluated."""

    #: ``ppo``, ``sac`` or ``td3``.
    algo: str
    #: Environment steps of training.
    timesteps: int = 12_000
    #: Keyword arguments of the SB3 algorithm (batch_size, learning_rate, ...).
    hyperparams: dict[str, Any] = field(default_factory=dict)
    #: Gymnasium id: LeftTurn-v0 (paper observation) or LeftTurn-v1 (extended).
    env: str = "robustdrive/LeftTurn-v0"
    #: Scenario preset or YAML path.
    scenario: str = "default"
    #: Seed of the SB3 model and of the training env.
    seed: int = 0
    #: Episodes of the final clean evaluation (seeds 0..n-1).
    eval_episodes: int = 100
    #: Training steps between two learning-curve points (0: no curve).
    curve_every: int = 2_000
    #: Episodes per learning-curve point.
    curve_episodes: int = 20

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}; choose one of {ALGOS}")
        if self.timesteps < 1:
            raise ValueError("timesteps must be >= 1")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> VictimConfig:
        """From plain data (YAML), failing loudly on unknown keys."""
        check_keys(cls, data, "victim config")
        return cls(**data)


def load_victim_config(algo: str, path: str | Path | None = None, **overrides: Any) -> VictimConfig:
    """The packaged ``configs/victims/<algo>.yaml`` (or ``path``), with CLI overrides on top."""
    if path is None:
        if algo not in ALGOS:
            raise ValueError(f"unknown algo {algo!r}; choose one of {ALGOS}")
        text = resources.files("robustdrive.configs").joinpath(f"victims/{algo}.yaml").read_text()
    else:
        text = Path(path).read_text()
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise ValueError(
            f"victim config {path or algo!r} is not valid YAML: {str(exc).splitlines()[0]}"
        ) from None
    data.update({k: v for k, v in overrides.items() if v is not None})
    data.setdefault("algo", algo)
    return VictimConfig.from_dict(data)


def _git_revision() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).parent,
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def run_metadata() -> dict[str, Any]:
    """Versions and revision that produced a run."""
    import gymnasium
    import stable_baselines3
    import torch

    from robustdrive import __version__
    from robustdrive.envs import sumo

    return {
        "robustdrive": __version__,
        "git_revision": _git_revision(),
        "sumo": sumo.version(),
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "python": platform.python_version(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def new_run_dir(root: Path, config: VictimConfig) -> Path:
    """``root/{env}__{algo}__{seed}__{time}`` (cleanrl's naming), created empty."""
    env_name = config.env.split("/")[-1]
    stamp = time.strftime("%Y%m%d-%H%M%S")
    run = root / f"{env_name}__{config.algo}__{config.seed}__{stamp}"
    run.mkdir(parents=True, exist_ok=False)
    return run


def subprocess_env(env_id: str, scenario: str) -> Any:
    """One env in its own process, for evaluating a policy that lives (and trains) in this one."""
    from stable_baselines3.common.vec_env import SubprocVecEnv

    from robustdrive.envs.vec_env import make_vec_env

    return make_vec_env(env_id, 1, env_kwargs={"scenario": scenario}, vec_env_cls=SubprocVecEnv)


def evaluate_vec(model_or_victim: Any, vec_env: Any, episodes: int, seed: int) -> list[Any]:
    """Seeded clean episodes ``seed .. seed + episodes - 1`` through a one-env VecEnv."""
    policy = _as_policy(model_or_victim)
    return [run_episode_vec(vec_env, policy, seed + i) for i in range(episodes)]


class _ModelPolicy:
    """An SB3 model seen through the victim protocol's ``act``."""

    def __init__(self, model: Any) -> None:
        self.model = model

    def act(self, obs: Any) -> Any:
        return self.model.predict(obs, deterministic=True)[0]


def _as_policy(obj: Any) -> Any:
    return obj if hasattr(obj, "act") else _ModelPolicy(obj)


def train_victim(config: VictimConfig, root: Path = Path("runs/victims"), command: str | None = None) -> Path:
    """Train one victim with SB3 and write its run folder; returns the folder."""
    import torch
    from stable_baselines3 import PPO, SAC, TD3
    from stable_baselines3.common.callbacks import BaseCallback

    from robustdrive.envs.vec_env import make_vec_env

    torch.set_num_threads(1)
    run = new_run_dir(root, config)
    atomic_write_text(run / "config.yaml", yaml.safe_dump(dataclasses.asdict(config), sort_keys=False))
    atomic_write_text(run / "command.txt", (command or shlex.join(sys.argv)) + "\n")
    atomic_write_text(run / "meta.json", json.dumps(run_metadata(), indent=2))

    env = make_vec_env(config.env, 1, seed=config.seed, env_kwargs={"scenario": config.scenario})
    eval_env = subprocess_env(config.env, config.scenario)
    cls = {"ppo": PPO, "sac": SAC, "td3": TD3}[config.algo]
    model = cls("MlpPolicy", env, seed=config.seed, device="cpu", tensorboard_log=str(run / "tb"),
                verbose=0, **config.hyperparams)  # fmt: skip
    curve_path = run / "curve.csv"

    class Curve(BaseCallback):
        """Clean SR/CR/speed on fixed seeds every ``curve_every`` steps (SUMO in a subprocess)."""

        def __init__(self) -> None:
            super().__init__()
            self.rows: list[dict[str, float]] = []

        def _on_step(self) -> bool:
            if config.curve_every and self.num_timesteps % config.curve_every == 0:
                self._point()
            return True

        def _point(self) -> None:
            recs = evaluate_vec(self.model, eval_env, config.curve_episodes, CURVE_SEED)
            m = episode_metrics(recs)
            row = {"timesteps": self.num_timesteps, "SR": m["SR"].value, "CR": m["CR"].value,
                   "AS": m["AS"].value, "AR": m["AR"].value, "episodes": len(recs)}  # fmt: skip
            self.rows.append(row)
            for k in ("SR", "CR", "AS", "AR"):
                self.logger.record(f"clean/{k}", row[k])
            with curve_path.open("w", newline="") as fh:
                writer = csv.DictWriter(fh, fieldnames=list(row))
                writer.writeheader()
                writer.writerows(self.rows)
            log.info(
                "%s step %d: clean SR %.2f CR %.2f", config.algo, self.num_timesteps, row["SR"], row["CR"]
            )

    try:
        t0 = time.perf_counter()
        model.learn(total_timesteps=config.timesteps, callback=Curve(), progress_bar=False)
        train_seconds = time.perf_counter() - t0
        model.save(run / "model.zip")
        t0 = time.perf_counter()
        records = evaluate_vec(model, eval_env, config.eval_episodes, EVAL_SEED)
    finally:
        env.close()
        eval_env.close()
    metrics = episode_metrics(records)
    result = {
        "episodes": len(records),
        "seeds": [EVAL_SEED, EVAL_SEED + len(records) - 1],
        "scenario": config.scenario,
        "env": config.env,
        "metrics": {k: v.to_dict() for k, v in metrics.items()},
        "train_seconds": train_seconds,
        "eval_seconds": time.perf_counter() - t0,
        "records": [r.to_dict() for r in records],
    }
    atomic_write_text(run / "metrics.json", json.dumps(result, indent=2))
    return run
