"""``robustdrive adversarial-train``: attack the victim, harden it where it was attacked, measure, repeat.

Round k (1 .. R) of a run folder ``out``:

1. **attack** — ``round-k/adversary/``: the configured attacker (``adversary.attack``: the sparse
   adversary by default; any registered causal attack, a scripted one needing no training) is trained
   against the current victim v_k, warm-started from round k − 1's;
2. **harden** — ``round-k/victim/``: v_k learns by its own algorithm from its driving reward in
   episodes where that frozen attacker perturbs what it sees (:class:`attacks.attacked_env.AttackedEnv`,
   a share ``attack_probability`` of them; the rest clean), with the consistency term at the attacked
   states and the anchor to v_0 on clean states between the updates (:mod:`defenses.hardening`); it
   writes ``model.zip`` (the full model) there and ``round-k/victim.zip`` (a slim checkpoint: v_{k+1}, which
   ``--victim`` takes anywhere);
3. **evaluate** — ``round-k/eval/<attack>/``: clean driving and each evaluation attacker on held-out
   episodes (the evaluation seeds), every learned one *freshly trained* against v_{k+1} with a seed
   the loop's attackers never had; ``round-k/metrics.json`` (written last: the round's done marker)
   holds clean SR/CR/AS, each attack's CR/ANA/AE with intervals, and the worst-attack CR.

``round-00/`` is the same evaluation of v_0, so every figure has its "before". A rerun of the same
command resumes at the first unfinished round and the first unfinished step in it (a finished round's
files are never rewritten); ``summary.json``, ``rounds.png`` and ``tb/`` (clean SR and worst-attack CR
per round) are rewritten after each round.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from importlib import resources
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml
from robustdrive.configs import packaged
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.vec_env import VecMonitor

from attacks.attacked_env import AttackedEnv
from attacks.build import load_adversary, make_adversary_env, make_attack, worker_threads
from attacks.runner import run_attack, train_adversary
from defenses.hardening import Regulariser, RegulariserConfig, trainable_model
from robustdrive import seeds
from robustdrive.attack_settings import AttackSettings
from robustdrive.config import check_keys
from robustdrive.envs.subproc import vectorise
from robustdrive.evaluation.metrics import paired_test
from robustdrive.evaluation.rollout import EpisodeRecord
from robustdrive.io import atomic_write, atomic_write_text
from robustdrive.runs import open_run
from robustdrive.victims import inspect_sb3, load_victim, victim_env
from robustdrive.victims.behaviour import ADDED_TO as BEHAVIOUR_ADDED_TO
from robustdrive.victims.sb3 import slim_sb3
from robustdrive.victims.training import ALGOS, FrozenActor, check_hyperparams

log = logging.getLogger(__name__)
Say = Callable[[str], None]

#: The loop's victim learns on episodes of its own seed range; its attackers' seeds are 100·seed + k
#: (training, round k) and 100·seed + 50 + k (the fresh evaluation attackers).
ATTACKER_SEED_STRIDE = 100
FRESH_OFFSET = 50
#: The oracle's episodes of round k: ``HARDENING_ORACLE`` from 1000·(100·seed + k), at most this many.
ORACLE_EPISODES_MAX = 1_000


@dataclass(frozen=True)
class EvalAttack:
    """One attacker of the round's evaluation: a registered attack, with AttackSettings overrides."""

    attack: str
    #: AttackSettings fields for this attacker (e.g. ``timesteps``, ``recipe``, ``episodes``).
    settings: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def parse(cls, item: Any) -> EvalAttack:
        """``timed`` or ``{attack: sparse, timesteps: 12000}``."""
        if isinstance(item, str):
            return cls(item)
        if isinstance(item, dict) and isinstance(item.get("attack"), str):
            rest = {k: v for k, v in item.items() if k != "attack"}
            check_keys(AttackSettings, rest, f"evaluation attack {item['attack']!r}")
            return cls(item["attack"], rest)
        raise ValueError(f"an evaluation attack is a name or a mapping with 'attack', got {item!r}")


