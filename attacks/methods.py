"""The attacks by name (the ``robustdrive.attacks`` entry points): how each is trained and evaluated.

An attack says which AdversaryEnv it trains in (if it learns), which one it is evaluated in, and which
decision policy drives the evaluation. The sparse adversary, UA and AMA differ only in their
AdversaryConfig; RA, ``timed`` and ``none`` are scripted policies in the same loop.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import numpy as np

from attacks.adversary_env import AdversaryConfig
from attacks.policies import BrakeTimed, DecisionPolicy, Learned, NoAttack, RandomLure, run_attacked_episode
from robustdrive.attack_settings import AttackSettings
from robustdrive.evaluation import EpisodeRecord


def _mode(s: AttackSettings) -> str:
    return "force" if s.force else "perturb"


class Attack:
    """An attack method: its training env (if it learns) and its evaluation env and policy."""

    name: ClassVar[str] = ""
    #: Trained with PPO in :meth:`train_config`.
    learns: ClassVar[bool] = False
    #: Goes through the perturbation generator (else it needs none).
    perturbs: ClassVar[bool] = True
    #: Never attacks: the clean baseline (no ANA/AE to report, the negatives of every detection measure).
    clean: ClassVar[bool] = False
    #: Decides from the past alone; an oracle that replays the episode is not (its episodes are searched,
    #: not played, so they cannot be drawn step by step).
    causal: ClassVar[bool] = True
    summary: ClassVar[str] = ""

    def settings(self, **values: Any) -> AttackSettings:
        """This attack's settings from plain values (unknown keys fail loudly). A recipe's calibration,
        not asked for, is dropped where this attack has no learned switch to calibrate (the rules under a
        calibrating recipe); asked for, ``run_attack`` refuses it."""
        s = AttackSettings.from_dict({**values, "attack": self.name})
        return s if values.get("calibrate_episodes") is not None else self.without_idle_calibration(s)

    def without_idle_calibration(self, s: AttackSettings) -> AttackSettings:
        """``s`` without its calibration where this attack has no learned switch for it: a recipe's
        calibration is for switches alone (the rules beside a calibrated adversary, or under its recipe)."""
        if s.calibrate_episodes and not self.has_switch(s):
            return dataclasses.replace(s, calibrate_episodes=0, recalibrate=False)
        return s

    def has_switch(self, s: AttackSettings) -> bool:
        """Whether this attack decides when to attack with a learned switch (whose threshold can be set)."""
        return bool(self.learns and not self.eval_config(s).always_attack)

    def train_config(self, s: AttackSettings) -> AdversaryConfig:
        """The AdversaryEnv the adversary trains in."""
        return AdversaryConfig(budget=s.budget, mode=_mode(s), augmented=s.augmented, clip=s.clip,
                               playout=s.playout, counterfactual=s.counterfactual,
                               alarm_penalty=s.alarm_penalty)  # fmt: skip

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
    clean = True
    summary = "no attack (clean baseline)"

    def eval_config(self, s: AttackSettings) -> AdversaryConfig:
        """Budget 0."""
        return AdversaryConfig(budget=0, mode="force", clip=False)

    def policy(self, s: AttackSettings, env: Any, adversary: Any | None) -> DecisionPolicy:
        """Switch always off."""
        return NoAttack()
