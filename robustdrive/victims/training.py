"""Training victims with stable-baselines3, into self-describing run folders.

A run folder holds ``config.yaml`` (fully resolved), ``command.txt``, ``meta.json`` (versions, git
revision), ``model.zip``, ``curve.csv`` (clean SR/CR/speed against training steps), ``metrics.json``
(the final clean evaluation) and ``tb/`` (tensorboard). SUMO for evaluations runs in a subprocess:
libsumo holds one simulation per process, and an evaluation in the training process would reload the
simulation under the training env.

While it trains, the folder also holds a resumable checkpoint: ``checkpoints/step-N/`` (``model.zip``,
and ``replay_buffer.npz`` for off-policy algorithms) and ``checkpoint.json``, which names it and keeps
the step count, the learning-curve rows and the training time so far. Each checkpoint is written in a
temporary folder, renamed into place, and only then named by ``checkpoint.json`` (itself replaced
atomically), so an interrupt at any moment leaves the previous checkpoint or the new one, never a part.
:func:`resume_victim` continues from it. A resumed run is not bit-identical to an uninterrupted one:
the interrupted episode restarts and the random streams are reseeded (with ``seed + step``).
"""

from __future__ import annotations

import csv
import dataclasses
import inspect
import io
import json
import logging
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import yaml
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from robustdrive import seeds
from robustdrive.config import check_keys
from robustdrive.envs.subproc import SpinningSubprocVecEnv
from robustdrive.envs.vec_env import make_vec_env
from robustdrive.evaluation import episode_metrics
from robustdrive.evaluation.rollout import EpisodeRecord, run_episode_vec
from robustdrive.io import atomic_write, atomic_write_text, fsync_file
from robustdrive.runs import open_run, run_metadata
from robustdrive.victims.fni import FNI
from robustdrive.victims.imitation import DaggerConfig, actor_parameters, dagger
from robustdrive.victims.sb3 import ACTIVATIONS

log = logging.getLogger(__name__)

#: ``fni`` is the FNI-RL-style safe agent (:mod:`robustdrive.victims.fni`); the others are SB3's.
ALGOS = ("ppo", "sac", "td3", "fni")
#: The file of a run folder that names its latest complete checkpoint.
CHECKPOINT = "checkpoint.json"
#: DAgger's labels in a run folder, for FNI's behaviour term (``bc_weight``).
DEMONSTRATIONS = "demonstrations.npz"


@dataclass(frozen=True)
class VictimConfig:
    """How one victim is trained and evaluated."""

    #: ``ppo``, ``sac``, ``td3`` or ``fni``.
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
    #: Training steps between two resumable checkpoints (0: only when interrupted and at the end).
    checkpoint_every: int = 2_000
    #: DAgger from the scripted gap driver before RL (:class:`robustdrive.victims.imitation.DaggerConfig`
    #: fields); empty: RL from scratch. The paper's reward stays the RL reward and the evaluation metric.
    imitation: dict[str, Any] = field(default_factory=dict)
    #: RL steps during which the actor stays frozen and only the critics learn: an imitated actor would
    #: otherwise follow an untrained critic's gradients away from what it imitated.
    freeze_actor_steps: int = 0
    #: Env processes RL training steps (one SUMO each). More than one puts each in a subprocess (and
    #: DAgger in an env of its own in this process); SB3 then takes ``n_envs`` env steps a step.
    n_envs: int = 1

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}; choose one of {ALGOS}")
        if self.timesteps < (0 if self.imitation else 1):
            raise ValueError("timesteps must be >= 1 (>= 0 after imitation)")
        if self.imitation:
            check_keys(DaggerConfig, self.imitation, "imitation")
        elif self.hyperparams.get("bc_weight"):
            raise ValueError("hyperparams.bc_weight needs demonstrations: add an imitation: section")
        check_hyperparams(self.algo, self.hyperparams, "hyperparams")
        if self.checkpoint_every < 0 or self.curve_every < 0:
            raise ValueError("checkpoint_every and curve_every must be >= 0")
        if self.n_envs < 1:
            raise ValueError(f"n_envs must be >= 1, got {self.n_envs}")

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


def new_run_dir(root: Path, config: VictimConfig) -> Path:
    """``root/{env}__{algo}__{seed}__{time}`` (cleanrl's naming), created empty."""
    env_name = config.env.split("/")[-1]
    stamp = time.strftime("%Y%m%d-%H%M%S")
    run = root / f"{env_name}__{config.algo}__{config.seed}__{stamp}"
    run.mkdir(parents=True, exist_ok=False)
    return run