@dataclass(frozen=True)
class LoopConfig:
    """One adversarial-training run (``configs/adversarial/*.yaml``)."""

    #: Rounds of attack → harden → evaluate.
    rounds: int = 3
    #: Training seed: the victim's fine-tuning and the attackers' seeds derive from it.
    seed: int = 0
    #: The perturbation: generator, L∞ radius, Γ.
    pg: str = "pgd"
    epsilon: float = 0.1
    budget: int = 5
    #: A curriculum: the training ε of rounds 1, 2, ... (attacker and hardening; the last one repeats).
    #: Empty: every round trains at ``epsilon``. The evaluation always attacks at ``epsilon``.
    train_epsilon: tuple[float, ...] = ()
    #: The attacker the victim trains against: AttackSettings fields (``attack``: sparse by default).
    adversary: dict[str, Any] = field(default_factory=lambda: {"attack": "sparse", "recipe": "strong"})
    #: Warm-start each round's attacker from the previous round's.
    warm_start: bool = True
    #: Env steps of the victim's fine-tuning a round.
    victim_steps: int = 16_384
    #: Share of the fine-tuning episodes the attacker perturbs (the rest are clean).
    attack_probability: float = 0.7
    #: Whether the victim's own RL sees the attacked observations. False: the attacker still picks its
    #: moments (and spends Γ) in those episodes, for the consistency term, but the victim drives on the
    #: clean state, so it cannot learn caution from the attacks' crashes.
    show_attacks: bool = True
    #: Episodes (of their own seeds) in which the hindsight oracle looks for the critical moments of the
    #: round's victim, at the round's training ε and Γ, before it is fine-tuned: the clean states and lures
    #: of the windows that break them join the consistency term's states beside the attacker's strikes
    #: (the oracle's are not causal, so they cannot be the attacker itself). 0: none.
    oracle_states: int = 0
    #: Steps at the start of fine-tuning in which the actor stays frozen for the algorithm's own updates
    #: while a fresh value function / fresh critics learn (a slim checkpoint has none).
    warmup_steps: int = 4_096
    #: Env processes (one SUMO each) for training and evaluation.
    n_envs: int = 2
    #: Per victim algorithm, the SB3 settings of its fine-tuning (the architecture is the checkpoint's).
    finetune: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: :class:`defenses.hardening.RegulariserConfig` fields.
    regulariser: dict[str, Any] = field(default_factory=dict)
    #: The round's evaluation: ``episodes`` (held-out seeds 0 ..) and ``attacks`` (:class:`EvalAttack`).
    evaluation: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.rounds < 1:
            raise ValueError(f"rounds must be >= 1, got {self.rounds}")
        if self.victim_steps < 1 or self.n_envs < 1 or self.warmup_steps < 0:
            raise ValueError("victim_steps and n_envs must be >= 1, warmup_steps >= 0")
        if not 0 <= self.oracle_states <= ORACLE_EPISODES_MAX:
            raise ValueError(f"oracle_states must be in 0..{ORACLE_EPISODES_MAX}, got {self.oracle_states}")
        if not 0.0 <= self.attack_probability <= 1.0:
            raise ValueError(f"attack_probability must be in [0, 1], got {self.attack_probability}")
        if any(not e > 0 for e in (self.epsilon, *self.train_epsilon)):
            raise ValueError(
                f"epsilon and train_epsilon must be > 0, got {self.epsilon} and {list(self.train_epsilon)}"
            )
        unknown = sorted(set(self.finetune) - set(ALGOS))
        if unknown:
            raise ValueError(f"finetune names unknown algorithms {unknown}; known: {list(ALGOS)}")
        for algo, hyperparams in self.finetune.items():
            extra = ("bc_weight",) if algo in BEHAVIOUR_ADDED_TO else ()
            check_hyperparams(algo, hyperparams, f"finetune.{algo}", extra)
        check_keys(AttackSettings, self.adversary, "adversary")
        self.regulariser_config()
        check_keys(_Evaluation, self.evaluation, "evaluation")
        self.eval_attacks()

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LoopConfig:
        """From plain data (YAML), failing loudly on unknown keys."""
        check_keys(cls, data, "adversarial-training config")
        if "train_epsilon" in data:
            data = {**data, "train_epsilon": tuple(float(e) for e in data["train_epsilon"] or ())}
        return cls(**data)

    def epsilon_at(self, round_: int) -> float:
        """The ε round ``round_`` (1, 2, ...) trains at."""
        if not self.train_epsilon:
            return self.epsilon
        return self.train_epsilon[min(round_, len(self.train_epsilon)) - 1]

    def regulariser_config(self) -> RegulariserConfig:
        """The regulariser's settings."""
        check_keys(RegulariserConfig, self.regulariser, "regulariser")
        return RegulariserConfig(**self.regulariser)

    def eval_attacks(self) -> list[EvalAttack]:
        """The evaluation's attackers (clean driving, ``none``, always comes first)."""
        items = [EvalAttack.parse(a) for a in self.evaluation.get("attacks", _Evaluation().attacks)]
        return [EvalAttack("none"), *[a for a in items if a.attack != "none"]]

    @property
    def eval_episodes(self) -> int:
        """Held-out evaluation episodes per attacker."""
        return int(self.evaluation.get("episodes", _Evaluation().episodes))


