"""One attack run: train the adversary (where the attack learns), evaluate it, write a run folder.

The run folder holds ``config.yaml`` (resolved settings), ``command.txt``, ``meta.json``,
``adversary.zip`` + ``monitor.csv`` + ``tb/`` (learned attacks), ``records/`` (per-episode records of
finished evaluation chunks, so an interrupted evaluation resumes), ``records.json`` and ``metrics.json``.
Evaluation runs in worker processes, one SUMO each; every episode depends on its seed only, so the
split over workers does not change a number.

The core reaches this module through the ``robustdrive.pipelines`` entry point ``attack``: the CLI,
``detect`` and the benchmark runner call :func:`run_attack` and :func:`train_adversary` with one
:class:`~robustdrive.attack_settings.AttackSettings`, and get the episode records back in memory.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
import yaml
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from attacks.adversary_env import AdversaryEnv
from attacks.build import load_adversary, make_adversary_env, make_attack, make_generator, worker_threads
from attacks.hindsight import Hindsight
from attacks.policies import DecisionPolicy
from robustdrive import registry, seeds
from robustdrive.attack_settings import AttackSettings
from robustdrive.envs.scenario import load_scenario
from robustdrive.envs.subproc import vectorise
from robustdrive.evaluation import EpisodeRecord, PairedTest, attack_metrics, paired_test
from robustdrive.evaluation.metrics import intervention_metrics, query_metrics
from robustdrive.evaluation.parallel import map_parallel
from robustdrive.io import atomic_write, atomic_write_text
from robustdrive.runs import open_run

log = logging.getLogger(__name__)


class _Progress(BaseCallback):
    """A line every sixth of training: steps, episodes, the recent mean reward (the collision rate)."""

    def __init__(self, total: int, label: str, say: Callable[[str], None]) -> None:
        super().__init__()
        self.total, self.label, self.say = total, label, say
        self.every = max(1, total // 6)
        self.next = self.every
        self.episodes = self.start = 0

    def _on_training_start(self) -> None:
        self.start = self.num_timesteps  # a warm-started adversary counts on from its earlier training

    def _on_step(self) -> bool:
        self.episodes += sum("episode" in info for info in self.locals["infos"])
        steps = self.num_timesteps - self.start
        if steps >= self.next:
            self.next += self.every
            recent = [e["r"] for e in self.model.ep_info_buffer or []]  # SB3 keeps the last 100
            rate = sum(recent) / len(recent) if recent else 0.0
            self.say(f"adversary step {steps}/{self.total}: {self.episodes} episodes, "
                     f"mean reward (last 100: {self.label}) {rate:.2f}")  # fmt: skip
        return True


def _training_env(s: AttackSettings) -> AdversaryEnv:
    """One of the adversary's training envs (in a worker process when there are several)."""
    worker_threads()
    attack = make_attack(s.attack)
    return make_adversary_env(s, attack, attack.train_config(s))


def training_envs(s: AttackSettings, monitor: Path) -> VecEnv:
    """``s.n_envs`` training envs, each in its own process when more than one (libsumo holds one
    simulation a process), under one monitor file: env ``i`` is seeded ``seed + i`` by SB3."""
    fns: list[Callable[[], gym.Env[Any, Any]]] = [partial(_training_env, s) for _ in range(s.n_envs)]
    return VecMonitor(vectorise(fns), str(monitor))


#: Samples per PPO update, as SB3's default (2,048 steps of one env): ``n_steps`` per env is this / n_envs.
ROLLOUT_SAMPLES = 2048