def subprocess_env(env_id: str, scenario: str) -> Any:
    """One env in its own process, for evaluating a policy that lives (and trains) in this one."""
    return make_vec_env(env_id, 1, env_kwargs={"scenario": scenario}, vec_env_cls=SpinningSubprocVecEnv)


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


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped training after a checkpoint was saved; :func:`resume_victim` continues the run.

    A ``KeyboardInterrupt``, so callers that do not know it still stop; the CLI prints how to resume.
    """

    def __init__(self, run: Path, timesteps: int) -> None:
        super().__init__(
            f"interrupted at step {timesteps}; resume with: robustdrive train-victim --resume {run}"
        )
        self.run = run
        self.timesteps = timesteps


def algo_class(algo: str) -> type[BaseAlgorithm]:
    """The algorithm class that trains ``algo`` (one of :data:`ALGOS`)."""
    classes: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC, "td3": TD3, "fni": FNI}
    if algo not in classes:
        raise ValueError(f"unknown algo {algo!r}; choose one of {ALGOS}")
    return classes[algo]


def check_hyperparams(
    algo: str, hyperparams: dict[str, Any], where: str, extra: tuple[str, ...] = ()
) -> None:
    """Fail with one line, before anything runs, on a setting ``algo``'s class does not take (TD3 has no
    ``ent_coef``) and that is not one of ``extra`` (what the caller handles itself): SB3 would only raise
    a TypeError once the fine-tuning starts."""
    cls = algo_class(algo)
    accepted: set[str] = set(extra)
    for klass in cls.__mro__:  # up the classes while an __init__ passes **kwargs on
        init = vars(klass).get("__init__")
        if init is None:
            continue
        params = inspect.signature(init).parameters.values()
        accepted |= {p.name for p in params if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            break
    unknown = sorted(set(hyperparams) - (accepted - {"self", "policy", "env"}))
    if unknown:
        raise ValueError(f"{where}: {cls.__name__} takes no {unknown}")


def train_victim(
    config: VictimConfig,
    root: Path = Path("runs/victims"),
    command: str | None = None,
    callback: BaseCallback | None = None,
) -> Path:
    """Train one victim and write its run folder; returns the folder.

    ``callback`` is an extra SB3 callback (beside the learning curve and the checkpoints). Ctrl-C saves a
    checkpoint and raises :class:`TrainingInterrupted`.
    """
    run = open_run(new_run_dir(root, config), dataclasses.asdict(config), command)
    return _train(config, run, None, callback)


def resume_victim(run: Path, command: str | None = None, callback: BaseCallback | None = None) -> Path:
    """Continue an interrupted :func:`train_victim` run from its last checkpoint to its total timesteps.

    The run folder is trusted: its checkpoint is loaded with SB3's own (pickle-based) loader.
    """
    config, state = _resumable(run)
    log.info("resuming %s at step %d of %d", run, state["timesteps"], config.timesteps)
    open_run(run, dataclasses.asdict(config), command)
    meta_path = run / "meta.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    meta.setdefault("resumed", []).append({"from_timesteps": state["timesteps"], **run_metadata()})
    atomic_write_text(meta_path, json.dumps(meta, indent=2))
    return _train(config, run, state, callback)


def _resumable(run: Path) -> tuple[VictimConfig, dict[str, Any]]:
    """The config and checkpoint state of a run folder, or a one-line reason it cannot be resumed."""
    if not (run / "config.yaml").is_file():
        raise ValueError(
            f"{run} is not a train-victim run folder (no config.yaml); pass the folder it printed"
        )
    if (run / "metrics.json").is_file():
        raise ValueError(f"{run} has finished (it has metrics.json): there is nothing to resume")
    if not (run / CHECKPOINT).is_file():
        raise ValueError(f"{run} has no checkpoint to resume from (it stopped before its first one)")
    try:
        config = VictimConfig.from_dict(yaml.safe_load((run / "config.yaml").read_text()))
        state = json.loads((run / CHECKPOINT).read_text())
        checkpoint = run / state["dir"]
    except (yaml.YAMLError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"{run}: unreadable config.yaml or {CHECKPOINT} ({exc!r})") from None
    if not (checkpoint / "model.zip").is_file():
        raise ValueError(f"{run}: its checkpoint {state['dir']} is missing")
    return config, state


def _train(
    config: VictimConfig, run: Path, state: dict[str, Any] | None, callback: BaseCallback | None
) -> Path:
    """Train (from scratch, or from the checkpoint ``state``) to ``config.timesteps``, then evaluate."""
    torch.set_num_threads(1)
    start = state["timesteps"] if state else 0
    train_seed = seeds.VICTIM_TRAINING.at(config.seed + start)
    env = make_vec_env(config.env, config.n_envs, seed=train_seed, env_kwargs={"scenario": config.scenario})
    eval_env = subprocess_env(config.env, config.scenario)
    try:
        model = _new_model(config, run, env) if state is None else _resumed_model(config, run, state, env)
        # SB3 seeds the env with the model's seed; the episodes are drawn from the training range instead.
        env.seed(train_seed)
        curve = Curve(eval_env, run / "curve.csv", config.curve_every, config.curve_episodes, config.algo,
                      rows=state["curve"] if state else [])  # fmt: skip
        checkpoints = Checkpoints(run, config.checkpoint_every, curve, start,
                                  train_seconds=float(state["train_seconds"]) if state else 0.0)  # fmt: skip
        try:
            _learn(model, config, [curve, checkpoints], callback, resumed=state is not None)
            train_seconds = checkpoints.train_seconds()
            atomic_write(run / "model.zip", model.save)
            checkpoints.save(model)
            eval_started = time.perf_counter()
            records = evaluate_vec(model, eval_env, config.eval_episodes, seeds.EVALUATION.start)
        except KeyboardInterrupt:
            checkpoints.rewind()
            checkpoints.save(model)
            raise TrainingInterrupted(run, int(model.num_timesteps)) from None
    finally:
        env.close()
        _close_quietly(eval_env)
    _write_metrics(run, config, records, train_seconds, eval_started)
    return run


def _new_model(config: VictimConfig, run: Path, env: VecEnv) -> BaseAlgorithm:
    """A fresh model of ``config.algo`` on ``env``, DAgger-initialised if the config has an imitation."""
    model = algo_class(config.algo)("MlpPolicy", env, seed=config.seed, device="cpu",
                                    tensorboard_log=str(run / "tb"), verbose=0,
                                    **_hyperparams(config.hyperparams))  # fmt: skip
    if config.imitation:
        if isinstance(env, DummyVecEnv):  # the one libsumo env of this process
            _imitate(model, env.envs[0], config, run)
        else:
            imitation_env = gym.make(config.env, scenario=config.scenario)
            try:
                _imitate(model, imitation_env, config, run)
            finally:
                imitation_env.close()
    return model


def _resumed_model(config: VictimConfig, run: Path, state: dict[str, Any], env: VecEnv) -> BaseAlgorithm:
    """The model of the checkpoint ``state`` names, with its replay buffer and demonstrations, reseeded."""
    checkpoint = run / state["dir"]
    model = algo_class(config.algo).load(checkpoint / "model.zip", env=env, device="cpu",
                                         tensorboard_log=str(run / "tb"))  # fmt: skip
    if (checkpoint / "replay_buffer.npz").is_file():
        load_replay_buffer(getattr(model, "replay_buffer"), checkpoint / "replay_buffer.npz")  # noqa: B009
    _reload_demonstrations(model, run)
    model.set_random_seed(config.seed + state["timesteps"])
    return model


def _learn(
    model: BaseAlgorithm, config: VictimConfig, hooks: list[BaseCallback], extra: BaseCallback | None,
    resumed: bool,
) -> None:  # fmt: skip
    """RL from the model's step count to ``config.timesteps`` with the run's callbacks (``hooks``), the
    frozen actor while ``freeze_actor_steps`` last, and the caller's ``extra`` callback."""
    remaining = config.timesteps - model.num_timesteps
    if remaining <= 0:
        return
    frozen = model.num_timesteps < config.freeze_actor_steps
    frozen_actor = [FrozenActor(config.freeze_actor_steps)] if frozen else []
    callbacks = CallbackList([*hooks, *frozen_actor, *([extra] if extra is not None else [])])
    model.learn(total_timesteps=remaining, callback=callbacks, tb_log_name=config.algo.upper(),
                reset_num_timesteps=not resumed)  # fmt: skip