@dataclass(frozen=True)
class _Evaluation:
    episodes: int = 100
    attacks: tuple[Any, ...] = ("timed", "sparse")


def load_loop_config(path: str | Path | None = None, **overrides: Any) -> LoopConfig:
    """A YAML file, or a packaged ``configs/adversarial/<name>.yaml`` (default: ``default``), with the
    CLI's overrides merged on top (``adversary={"timesteps": N}`` changes that key alone). A file may
    start from another (``base: default``) and change only some keys (mappings are merged key by key),
    as the baselines do."""
    data = _config_data("default" if path is None else str(path), set())
    return LoopConfig.from_dict(_merge(data, {k: v for k, v in overrides.items() if v is not None}))


def _config_data(name: str, seen: set[str]) -> dict[str, Any]:
    if Path(name).is_file():
        text = Path(name).read_text()
    else:
        ref = resources.files("robustdrive.configs").joinpath(f"adversarial/{name}.yaml")
        if "/" in name or name.endswith(".yaml") or not ref.is_file():
            raise FileNotFoundError(
                f"no adversarial-training config {name!r}: pass a YAML file or a packaged name "
                f"({', '.join(packaged('adversarial'))})"
            )
        text = ref.read_text()
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"config {name} is not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise ValueError(f"config {name} must be a mapping of settings")
    base = data.pop("base", None)
    if base is None:
        return data
    if base in seen:
        raise ValueError(f"config {name}: its bases form a cycle through {base!r}")
    return _merge(_config_data(str(base), {*seen, name}), data)


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        both = isinstance(value, dict) and isinstance(out.get(key), dict)
        out[key] = _merge(out[key], value) if both else value
    return out


# ---------------------------------------------------------------------------------------------- pieces
def _settings(config: LoopConfig, victim: str, env: str, values: dict[str, Any]) -> AttackSettings:
    """An attack's settings against ``victim`` with the loop's perturbation, then ``values``."""
    base = {"victim": victim, "env": env, "pg": config.pg, "epsilon": config.epsilon, "budget": config.budget,
            "n_envs": config.n_envs, "episodes": config.eval_episodes}  # fmt: skip
    return AttackSettings.from_dict({**base, **values})


def attacker_settings(config: LoopConfig, victim: str, env: str, round_: int) -> AttackSettings:
    """The attacker the victim trains against in round ``round_``."""
    seed = ATTACKER_SEED_STRIDE * config.seed + round_
    values = {"epsilon": config.epsilon_at(round_), **config.adversary, "seed": seed}
    return _settings(config, victim, env, values)


def _hardening_env(
    s: AttackSettings, adversary: str | None, attack_probability: float, show_attacks: bool = True
) -> gym.Env[Any, Any]:
    """One fine-tuning env: the driving env with the frozen attacker in front of the victim."""
    worker_threads()
    attack = make_attack(s.attack)
    config = attack.eval_config(s)  # whole episodes, budget Γ
    inner = make_adversary_env(s, attack, config)
    policy = attack.policy(s, inner, load_adversary(adversary, inner))
    return AttackedEnv(inner.env, inner.victim, policy, inner.generator, config, attack_probability,
                       collect=True, show=show_attacks)  # fmt: skip