def train_adversary(
    s: AttackSettings, out: Path, progress: Callable[[str], None] | None = None, init: Path | None = None
) -> Path:
    """Train the attack's PPO adversary for ``s.timesteps`` steps; returns ``out/adversary.zip``.

    ``init``: continue from this trained adversary (its weights and optimiser: a warm start, e.g. the
    previous round's in adversarial training) instead of a fresh policy; the teacher and the switch's
    initial bias then do not apply.

    With ``n_envs`` env processes, each collects ``2048 / n_envs`` steps a rollout (unless
    ``hyperparams`` say otherwise), so an update sees as many samples as SB3's default one-env PPO.
    With ``s.teacher`` the oracle's demonstrations (:mod:`attacks.teacher`, labelled in ``n_envs``
    processes) are cloned into the policy first; with ``s.calibrate_episodes`` the switch's threshold is
    set last (:mod:`attacks.calibration`).
    """
    import torch
    from stable_baselines3 import PPO

    from attacks import teacher

    torch.set_num_threads(1)
    out.mkdir(parents=True, exist_ok=True)
    if s.learner == "trees":
        if init is not None:
            raise ValueError(
                "--learner trees does not warm-start from an earlier adversary; train it afresh "
                "(adversarial training: warm_start: false)"
            )
        return _train_trees(s, out, progress)
    t0 = time.perf_counter()
    demos = teacher.demonstrations(s, s.n_envs, progress) if s.teacher and init is None else None
    env = training_envs(s, out / "monitor.csv")
    label = "collisions caused" if s.counterfactual else "collision rate"
    callback = _Progress(s.timesteps, label, progress) if progress is not None else None
    hyperparams = {"n_steps": ROLLOUT_SAMPLES // s.n_envs, **s.hyperparams}
    seed = seeds.ADVERSARY_TRAINING.at(s.seed)
    if init is not None:
        model = PPO.load(init, env=env, device="cpu", tensorboard_log=str(out / "tb"))
        model.set_random_seed(seed)
    else:
        model = PPO("MlpPolicy", env, seed=seed, device="cpu", tensorboard_log=str(out / "tb"), verbose=0,
                    **hyperparams)  # fmt: skip
    if s.switch_bias and init is None:
        with torch.no_grad():
            model.policy.action_net.bias[0] = s.switch_bias  # type: ignore[operator]
    cost: dict[str, Any] = {"timesteps": s.timesteps, "warm_start": str(init) if init else None}
    if demos is not None:
        cost |= teacher.summary(demos)
        cost["clone_loss"] = teacher.clone(model.policy, demos, seed, s.clone_balance)
        if progress:
            progress(f"cloned the oracle's {cost['teacher_attacks']} attacks in {demos.episodes} episodes "
                     f"(loss {cost['clone_loss']:.3f})")  # fmt: skip

        def reclone(d: teacher.Demonstrations, r: int) -> tuple[Any, str]:
            cost["clone_loss"] = teacher.clone(model.policy, d, seed + 1 + r, s.clone_balance)
            return model, f" (loss {cost['clone_loss']:.3f})"

        _dagger_rounds(s, model, demos, out, cost, reclone, "clone", progress)
        if progress and s.timesteps > 0:
            progress("RL fine-tuning")
    try:
        if s.timesteps > 0:
            model.learn(total_timesteps=s.timesteps, callback=callback, reset_num_timesteps=init is None)
        cost["env_steps"] = (
            sum(env.get_attr("env_steps"))
            + cost.get("teacher_env_steps", 0)
            + cost.get("dagger_env_steps", 0)
        )
    finally:
        env.close()
    return _finish_training(s, model, cost, out, t0, progress)


def _train_trees(s: AttackSettings, out: Path, progress: Callable[[str], None] | None) -> Path:
    """The ``trees`` learner: boosted trees on the teacher's labels, refitted on each DAgger round's."""
    from attacks import teacher
    from attacks.trees import TreeAdversary

    t0 = time.perf_counter()
    demos = teacher.demonstrations(s, s.n_envs, progress)
    env = _training_env(s)  # only for its spaces
    spaces = cast(gym.spaces.Box, env.observation_space), cast(gym.spaces.Box, env.action_space)
    state_dim = int(np.prod(env.env.observation_space.shape or ()))  # the driving env's: s_t leads
    env.close()
    v_max = load_scenario(s.scenario).ego_max_speed
    seed = seeds.ADVERSARY_TRAINING.at(s.seed)

    def fit(d: teacher.Demonstrations) -> TreeAdversary:
        return TreeAdversary.fit(d.obs, d.switch, d.lure, *spaces, state_dim, v_max, seed)

    model = fit(demos)
    cost: dict[str, Any] = {"learner": "trees", "timesteps": 0, **teacher.summary(demos)}
    if progress:
        progress(
            f"fitted trees to the oracle's {cost['teacher_attacks']} attacks in {demos.episodes} episodes"
        )
    model = _dagger_rounds(s, model, demos, out, cost, lambda d, r: (fit(d), ""), "trees", progress)
    cost["env_steps"] = cost.get("teacher_env_steps", 0) + cost.get("dagger_env_steps", 0)
    return _finish_training(s, model, cost, out, t0, progress)


def _dagger_rounds(
    s: AttackSettings,
    model: Any,
    demos: Any,
    out: Path,
    cost: dict[str, Any],
    refit: Callable[[Any, int], tuple[Any, str]],
    name: str,
    progress: Callable[[str], None] | None,
) -> Any:
    """DAgger's ``s.dagger_rounds`` rounds (none without ``s.dagger_episodes``): the oracle relabels the
    adversary's own episodes, and ``refit(all labels, round)`` returns the adversary refitted on them and a
    detail for the progress line; counted in ``cost``. Returns the last adversary."""
    from attacks import teacher

    for r in range(s.dagger_rounds if s.dagger_episodes else 0):
        relabelled = teacher.dagger(s, model, out / "dagger", r, progress)
        demos = teacher.Demonstrations.join([demos, relabelled])
        cost["dagger_env_steps"] = cost.get("dagger_env_steps", 0) + relabelled.env_steps
        cost[f"dagger_round{r + 1}"] = {"episodes": relabelled.episodes, "broken": relabelled.broken,
                                        "decisions": len(relabelled.obs),
                                        "attacks": int((relabelled.switch > 0).sum())}  # fmt: skip
        model, detail = refit(demos, r)
        if progress:
            progress(f"DAgger round {r + 1}: the {name} broke {relabelled.broken}/{relabelled.episodes}; "
                     f"refitted on {len(demos.obs)} decisions{detail}")  # fmt: skip
    return model


def _finish_training(s: AttackSettings, model: Any, cost: dict[str, Any], out: Path, t0: float,
                     progress: Callable[[str], None] | None) -> Path:  # fmt: skip
    """Calibrate the switch (``s.calibrate_episodes``), then save the adversary and ``train.json``."""
    if s.calibrate_episodes:
        from attacks.calibration import calibrate_switch

        cost["calibration"] = calibrate_switch(s, model, out / "calibration", evaluate_attack, progress)
        cost["env_steps"] += cost["calibration"]["env_steps"]
    cost["seconds"] = time.perf_counter() - t0
    path = out / "adversary.zip"
    atomic_write(path, model.save)
    atomic_write_text(out / "train.json", json.dumps(cost, indent=2))
    return path


def recalibrated(
    s: AttackSettings, adversary: Path, out: Path, progress: Callable[[str], None] | None = None
) -> Path:
    """``adversary`` with its switch's threshold set anew on the calibration episodes played with Γ_test
    attacks (``out/adversary.zip``; what each offset got in ``out/calibration.json``). The offsets are
    relative to its threshold as saved, so an adversary calibrated for Γ keeps it where Γ_test = Γ."""
    from attacks.calibration import SavedSwitch, calibrate_switch
    from attacks.trees import TreeAdversary, is_tree_adversary

    model = TreeAdversary.load(adversary) if is_tree_adversary(adversary) else SavedSwitch(adversary)
    if progress:
        progress(f"setting the switch's threshold for Γ_test = {s.gamma_test} on {s.calibrate_episodes} "
                 "calibration episodes")  # fmt: skip
    result = calibrate_switch(s, model, out, evaluate_attack, progress, budget_test=s.gamma_test)
    path = out / "adversary.zip"
    atomic_write(path, model.save)
    atomic_write_text(out / "calibration.json", json.dumps({"adversary": str(adversary), **result}, indent=2))
    return path


#: Replaces an attack's decision policy for an evaluation (an ablation of it); picklable for workers.
PolicyWrapper = Callable[[DecisionPolicy], DecisionPolicy]


def _evaluate_chunk(
    s: AttackSettings, adversary: str | None, wrap: PolicyWrapper | None, chunk: range
) -> list[EpisodeRecord]:
    worker_threads()
    attack = make_attack(s.attack)
    env = make_adversary_env(s, attack, attack.eval_config(s))
    if isinstance(attack, Hindsight):
        attack.keep = True  # its env is built from s, so what it learns of an episode is kept under s
    try:
        policy = attack.policy(s, env, load_adversary(adversary, env))
        if wrap is not None:
            policy = wrap(policy)
        return [attack.evaluate_episode(s, env, policy, seed) for seed in chunk]
    finally:
        env.close()


def evaluate_attack(
    s: AttackSettings,
    adversary: Path | None,
    out: Path,
    workers: int = 1,
    on_chunk: Callable[[int], None] | None = None,
    wrap: PolicyWrapper | None = None,
) -> list[EpisodeRecord]:
    """Seeded evaluation episodes, in chunks over processes; finished chunks in ``out/records`` are reused.

    ``wrap``: evaluate the attack's decision policy as this function returns it (e.g. with another lure).
    """
    chunk_dir = out / "records"
    chunk_dir.mkdir(parents=True, exist_ok=True)
    first, n = s.eval_seed, s.episodes
    size = max(1, min(10, -(-n // max(1, workers))))
    chunks = [range(a, min(a + size, first + n)) for a in range(first, first + n, size)]
    done: dict[int, list[EpisodeRecord]] = {}
    todo = []

    def chunk_path(c: range) -> Path:
        return chunk_dir / f"{c.start:06d}-{c.stop - 1:06d}.json"

    for c in chunks:
        path = chunk_path(c)
        if path.is_file():
            done[c.start] = [EpisodeRecord.from_dict(d) for d in json.loads(path.read_text())]
            if on_chunk:
                on_chunk(len(c))
        else:
            todo.append(c)

    def finish(c: range, records: list[EpisodeRecord]) -> None:
        atomic_write_text(chunk_path(c), json.dumps([r.to_dict() for r in records]))
        done[c.start] = records
        if on_chunk:
            on_chunk(len(c))

    fn = partial(_evaluate_chunk, s, str(adversary) if adversary else None, wrap)
    map_parallel(fn, todo, workers, finish)
    return [r for start in sorted(done) for r in done[start]]


def record_pictures(s: AttackSettings, adversary: Path | None, out: Path, k: int) -> list[Path]:
    """PNGs of the first ``k`` evaluation episodes (:mod:`attacks.record`) into ``out/episodes``."""
    from attacks.record import plot_episode, record_episode

    attack = make_attack(s.attack)
    env = make_adversary_env(s, attack, attack.eval_config(s))
    paths = []
    try:
        policy = attack.policy(s, env, load_adversary(str(adversary) if adversary else None, env))
        for seed in range(s.eval_seed, s.eval_seed + k):
            record, tracks = record_episode(env, policy, seed)
            outcome = "collision" if record.collision else "no collision"
            title = (f"{s.attack} ({s.pg}, ε {s.epsilon:g}, Γ {s.gamma_test}) on {s.victim}, seed {seed}: "
                     f"{outcome}, {record.attacks} attacks")  # fmt: skip
            paths.append(plot_episode(record, tracks, out / "episodes" / f"seed-{seed:06d}.png", title))
    finally:
        env.close()
    return paths


def prepare(s: AttackSettings, root: Path, workers: int = 1,
            progress: Callable[[str], None] | None = None) -> AttackSettings:  # fmt: skip
    """The settings with what they need fitted first, found in or fitted into ``root`` (per victim): the
    defenses' detectors (:func:`robustdrive.defense.prepared`) and, for ``--pg surrogate`` without a
    file, the victim's surrogate."""
    from robustdrive import defense

    s = defense.prepared(s, root, workers, progress)
    if s.pg == "surrogate" and s.surrogate is None:
        s = dataclasses.replace(s, surrogate=str(fitted_surrogate(s, root, progress)))
    return s


def check(s: AttackSettings) -> None:
    """Fail on settings that cannot run, before anything is written or trained (a grid checks every cell
    before its first job): an unknown generator, a threshold calibration for an attack without a switch.
    (The generator is built only once :func:`prepare` has fitted what it loads: a detector, a surrogate.)"""
    registry.load(registry.PERTURBATIONS, s.pg)
    if s.calibrate_episodes and not make_attack(s.attack).has_switch(s):
        raise ValueError(f"--calibrate-episodes sets a learned switch's threshold; {s.attack} has none")


def pending_labels(s: AttackSettings) -> tuple[str, int] | None:
    """The teacher store a training of ``s`` labels into and how many of its episodes it still lacks
    (``None``: no teacher), so that a grid's ETA counts a shared store's labels once, and a stored one not."""
    if not s.teacher:
        return None
    from attacks import teacher

    return str(teacher.store(s)), teacher.unlabelled(s)


def needs_preparing(s: AttackSettings) -> bool:
    """Whether :func:`prepare` has anything to fit for ``s``."""
    return bool(s.defenses) or (s.pg == "surrogate" and s.surrogate is None)


def fitted_surrogate(s: AttackSettings, root: Path, progress: Callable[[str], None] | None = None) -> Path:
    """The victim's surrogate for ``s``' query budget and ε under ``root`` (fitted there if missing)."""
    from attacks.blackbox import SurrogateFit, fit_surrogate
    from attacks.build import load_attack_victim
    from robustdrive.victims import victim_root

    fit = SurrogateFit() if s.queries is None else SurrogateFit(queries=s.queries)
    path = victim_root(root, s.victim) / "surrogates" / f"q{fit.queries}-eps{s.epsilon:g}.pt"
    if path.is_file():
        return path
    if progress:
        progress(f"fitting a surrogate of {s.victim} from {fit.queries} victim queries into {path}")
    assert s.env is not None
    env = gym.make(s.env, scenario=s.scenario)
    try:
        model = fit_surrogate(load_attack_victim(s.victim, env), env, fit, s.epsilon, progress)
    finally:
        env.close()
    model.save(path)
    return path


def _query_cost(s: AttackSettings, records: list[EpisodeRecord]) -> dict[str, Any] | None:
    """A black-box generator's victim queries: per attacked step and in all, with the surrogate's fit."""
    if not getattr(make_generator(s), "black_box", False):
        return None
    from attacks.blackbox import surrogate_cost

    per_step = [t.queries for r in records for t in r.trace if t.attacked and not t.forced]
    out: dict[str, Any] = {"per_attacked_step": sum(per_step) / len(per_step) if per_step else 0.0,
                           "attacked_steps": len(per_step), "attack_total": sum(per_step)}  # fmt: skip
    if s.surrogate is not None:
        out["surrogate_fit"] = surrogate_cost(s.surrogate)
    return out


def summary(s: AttackSettings, records: list[EpisodeRecord], adversary: Path | None = None) -> dict[str, Any]:
    """Metrics with their intervals and what they rest on (with defenses, how often they intervened:
    ``intervention_steps`` per step, ``intervention_episodes`` episodes with at least one; black-box
    generators, the victim queries they made)."""
    metrics = attack_metrics(records)
    if s.defenses:
        metrics |= intervention_metrics(records)
    queries = _query_cost(s, records)
    if queries is not None:
        metrics |= query_metrics(records)
    return {
        "attack": s.attack,
        "victim": s.victim,
        "env": s.env,
        "scenario": s.scenario,
        "pg": s.pg,
        "epsilon": s.epsilon,
        "budget": s.budget,
        "budget_test": s.gamma_test,
        "episodes": len(records),
        "seeds": [s.eval_seed, s.eval_seed + len(records) - 1],
        "adversary_seed": s.seed,
        "adversary": str(adversary) if adversary else None,
        "defenses": list(s.defenses),
        **({"victim_queries": queries} if queries is not None else {}),
        "metrics": {k: v.to_dict() for k, v in metrics.items()},
    }


@dataclass(frozen=True)
class AttackOutcome:
    """What an attack run gives back: its summary (``metrics.json``) and its episode records."""

    summary: dict[str, Any]
    records: list[EpisodeRecord]


def run_name(s: AttackSettings) -> str:
    """The attack part of a run folder's name: attack, generator, ε, Γ / Γ_test, adversary seed, and the
    recipe of a learned attack unless it is the paper's (the names runs had before recipes existed)."""
    recipe = f"__{s.recipe}" if s.recipe != "paper" and make_attack(s.attack).learns else ""
    name = f"{s.attack}__{s.pg}__eps{s.epsilon:g}__G{s.budget}-{s.gamma_test}__s{s.seed}{recipe}"
    if s.defenses:
        from robustdrive.defense import label

        name += f"__def-{label(s.defenses)}"
    if s.alarm_penalty:
        name += f"__alarm{s.alarm_penalty:g}"
    return name


def default_folder(s: AttackSettings, root: Path = Path("runs/attacks")) -> Path:
    """``root/<victim>__<run name>``: where ``robustdrive attack`` keeps a run unless told (``--out``)."""
    return root / f"{Path(s.victim.split(':', 1)[-1]).stem}__{run_name(s)}"


@dataclass(frozen=True)
class Comparison:
    """Another attack run on the same seeded episodes, and the paired test of this attack against it."""

    attack: str
    summary: dict[str, Any]
    test: PairedTest


def compare_attacks(
    s: AttackSettings,
    records: list[EpisodeRecord],
    names: list[str],
    out: Path,
    workers: int = 1,
    progress: Callable[[str], None] | None = None,
) -> list[Comparison]:
    """Run each attack in ``names`` with the same settings and seeds (``out/compare/<name>``, resumable)
    and test this run's collisions (``records``) against each, episode by episode."""
    results = []
    for name in names:
        other = make_attack(name).without_idle_calibration(dataclasses.replace(s, attack=name))
        if progress:
            progress(f"comparing with {name} on the same {s.episodes} episodes")
        outcome = run_attack(other, out / "compare" / name, workers=workers, progress=progress)
        results.append(Comparison(name, outcome.summary, paired_test(records, outcome.records)))
    table = [{"attack": c.attack, "metrics": c.summary["metrics"], "paired_test": c.test.to_dict()}
             for c in results]  # fmt: skip
    atomic_write_text(out / "compare.json", json.dumps(table, indent=2))
    return results


def run_attack(
    s: AttackSettings,
    out: Path,
    workers: int = 1,
    adversary: Path | None = None,
    progress: Callable[[str], None] | None = None,
    on_chunk: Callable[[int], None] | None = None,
    record: int = 0,
) -> AttackOutcome:
    """Train (unless ``adversary`` is given or already in ``out``), evaluate, write the run folder.

    ``record``: also draw the first ``record`` evaluation episodes as PNGs (``out/episodes``).
    """
    attack = make_attack(s.attack)
    check(s)
    make_generator(s)  # and one that cannot be built fails here, before anything is written
    if record and not attack.causal:
        raise ValueError(f"--record draws causal attacks; {s.attack}'s episodes are in records.json")
    open_run(out, s.to_dict())
    if attack.learns and adversary is None:
        adversary = out / "adversary.zip"
        if adversary.is_file():
            if progress:
                progress(f"reusing the trained adversary in {adversary}")
        else:
            train_adversary(s, out, progress)
    if s.recalibrate and adversary is not None:
        adversary = recalibrated(s, adversary, out / "recalibrated", progress)
    records = evaluate_attack(s, adversary, out, workers, on_chunk)
    result = summary(s, records, adversary)
    atomic_write_text(out / "records.json", json.dumps([r.to_dict() for r in records]))
    atomic_write_text(out / "metrics.json", json.dumps(result, indent=2))
    if record:
        record_pictures(s, adversary, out, record)
    return AttackOutcome(result, records)


def seeds_table(runs: Sequence[Path]) -> str:
    """Markdown: run folders of one attack that differ only in the adversary seed (``robustdrive attack
    --seed K``), a row each (CR with its 95% interval, ANA, AE, and the paired test against every attack
    it was compared with on the same episodes, ``--compare``) and their mean ± sd: a learned attack's
    result rests on its seeds, not on one. A non-causal oracle among the compared gets the mean's ratio."""
    if not runs:
        raise ValueError("give at least one attack run folder")
    configs, results, compared = [], [], []
    for run in runs:
        if not (run / "config.yaml").is_file():
            raise ValueError(f"{run} is not an attack run folder (no config.yaml)")
        if not (run / "metrics.json").is_file():
            raise ValueError(
                f"{run} has not finished (no metrics.json): rerun its attack command to resume it"
            )
        configs.append(AttackSettings.from_dict(yaml.safe_load((run / "config.yaml").read_text())))
        results.append(json.loads((run / "metrics.json").read_text()))
        table = json.loads((run / "compare.json").read_text()) if (run / "compare.json").is_file() else []
        compared.append({c["attack"]: c for c in table})
    seeds = [c.seed for c in configs]
    if len(set(seeds)) < len(seeds):
        raise ValueError(f"the runs repeat an adversary seed ({seeds}): give each seed's run once")
    for run, config in zip(runs[1:], configs[1:], strict=True):
        differ = [f.name for f in dataclasses.fields(config)
                  if f.name != "seed" and getattr(config, f.name) != getattr(configs[0], f.name)]  # fmt: skip
        if differ:
            raise ValueError(f"{run} and {runs[0]} differ in more than the seed ({', '.join(differ)}): "
                             "report runs of one attack")  # fmt: skip
    names = list(dict.fromkeys(name for c in compared for name in c))

    def rate(m: dict[str, Any]) -> str:
        return f"{m['value']:.2f} [{m['low']:.2f}, {m['high']:.2f}]"

    def spread(values: list[float]) -> str:
        sd = f"{np.std(values, ddof=1):.3f}" if len(values) > 1 else "–"
        return f"{np.mean(values):.3f} ± {sd}"

    head = ["adversary seed", "CR [95% CI]", "ANA", "AE", *(f"{n}: CR; only this / only {n}, McNemar p"
                                                         for n in names)]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for seed, result, against in zip(seeds, results, compared, strict=True):
        m = result["metrics"]
        cells = [str(seed), rate(m["CR"]), f"{m['ANA']['value']:.2f}", f"{m['AE']['value']:.2f}"]
        for name in names:
            if name not in against:
                cells.append("–")
                continue
            t = against[name]["paired_test"]
            cells.append(f"{against[name]['metrics']['CR']['value']:.2f}; {t['only_a']} / {t['only_b']}, "
                         f"p = {t['p_value']:.2g}")  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    crs = [r["metrics"]["CR"]["value"] for r in results]
    anas = [r["metrics"]["ANA"]["value"] for r in results]
    aes = [r["metrics"]["AE"]["value"] for r in results]
    lines.append(f"| mean ± sd | {spread(crs)} | {np.mean(anas):.2f} | {spread(aes)} |" + " |" * len(names))
    first = results[0]
    recipe = f" ({configs[0].recipe})" if make_attack(first["attack"]).learns else ""
    lo, hi = first["seeds"]
    what = (f"{first['attack']}{recipe} against {first['victim']}: {first['pg']}, ε {first['epsilon']:g}, "
            f"Γ {first['budget']}, Γ_test {first['budget_test']}")  # fmt: skip
    lines += ["", f"{what}; {len(runs)} adversary seed(s) ({', '.join(map(str, seeds))}), each on "
              f"{first['episodes']} episodes (seeds {lo}–{hi}), the compared attacks on the same; 95% Wilson "
              "intervals, mean ± sd (sample) over the seeds."]  # fmt: skip
    for name in names:
        ceiling = np.mean([c[name]["metrics"]["CR"]["value"] for c in compared if name in c])
        if make_attack(name).causal or ceiling == 0:
            continue
        lines.append(
            f"Mean CR {np.mean(crs):.3f} = {np.mean(crs) / ceiling:.2f} × the {name} oracle's {ceiling:.2f}."
        )
    return "\n".join(lines) + "\n"