def _write_metrics(
    run: Path, config: VictimConfig, records: list[EpisodeRecord], train_seconds: float, eval_started: float
) -> None:
    """``metrics.json``: the final clean evaluation (``eval_started``: when it began, on perf_counter)."""
    metrics = episode_metrics(records)
    result = {
        "episodes": len(records),
        "seeds": [seeds.EVALUATION.start, seeds.EVALUATION.start + len(records) - 1],
        "scenario": config.scenario,
        "env": config.env,
        "metrics": {k: v.to_dict() for k, v in metrics.items()},
        "train_seconds": train_seconds,
        "eval_seconds": time.perf_counter() - eval_started,
        "records": [r.to_dict() for r in records],
    }
    atomic_write_text(run / "metrics.json", json.dumps(result, indent=2))


class Curve(BaseCallback):
    """Clean SR/CR/speed on fixed seeds every ``every`` training steps (0: never), evaluated in
    ``eval_env`` (SUMO in a subprocess); the points go to ``rows`` (a resumed run's come first), to
    ``path`` as CSV and to tensorboard. ``label`` names the run in the log."""

    def __init__(
        self, eval_env: VecEnv, path: Path, every: int, episodes: int, label: str,
        rows: list[dict[str, float]] | None = None,
    ) -> None:  # fmt: skip
        super().__init__()
        self.eval_env, self.path, self.label = eval_env, path, label
        self.every, self.episodes = every, episodes
        self.rows: list[dict[str, float]] = list(rows or [])

    def _on_step(self) -> bool:
        # A point at each multiple of ``every`` crossed (with n envs, num_timesteps moves n at a time).
        steps, n = self.num_timesteps, self.training_env.num_envs
        if self.every and steps // self.every > (steps - n) // self.every:
            self._point()
        return True

    def _point(self) -> None:
        recs = evaluate_vec(self.model, self.eval_env, self.episodes, seeds.CURVE.start)
        m = episode_metrics(recs)
        row = {"timesteps": self.num_timesteps, "SR": m["SR"].value, "CR": m["CR"].value,
               "AS": m["AS"].value, "AR": m["AR"].value, "episodes": len(recs)}  # fmt: skip
        self.rows.append(row)
        for k in ("SR", "CR", "AS", "AR"):
            self.logger.record(f"clean/{k}", row[k])
        _write_curve(self.path, self.rows)
        log.info("%s step %d: clean SR %.2f CR %.2f", self.label, self.num_timesteps, row["SR"], row["CR"])


