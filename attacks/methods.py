"""The attacks by name (the ``robustdrive.attacks`` entry points): how each is trained and evaluated.

An attack says which AdversaryEnv it trains in (if it learns), which one it is evaluated in, and which
decision policy drives the evaluation. The sparse adversary, UA and AMA differ only in their
AdversaryConfig; RA, ``timed`` and ``none`` are scripted policies in the same loop.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from attacks.adversary_env import AdversaryConfig
from attacks.policies import BrakeTimed, DecisionPolicy, Learned, NoAttack, RandomLure, run_attacked_episode
from robustdrive.config import check_keys

if TYPE_CHECKING:
    from collections.abc import Callable
    from pathlib import Path

    from robustdrive.evaluation import EpisodeRecord


@dataclass(frozen=True)
class AttackSettings:
    """Everything that defines one attack run (written to the run folder's ``config.yaml``)."""

    #: Registered attack name (``robustdrive attack --help`` lists them).
    attack: str = "sparse"
    #: Victim checkpoint or ``zoo:NAME``.
    victim: str = "zoo:ppo-paper"
    #: Gymnasium id of the driving env (``None``: inferred from the victim's observation size).
    env: str | None = None
    #: Scenario preset or YAML path.
    scenario: str = "default"
    #: Perturbation generator (``robustdrive.perturbations`` entry point): fgsm or pgd.
    pg: str = "fgsm"
    #: L∞ radius of the perturbation, in observation units.
    epsilon: float = 0.1
    #: PGD's gradient steps.
    pgd_steps: int = 10
    #: Γ, attacks an episode while the adversary trains.
    budget: int = 5
    #: Γ_test, attacks an episode in evaluation (``None``: Γ).
    budget_test: int | None = None
    #: Adversary training steps (the paper: 12,000, SB3 PPO defaults).
    timesteps: int = 12_000
    #: Seed of the adversary's training (model and env).
    seed: int = 0
    #: Evaluation episodes, seeds ``eval_seed ..``.
    episodes: int = 100
    eval_seed: int = 0
    #: Ablations: the adversary sees (s, n, a) (paper) or s alone; trajectory clipping on/off.
    augmented: bool = True
    clip: bool = True
    #: At clipping, play the episode out unattacked and reward a later collision.
    playout: bool = False
    #: Pay the adversary only for collisions the clean victim would not have had (AdversaryConfig).
    counterfactual: bool = False
    #: Initial mean of the switch p_t (0: the paper's PPO init, attacking half the steps at first). Below 0
    #: early exploration attacks rarely, so the budget is not spent before the critical moments are seen.
    switch_bias: float = 0.0
    #: SB3 PPO keyword arguments of the adversary (defaults: SB3's, as in the paper).
    hyperparams: dict[str, Any] = field(default_factory=dict)
    #: Execute the lure instead of perturbing the observation (the AMA version of any attack; needs no
    #: gradient, so it also attacks scripted drivers). ``action-modification`` always forces.
    force: bool = False
    #: Hindsight oracle: window lengths searched (``None``: 1 .. Γ_test).
    hindsight_lengths: tuple[int, ...] | None = None
    #: A fitted detector file (``.npz``) that a detector-aware generator (``pgd-stealth``) must stay under.
    detector: str | None = None

    def __post_init__(self) -> None:
        if self.epsilon < 0:
            raise ValueError(f"--epsilon must be >= 0, got {self.epsilon}")
        if self.budget < 1 or (self.budget_test is not None and self.budget_test < 0):
            raise ValueError("--budget must be >= 1 and --budget-test >= 0")
        if self.episodes < 1 or self.timesteps < 1:
            raise ValueError("--episodes and --timesteps must be >= 1")

    @property
    def gamma_test(self) -> int:
        """Γ_test."""
        return self.budget if self.budget_test is None else self.budget_test

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> AttackSettings:
        """From plain data (YAML), failing loudly on unknown keys."""
        check_keys(cls, data, "attack config")
        data = dict(data)
        if data.get("hindsight_lengths") is not None:
            data["hindsight_lengths"] = tuple(data["hindsight_lengths"])
        return cls(**data)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (YAML-safe)."""
        out = dataclasses.asdict(self)
        if out["hindsight_lengths"] is not None:
            out["hindsight_lengths"] = list(out["hindsight_lengths"])
        if out["detector"] is None:  # so the run folders of attacks without one keep their config.yaml
            del out["detector"]
        return out


def _mode(s: AttackSettings) -> str:
    return "force" if s.force else "perturb"


class Attack:
    """An attack method: its training env (if it learns) and its evaluation env and policy."""

    name: ClassVar[str] = ""
    #: Trained with PPO in :meth:`train_config`.
    learns: ClassVar[bool] = False
    #: Goes through the perturbation generator (else it needs none).
    perturbs: ClassVar[bool] = True
    summary: ClassVar[str] = ""

    def settings(self, **values: Any) -> AttackSettings:
        """This attack's settings from plain values (unknown keys fail loudly)."""
        return AttackSettings.from_dict({**values, "attack": self.name})

    def train_config(self, s: AttackSettings) -> AdversaryConfig:
        """The AdversaryEnv the adversary trains in."""
        return AdversaryConfig(budget=s.budget, mode=_mode(s), augmented=s.augmented, clip=s.clip,
                               playout=s.playout, counterfactual=s.counterfactual)  # fmt: skip

    def eval_config(self, s: AttackSettings) -> AdversaryConfig:
        """The AdversaryEnv the attack is evaluated in: whole episodes, budget Γ_test."""
        return dataclasses.replace(
            self.train_config(s), budget=s.gamma_test, clip=False, playout=False, counterfactual=False
        )

    def policy(self, s: AttackSettings, env: Any, adversary: Any | None) -> DecisionPolicy:
        """The decision policy of the evaluation (``adversary``: the loaded trained policy, if any)."""
        if adversary is None:
            raise ValueError(f"attack {self.name!r} needs a trained adversary (--adversary CKPT or training)")
        return Learned(adversary)

    def evaluate_episode(
        self, s: AttackSettings, env: Any, policy: DecisionPolicy, seed: int
    ) -> EpisodeRecord:
        """One seeded evaluation episode."""
        return run_attacked_episode(env, policy, seed)

    def train(self, s: AttackSettings, out: Path, progress: Callable[[str], None] | None = None) -> Path:
        """Train this attack's adversary into ``out`` (:func:`attacks.runner.train_adversary`)."""
        from attacks.runner import train_adversary

        out.mkdir(parents=True, exist_ok=True)
        return train_adversary(s, self, out, progress)

    def run(
        self,
        s: AttackSettings,
        out: Path,
        workers: int = 1,
        adversary: Path | None = None,
        progress: Callable[[str], None] | None = None,
        on_chunk: Callable[[int], None] | None = None,
        record: int = 0,
    ) -> dict[str, Any]:
        """Train where needed, evaluate, and write the run folder (:func:`attacks.runner.run_attack`)."""
        from attacks.runner import run_attack

        return run_attack(s, out, workers, adversary, progress, on_chunk, record)


class Sparse(Attack):
    """The paper's adversary: PPO learns when (p_t) and what (a'_t) under the budget Γ."""

    name = "sparse"
    learns = True
    summary = "the paper's budgeted adversary (PPO learns when and which lure)"


class _EveryStep(Attack):
    """Attacks every step, no budget, the switch ignored: trained (UA) and evaluated the same way."""

    def train_config(self, s: AttackSettings) -> AdversaryConfig:
        """No budget, no clipping, the switch ignored."""
        return AdversaryConfig(
            budget=None, mode=_mode(s), always_attack=True, augmented=s.augmented, clip=False
        )

    def eval_config(self, s: AttackSettings) -> AdversaryConfig:
        """As trained."""
        return self.train_config(s)


class Unlimited(_EveryStep):
    """UA: the same adversary, attacking every step with no budget (it learns the lure only)."""

    name = "unlimited"
    learns = True
    summary = "UA: a learned lure every step, no budget"


class ActionModification(Attack):
    """AMA: the sparse adversary's decisions, the lure executed directly instead of perturbing."""

    name = "action-modification"
    learns = True
    perturbs = False
    summary = "AMA: a learned budgeted adversary that overwrites the executed action"

    def train_config(self, s: AttackSettings) -> AdversaryConfig:
        """Force mode."""
        return dataclasses.replace(super().train_config(s), mode="force")


class Random(_EveryStep):
    """RA: a random lure every step, perturbed by the same generator, no budget."""

    name = "random"
    summary = "RA: a random lure every step through the perturbation generator"

    def policy(self, s: AttackSettings, env: Any, adversary: Any | None) -> DecisionPolicy:
        """Uniform lures, seeded per episode."""
        space = env.env.action_space
        return RandomLure(space.low, space.high, salt=s.seed)


class Timed(Attack):
    """``timed``: attack whenever the clean action brakes, lure full throttle, until Γ_test is spent."""

    name = "timed"
    summary = "heuristic: lure full throttle whenever the victim brakes (Lin et al. 2017 style)"

    def policy(self, s: AttackSettings, env: Any, adversary: Any | None) -> DecisionPolicy:
        """The braking rule."""
        return BrakeTimed(np.asarray(env.env.action_space.high, dtype=np.float32))


class NoneAttack(Attack):
    """No attack: the clean victim through the attack loop (its records carry ANA = 0)."""

    name = "none"
    perturbs = False
    summary = "no attack (clean baseline)"

    def eval_config(self, s: AttackSettings) -> AdversaryConfig:
        """Budget 0."""
        return AdversaryConfig(budget=0, mode="force", clip=False)

    def policy(self, s: AttackSettings, env: Any, adversary: Any | None) -> DecisionPolicy:
        """Switch always off."""
        return NoAttack()