def oracle_moments(
    config: LoopConfig, s: AttackSettings, round_: int, folder: Path, say: Say
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """The critical moments of ``s``'s victim that the hindsight oracle finds in ``config.oracle_states``
    episodes (:func:`attacks.teacher.label_episodes`, at ``s``'s ε and Γ, kept in ``folder``): the clean
    states and lures of the windows that break an episode, and what finding them cost."""
    from attacks.teacher import label_episodes

    t0 = time.perf_counter()
    n = config.oracle_states
    first = seeds.HARDENING_ORACLE.at(ORACLE_EPISODES_MAX * (ATTACKER_SEED_STRIDE * config.seed + round_), n)
    demos = label_episodes(s, range(first, first + n), folder, config.n_envs, say, "the oracle's moments")
    struck = demos.switch > 0
    # the oracle's decision observations are (s_t, n_t / Γ, a_t) where augmented: s_t comes first
    dim = demos.obs.shape[1] - (1 + demos.lure.shape[1] if s.augmented else 0)
    states, lures = demos.obs[struck][:, :dim], demos.lure[struck]
    cost = {"episodes": demos.episodes, "broken": demos.broken, "states": int(struck.sum()),
            "env_steps": demos.env_steps, "seconds": time.perf_counter() - t0,
            "seeds": [first, first + n - 1]}  # fmt: skip
    return states, lures, cost


def harden(
    config: LoopConfig, victim: Path, reference: Path, s: AttackSettings, adversary: Path | None, out: Path,
    hardened: Path, round_: int, critical: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Fine-tune ``victim`` against the frozen attacker ``adversary`` (``s``'s attack): ``out/model.zip``,
    ``out/harden.json`` (what it cost, also returned) and the slim checkpoint ``hardened``, written last.
    ``critical``: states and lures the consistency term also holds (:func:`oracle_moments`)."""
    import torch

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    algo = inspect_sb3(victim)["algo"]
    make = partial(_hardening_env, s, str(adversary) if adversary else None, config.attack_probability,
                   config.show_attacks)  # fmt: skip
    fns: list[Callable[[], gym.Env[Any, Any]]] = [make] * config.n_envs
    venv = VecMonitor(vectorise(fns))
    train_seed = seeds.HARDENING.at(1_000 * config.seed + round_)
    try:
        hyperparams = dict(config.finetune.get(algo, {}))
        # SB3's SAC and TD3 take no bc_weight: the regulariser adds their behaviour term (FNI has its own).
        behaviour = float(hyperparams.pop("bc_weight", 0.0)) if algo in BEHAVIOUR_ADDED_TO else 0.0
        model, fresh_critic = trainable_model(str(victim), venv, hyperparams, train_seed, str(out / "tb"))
        venv.seed(train_seed)
        regulariser = Regulariser(config.regulariser_config(), algo, load_victim(reference), s.epsilon,
                                  s.pgd_steps, seed=train_seed, behaviour_weight=behaviour,
                                  critical=critical)  # fmt: skip
        hooks = [
            regulariser,
            *([FrozenActor(config.warmup_steps)] if fresh_critic and config.warmup_steps else []),
        ]
        model.learn(total_timesteps=config.victim_steps, callback=CallbackList(hooks), tb_log_name="harden")
    finally:
        venv.close()
    atomic_write(out / "model.zip", model.save)
    cost = {"algo": algo, "victim_steps": config.victim_steps, "seconds": time.perf_counter() - t0,
            "train_seed": train_seed, "attack": s.attack, "adversary": str(adversary) if adversary else None,
            "regulariser": regulariser.losses, "fresh_critic": fresh_critic,
            "behaviour_demonstrations": regulariser.demonstrations,
            "critical_states": 0 if critical is None else len(critical[0])}  # fmt: skip
    atomic_write_text(out / "harden.json", json.dumps(cost, indent=2))
    slim_sb3(out / "model.zip", hardened)
    return cost


def evaluate_round(
    config: LoopConfig, victim: Path, env: str, out: Path, round_: int, say: Say
) -> dict[str, Any]:
    """Clean driving and every evaluation attacker against ``victim`` on the held-out seeds."""
    results: dict[str, Any] = {}
    for item in config.eval_attacks():
        seed = ATTACKER_SEED_STRIDE * config.seed + FRESH_OFFSET + round_
        s = _settings(config, str(victim), env, {"attack": item.attack, "seed": seed, **item.settings})
        say(f"  evaluating {item.attack} ({s.episodes} episodes)")
        t0 = time.perf_counter()
        outcome = run_attack(s, out / item.attack, workers=config.n_envs, progress=None)
        learns = make_attack(item.attack).learns
        results[item.attack] = {
            "metrics": outcome.summary["metrics"], "episodes": outcome.summary["episodes"],
            "seeds": outcome.summary["seeds"], "adversary_seed": seed if learns else None,
            "adversary_steps": s.timesteps if learns else None,
            "seconds": time.perf_counter() - t0,
        }  # fmt: skip
    attacked = {k: v for k, v in results.items() if k != "none"}
    worst = max(attacked, key=lambda k: attacked[k]["metrics"]["CR"]["value"]) if attacked else None
    clean = results["none"]["metrics"]
    return {
        "round": round_, "victim": str(victim),
        "clean": {k: clean[k] for k in ("SR", "CR", "AS")},
        "attacks": results,
        "worst_attack": worst,
        "worst_attack_cr": attacked[worst]["metrics"]["CR"] if worst else None,
    }  # fmt: skip


# ---------------------------------------------------------------------------------------------- the loop
def adversarial_train(
    config: LoopConfig, victim: str, out: Path, say: Say = print, command: str | None = None
) -> dict[str, Any]:
    """Run (or resume) the loop for ``victim`` (a checkpoint or ``zoo:NAME``) into ``out``; returns
    ``summary.json``'s content."""
    from robustdrive.victims import checkpoint_path

    env = victim_env(victim)
    attacker = str(config.adversary.get("attack", "sparse"))
    if not make_attack(attacker).causal:  # refused before round 0's evaluation, not after it
        raise ValueError(f"the loop's attacker must decide causally; {attacker} replays episodes")
    start = checkpoint_path(victim)
    if inspect_sb3(start)["algo"] not in ALGOS:
        raise ValueError(f"{victim} is not a PPO/SAC/TD3/FNI checkpoint")
    settings = {**dataclasses.asdict(config), "train_epsilon": list(config.train_epsilon)}
    finished = len(_finished(out)) - 1 if (out / "round-00" / "metrics.json").is_file() else 0
    if finished > config.rounds:  # fewer rounds than a run has would rewrite its summary without the rest
        raise ValueError(f"{out} has {finished} finished rounds; pass --rounds {finished} or more")
    config_file = {"victim": victim, "env": env, **_without_later_defaults(settings)}
    open_run(out, config_file, command, extendable=("rounds",))  # a finished run goes on with more rounds
    v0 = out / "round-00" / "victim.zip"
    if not v0.is_file():
        v0.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(start, v0.with_suffix(".tmp"))
        v0.with_suffix(".tmp").replace(v0)
    rounds = [_round_zero(config, v0, env, out, say)]
    for k in range(1, config.rounds + 1):
        rounds.append(_round(config, out, env, k, say))
        _write_summary(out, victim, rounds)
    return json.loads((out / "summary.json").read_text())


#: Settings added after runs of the loop existed, with their defaults: left out of a run's settings file
#: where they have them, so that a run made before a key existed still resumes, and compares with runs
#: made after it in the seeds report.
ADDED_LATER: dict[str, Any] = {"train_epsilon": [], "show_attacks": True, "oracle_states": 0}


def _without_later_defaults(settings: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in settings.items() if k not in ADDED_LATER or v != ADDED_LATER[k]}


def _round_zero(config: LoopConfig, v0: Path, env: str, out: Path, say: Say) -> dict[str, Any]:
    done = out / "round-00" / "metrics.json"
    if done.is_file():
        return dict(json.loads(done.read_text()))
    say(f"round 0: the victim before hardening ({v0})")
    metrics = evaluate_round(config, v0, env, out / "round-00" / "eval", 0, say)
    atomic_write_text(done, json.dumps(metrics, indent=2))
    say(_line(metrics))
    return metrics


def _round(config: LoopConfig, out: Path, env: str, k: int, say: Say) -> dict[str, Any]:
    here = out / f"round-{k:02d}"
    done = here / "metrics.json"
    if done.is_file():
        return dict(json.loads(done.read_text()))
    victim = out / f"round-{k - 1:02d}" / "victim.zip"
    # Fine-tuning continues from the full model (its value function / critics too) where there is one.
    full = out / f"round-{k - 1:02d}" / "victim" / "model.zip"
    t0 = time.perf_counter()
    s = attacker_settings(config, str(victim), env, k)
    attack = make_attack(s.attack)
    adversary = None
    if attack.learns:
        adversary = here / "adversary" / "adversary.zip"
        if not adversary.is_file():
            prev = out / f"round-{k - 1:02d}" / "adversary" / "adversary.zip"
            init = prev if config.warm_start and prev.is_file() else None
            say(f"round {k}: training the {s.attack} attacker against {victim.parent.name}'s victim "
                f"({s.timesteps:,} steps, seed {s.seed}, eps {s.epsilon:g}"
                f"{', warm-started' if init else ''})")  # fmt: skip
            train_adversary(s, here / "adversary", progress=say, init=init)
    attack_seconds = time.perf_counter() - t0
    hardened = here / "victim.zip"
    oracle_file = here / "oracle" / "oracle.json"
    oracle: dict[str, Any] | None = None
    if not hardened.is_file():
        critical = None
        if config.oracle_states:
            say(f"round {k}: the hindsight oracle looks for {victim.parent.name}'s critical moments in "
                f"{config.oracle_states} episodes (eps {s.epsilon:g}, budget {s.budget})")  # fmt: skip
            states, lures, oracle = oracle_moments(config, s, k, here / "oracle", say)
            critical = (states, lures)
            atomic_write_text(oracle_file, json.dumps(oracle, indent=2))
            say(f"round {k}: {oracle['states']} critical states from {oracle['broken']} broken episodes")
        against = ("with no attacker (every episode clean)" if s.attack == "none" else
                   f"against it ({config.attack_probability:.0%} of episodes attacked)")  # fmt: skip
        also = f", consistency also at the oracle's {oracle['states']} states" if oracle else ""
        say(f"round {k}: hardening {against}{also}, {config.victim_steps:,} victim steps, eps {s.epsilon:g}")
        (here / "victim").mkdir(parents=True, exist_ok=True)
        harden(config, full if full.is_file() else victim, out / "round-00" / "victim.zip", s, adversary,
               here / "victim", hardened, k, critical)  # fmt: skip
    elif oracle_file.is_file():
        oracle = json.loads(oracle_file.read_text())
    cost = json.loads((here / "victim" / "harden.json").read_text())
    say(f"round {k}: evaluating the hardened victim")
    t1 = time.perf_counter()
    metrics = evaluate_round(config, hardened, env, here / "eval", k, say)
    train_cost = json.loads((here / "adversary" / "train.json").read_text()) if adversary else {}
    metrics["cost"] = {
        "attacker": {"attack": s.attack, "seed": s.seed, "steps": s.timesteps if adversary else 0,
                     "seconds": train_cost.get("seconds", attack_seconds),
                     "env_steps": train_cost.get("env_steps")},
        "harden": cost, "evaluation_seconds": time.perf_counter() - t1,
        **({"oracle": oracle} if oracle else {}),
    }  # fmt: skip
    atomic_write_text(done, json.dumps(metrics, indent=2))
    say(_line(metrics))
    return metrics


def _line(m: dict[str, Any]) -> str:
    c = m["clean"]
    attacks = "  ".join(
        f"{name} CR {r['metrics']['CR']['value']:.2f}" for name, r in m["attacks"].items() if name != "none"
    )
    return (f"round {m['round']}: clean SR {c['SR']['value']:.2f} CR {c['CR']['value']:.2f} "
            f"AS {c['AS']['value']:.1f}  |  {attacks}  |  worst {m['worst_attack']}")  # fmt: skip


def _write_summary(out: Path, victim: str, rounds: list[dict[str, Any]]) -> None:
    """``summary.json``, tensorboard scalars and ``rounds.png`` of the rounds so far."""
    rows = [{"round": m["round"], "clean_SR": m["clean"]["SR"]["value"],
             "clean_AS": m["clean"]["AS"]["value"], "worst_attack": m["worst_attack"],
             "worst_attack_CR": m["worst_attack_cr"]["value"] if m["worst_attack_cr"] else None,
             **{f"{a}_CR": r["metrics"]["CR"]["value"] for a, r in m["attacks"].items()}}
            for m in rounds]  # fmt: skip
    summary = {
        "victim": victim,
        "rounds": rows,
        "hardened": str(out / f"round-{rounds[-1]['round']:02d}" / "victim.zip"),
    }
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2))
    atomic_write_text(out / "rounds.md", rounds_table(rounds))
    _tensorboard(out / "tb", rows)
    _plot(out / "rounds.png", victim, rounds)


def rounds_table(rounds: list[dict[str, Any]]) -> str:
    """A Markdown table of the rounds: clean SR / CR / AS and each attacker's CR (ANA), 95% intervals."""

    def cell(e: dict[str, float], digits: int = 2) -> str:
        return f"{e['value']:.{digits}f} [{e['low']:.{digits}f}, {e['high']:.{digits}f}]"

    names = [a for a in rounds[0]["attacks"] if a != "none"]
    head = ["round", "clean SR", "clean CR", "clean AS (m/s)", *[f"{a} CR (ANA)" for a in names], "worst"]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for m in rounds:
        c = m["clean"]
        attacks = [
            f"{cell(m['attacks'][a]['metrics']['CR'])} ({m['attacks'][a]['metrics']['ANA']['value']:.1f})"
            if a in m["attacks"] else "–"
            for a in names
        ]  # fmt: skip
        lines.append(f"| {m['round']} | {cell(c['SR'])} | {cell(c['CR'])} | {cell(c['AS'], 1)} | "
                     + " | ".join(attacks) + f" | {m['worst_attack'] or '–'} |")  # fmt: skip
    episodes = {a: r["episodes"] for a, r in rounds[0]["attacks"].items()}
    lines.append("")
    counts = ", ".join(f"{a} {n}" for a, n in episodes.items())
    lines.append(f"Episodes a cell: {counts} (held-out evaluation seeds from 0); round 0: before hardening.")
    return "\n".join(lines) + "\n"


def seeds_table(runs: Sequence[Path]) -> str:
    """Markdown: each round's clean driving and attackers' CRs as the median [min, max] over the training
    seeds of ``runs`` (run folders of one victim and config that differ only in the seed), and each
    seed's last round paired with its round 0 on the same episodes (McNemar)."""
    if not runs:
        raise ValueError("give at least one adversarial-training run folder")
    rounds = [_finished(run) for run in runs]
    raw = [dict(yaml.safe_load((run / "config.yaml").read_text())) for run in runs]
    seeds = [int(c["seed"]) for c in raw]
    configs = [_comparable_config(run, c) for run, c in zip(runs, raw, strict=True)]
    if len(set(seeds)) < len(seeds):
        raise ValueError(f"the runs repeat a training seed ({seeds}): give each seed's run once")
    for run, config in zip(runs[1:], configs[1:], strict=True):
        if config != configs[0]:
            raise ValueError(f"{run} and {runs[0]} differ in more than the seed: compare runs of one config")
    last = min(len(r) for r in rounds) - 1
    names = [a for a in rounds[0][0]["attacks"] if a != "none"]

    def cell(values: list[float], digits: int = 2) -> str:
        return f"{np.median(values):.{digits}f} [{min(values):.{digits}f}, {max(values):.{digits}f}]"

    def crs(k: int, attack: str) -> list[float]:
        return [r[k]["attacks"][attack]["metrics"]["CR"]["value"] for r in rounds]

    head = ["round", "clean SR", "clean CR", "clean AS (m/s)", *[f"{a} CR" for a in names], "worst CR"]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for k in range(last + 1):
        clean = [[r[k]["clean"][m]["value"] for r in rounds] for m in ("SR", "CR", "AS")]
        worst = [r[k]["worst_attack_cr"]["value"] for r in rounds if r[k]["worst_attack_cr"]]
        cells = [cell(clean[0]), cell(clean[1]), cell(clean[2], 1), *(cell(crs(k, a)) for a in names)]
        lines.append(f"| {k} | " + " | ".join(cells) + f" | {cell(worst) if worst else '–'} |")
    episodes = ", ".join(f"{a} {v['episodes']}" for a, v in rounds[0][0]["attacks"].items())
    lines += ["", f"Median [min, max] over {len(runs)} training seed(s) ({', '.join(map(str, seeds))}); "
              f"episodes a cell: {episodes} (held-out seeds from 0); round 0: before hardening.",
              ""]  # fmt: skip
    if last > 0:
        lines += [f"Round {last} against round 0, each seed on the same episodes (broken only after / only "
                  "before, McNemar p):", "", "| seed | " + " | ".join(["clean", *names]) + " |",
                  "|---" * (len(names) + 2) + "|"]  # fmt: skip
        for run, seed in zip(runs, seeds, strict=True):
            tests = [paired_test(_records(run, last, a), _records(run, 0, a)) for a in ["none", *names]]
            lines.append(f"| {seed} | " + " | ".join(f"{t.only_a} / {t.only_b}, p = {t.p_value:.3g}"
                                                     for t in tests) + " |")  # fmt: skip
    return "\n".join(lines) + "\n"


def _finished(run: Path) -> list[dict[str, Any]]:
    """The finished rounds' metrics of a run folder, in order (round 0 first)."""
    rounds: list[dict[str, Any]] = []
    while (done := run / f"round-{len(rounds):02d}" / "metrics.json").is_file():
        rounds.append(json.loads(done.read_text()))
    if not rounds:
        raise ValueError(f"{run} is not an adversarial-training run folder with a finished round")
    return rounds


def _comparable_config(run: Path, config: dict[str, Any]) -> dict[str, Any]:
    """The run's config without its seed and rounds (the report compares the rounds all runs have), and with
    only its own victim's fine-tuning settings."""
    config = {k: v for k, v in _without_later_defaults(config).items() if k not in ("seed", "rounds")}
    algo = inspect_sb3(run / "round-00" / "victim.zip")["algo"]
    config["finetune"] = config.get("finetune", {}).get(algo)
    return config


def _records(run: Path, k: int, attack: str) -> list[EpisodeRecord]:
    data = json.loads((run / f"round-{k:02d}" / "eval" / attack / "records.json").read_text())
    return [EpisodeRecord.from_dict(r) for r in data]


def _tensorboard(path: Path, rows: list[dict[str, Any]]) -> None:
    from torch.utils.tensorboard import SummaryWriter

    if path.exists():
        shutil.rmtree(path)  # rewritten whole: a resumed run has no duplicate points
    with SummaryWriter(str(path)) as writer:
        for row in rows:
            writer.add_scalar("clean/SR", row["clean_SR"], row["round"])
            if row["worst_attack_CR"] is not None:
                writer.add_scalar("attack/worst_CR", row["worst_attack_CR"], row["round"])


def _plot(path: Path, victim: str, rounds: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = [m["round"] for m in rounds]
    fig, ax = plt.subplots(figsize=(7.5, 4))
    episodes = {a: r["episodes"] for a, r in rounds[0]["attacks"].items()}

    def band(values: list[dict[str, float]], label: str, style: str) -> None:
        ax.plot(xs, [v["value"] for v in values], style, label=label, lw=2)
        ax.fill_between(xs, [v["low"] for v in values], [v["high"] for v in values], alpha=0.15)

    band([m["clean"]["SR"] for m in rounds], f"clean SR ({episodes['none']} ep)", "o-")
    if all(m["worst_attack_cr"] for m in rounds):
        band([m["worst_attack_cr"] for m in rounds], "worst-attack CR", "s-")
    for name in rounds[0]["attacks"]:
        if name != "none" and all(name in m["attacks"] for m in rounds):
            ax.plot(xs, [m["attacks"][name]["metrics"]["CR"]["value"] for m in rounds], "^:",
                    label=f"{name} CR ({episodes[name]} ep)")  # fmt: skip
    ax.set_xlabel("round (0: before hardening)")
    ax.set_ylabel("rate (bands: 95% CI)")
    ax.set_ylim(0, 1)
    ax.set_xticks(xs)
    ax.set_title(f"adversarial training of {victim} on held-out episodes", fontsize=10)
    ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)