class Checkpoints(BaseCallback):
    """A resumable checkpoint of the run folder ``run`` every ``every`` steps (0: only when asked),
    taken between rollouts (where no update is half done), with ``curve``'s points and the training time.

    ``start`` is the step training (re)starts at and ``train_seconds`` the training time before it; the
    clock of this session starts when the callback is made.
    """

    def __init__(self, run: Path, every: int, curve: Curve, start: int, train_seconds: float = 0.0) -> None:
        super().__init__()
        self.run, self.every, self.curve = run, every, curve
        self.last = self.rollout_start = start
        self.collecting = False
        self.before, self.started = train_seconds, time.perf_counter()

    def train_seconds(self) -> float:
        """Training time so far, earlier sessions of a resumed run included."""
        return self.before + time.perf_counter() - self.started

    def save(self, model: BaseAlgorithm) -> None:
        """Checkpoint ``model`` now (it is also how training ends or stops, outside ``learn``)."""
        # Not the points of a rewound rollout (see rewind).
        done = [row for row in self.curve.rows if row["timesteps"] <= model.num_timesteps]
        save_checkpoint(self.run, model, done, self.train_seconds())

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        self.rollout_start, self.collecting = self.model.num_timesteps, True
        if self.every and self.rollout_start - self.last >= self.every:
            self.save(self.model)
            self.last = self.rollout_start

    def _on_rollout_end(self) -> None:
        self.collecting = False

    def rewind(self) -> None:
        """Ctrl-C amid an on-policy rollout: it is lost, and the weights are still those at its start."""
        if self.collecting and isinstance(self.model, OnPolicyAlgorithm):
            self.model.num_timesteps = self.rollout_start


class FrozenActor(BaseCallback):
    """Keeps the actor's parameters (PPO's log-std too) out of the gradient for the first ``steps``."""

    def __init__(self, steps: int) -> None:
        super().__init__()
        self.steps = steps

    def _on_training_start(self) -> None:
        self._set(False)

    def _on_step(self) -> bool:
        # Strictly after: the update that ends the rollout reaching the limit is still frozen.
        steps, n = self.num_timesteps, self.training_env.num_envs
        if steps > self.steps >= steps - n:
            self._set(True)
        return True

    def _set(self, trainable: bool) -> None:
        for p in actor_parameters(self.model.policy, log_std=True):
            p.requires_grad_(trainable)


def _hyperparams(hyperparams: dict[str, Any]) -> dict[str, Any]:
    """The algorithm's kwargs, with ``policy_kwargs.activation_fn`` given by name (YAML holds no classes)."""
    out = dict(hyperparams)
    policy_kwargs = dict(out.get("policy_kwargs") or {})
    name = policy_kwargs.get("activation_fn")
    if isinstance(name, str):
        if name not in ACTIVATIONS:
            raise ValueError(f"unknown activation_fn {name!r}; choose one of {sorted(ACTIVATIONS)}")
        policy_kwargs["activation_fn"] = ACTIVATIONS[name]
        out["policy_kwargs"] = policy_kwargs
    return out


def _imitate(model: BaseAlgorithm, env: Any, config: VictimConfig, run: Path) -> None:
    """DAgger into the new model's policy, in the training env's process (libsumo: one simulation), with
    one row a round in ``imitation.csv``; RL's first reset reloads the simulation afterwards."""
    rows: list[dict[str, float]] = []

    def on_round(row: dict[str, Any]) -> None:
        rows.append(row)
        _write_curve(run / "imitation.csv", rows)

    result = dagger(env, model.policy, DaggerConfig(**config.imitation), on_round=on_round)
    if getattr(model, "bc_weight", 0.0) > 0:
        # Kept beside the checkpoints (too big for them) so that a resumed run has them too.
        np.savez_compressed(run / DEMONSTRATIONS, observations=result.observations, actions=result.actions)
        model.set_demonstrations(result.observations, result.actions)  # type: ignore[attr-defined]


def _reload_demonstrations(model: BaseAlgorithm, run: Path) -> None:
    """A resumed model's behaviour term gets the demonstrations DAgger left in the run folder."""
    if getattr(model, "bc_weight", 0.0) > 0:
        if not (run / DEMONSTRATIONS).is_file():
            raise ValueError(f"{run}: {DEMONSTRATIONS} is missing, which bc_weight needs; train the run anew")
        with np.load(run / DEMONSTRATIONS) as data:
            model.set_demonstrations(data["observations"], data["actions"])  # type: ignore[attr-defined]


def _write_curve(path: Path, rows: list[dict[str, float]]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def _close_quietly(vec_env: Any) -> None:
    """Close a SubprocVecEnv whose workers Ctrl-C may already have stopped (their pipes are gone)."""
    try:
        vec_env.close()
    except (EOFError, BrokenPipeError, ConnectionResetError):
        log.debug("evaluation workers were already gone")


def save_checkpoint(
    run: Path, model: BaseAlgorithm, curve: list[dict[str, float]], train_seconds: float
) -> None:
    """Write a resumable checkpoint of ``model`` into ``run`` (see the module docstring for the layout)."""
    steps = int(model.num_timesteps)
    pointer = run / CHECKPOINT
    if pointer.is_file() and json.loads(pointer.read_text())["timesteps"] == steps:
        return  # e.g. Ctrl-C right after a periodic checkpoint: it is already on disk
    root = run / "checkpoints"
    root.mkdir(exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".tmp-", dir=root))
    final = root / f"step-{steps:08d}"
    try:
        model.save(tmp / "model.zip")
        buffer = getattr(model, "replay_buffer", None)
        if buffer is not None:
            save_replay_buffer(buffer, tmp / "replay_buffer.npz")
        for item in tmp.iterdir():
            fsync_file(item)
        if final.exists():
            shutil.rmtree(final)  # left by a save interrupted before the pointer named it
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    state = {"timesteps": steps, "dir": f"checkpoints/{final.name}", "train_seconds": train_seconds,
             "curve": curve, "saved": time.strftime("%Y-%m-%dT%H:%M:%S%z")}  # fmt: skip
    atomic_write_text(pointer, json.dumps(state, indent=2))
    for old in root.iterdir():
        if old != final:
            shutil.rmtree(old, ignore_errors=True)


#: The arrays of SB3's replay buffers (``costs``: :class:`robustdrive.victims.fni.CostReplayBuffer`).
_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts", "costs")


def save_replay_buffer(buffer: ReplayBuffer, path: Path) -> None:
    """The filled part of a replay buffer as plain arrays (SB3's own save pickles the whole capacity)."""
    n = buffer.size()
    arrays = {
        k: getattr(buffer, k)[:n] for k in _BUFFER_ARRAYS if isinstance(getattr(buffer, k, None), np.ndarray)
    }
    np.savez(path, pos=buffer.pos, full=buffer.full, **arrays)


def load_replay_buffer(buffer: ReplayBuffer, path: Path) -> None:
    """Refill a freshly built replay buffer from :func:`save_replay_buffer`'s file (no unpickling)."""
    with np.load(path, allow_pickle=False) as data:
        for name in _BUFFER_ARRAYS:
            if name not in data:
                continue
            saved, target = data[name], getattr(buffer, name)
            if saved.shape[1:] != target.shape[1:] or len(saved) > len(target):
                raise ValueError(
                    f"{path}: {name} of shape {saved.shape} does not fit the buffer {target.shape}"
                )
            target[: len(saved)] = saved
        buffer.pos, buffer.full = int(data["pos"]), bool(data["full"])
