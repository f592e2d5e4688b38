"""One attacked step (the paper's data flow, DESIGN.md), in one object that both sides use.

    a_t = victim(s_t)                          clean action, deterministic
    (p_t, a'_t) = decision(s_t, n_t, a_t)      a learned adversary or a scripted rule
    if p_t >= 0 and n_t > 0:  s'_t = s_t + PG(victim, s_t, a'_t);  n_t -= 1      ("perturb" mode)
                              or the ego executes a'_t directly                  ("force" mode: AMA)
    a''_t = victim(s'_t)  →  driving env

The adversary's env (:class:`attacks.adversary_env.AdversaryEnv`: the attacker learns, the victim is
frozen) and the victim's wrapper (:class:`attacks.attacked_env.AttackedEnv`: the victim learns or is
evaluated, a frozen decision policy strikes) both drive one :class:`Attacker` per episode: ``start``
with the first observation, then each step ``decide`` → ``perturb`` (what the victim sees) →
``execute`` (what the ego does, recorded as a :class:`StepTrace`) → the driving env → ``observe``.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from robustdrive.defense import DefendedPolicy, Verdict
from robustdrive.evaluation.rollout import EpisodeRecord, StepTrace, episode_record

#: The perturbation generator's signature: (victim, s, a', low, high) -> δ (:mod:`attacks.perturbation`).
Generator = Callable[[Any, np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]
MODES = ("perturb", "force")


@dataclass(frozen=True)
class AttackerConfig:
    """How the attacker may attack, and what its decision policy sees."""

    #: Γ, the attacks allowed an episode; ``None``: unlimited.
    budget: int | None = 5
    #: ``perturb`` (observation perturbation through the generator) or ``force`` (the lure is executed: AMA).
    mode: str = "perturb"
    #: Attack every step while budget lasts, ignoring the switch p_t (UA, RA).
    always_attack: bool = False
    #: The decision policy observes (s_t, n_t / Γ, a_t) (the paper's) instead of s_t alone.
    augmented: bool = True
    #: The generator attacks the defended system (:class:`DefendedView`), not the bare victim.
    through_defense: bool = False

    def __post_init__(self) -> None:
        if self.budget is not None and self.budget < 0:
            raise ValueError(f"the attack budget must be >= 0 (or unlimited), got {self.budget}")
        if self.mode not in MODES:
            raise ValueError(f"unknown attack mode {self.mode!r}; choose one of {MODES}")


class DefendedView:
    """The defended system as a generator's victim (``through_defense``): ``act`` is what it decides,
    defenses included, and ``action_tensor`` passes gradients straight through the transforming stages
    (BPDA, Athalye et al., 2018: the forward pass through the defense, the backward as the identity)."""

    def __init__(self, defended: DefendedPolicy) -> None:
        self.defended = defended
        self.observation_space = defended.observation_space
        self.action_space = defended.action_space

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The defended decision for one observation or a batch (side-effect free)."""
        x = np.asarray(obs, dtype=np.float32)
        if x.shape == self.observation_space.shape:
            return self.defended.decide(x).action
        return np.stack([self.defended.decide(row).action for row in x])

    def action_tensor(self, obs: torch.Tensor) -> torch.Tensor:
        """The victim's action on the defended observation, differentiable as if the defense were not."""
        rows = obs.detach().cpu().numpy()
        seen = np.stack([self.defended.seen(row) for row in rows.reshape(len(rows), -1)]).reshape(rows.shape)
        return self.defended.victim.action_tensor(obs + torch.as_tensor(seen - rows, dtype=obs.dtype))


@dataclass(frozen=True)
class _Strike:
    """What :meth:`Attacker.perturb` decided for the current step, until :meth:`Attacker.execute`."""

    attacked: bool
    lure: np.ndarray
    seen: np.ndarray
    linf: float = 0.0
    l2: float = 0.0
    #: Victim queries the generator made (black-box generators).
    queries: int = 0


class Attacker:
    """The attack's side of one driving episode: budget, clean action, perturbation, forced action, trace.

    ``victim`` is read at every step, so a victim whose weights change between episodes (one being
    trained) is attacked with its current network. ``defended``: the victim behind runtime defenses
    (:class:`robustdrive.defense.DefendedPolicy`): the ego executes what the defended system decides on
    the received observation, the clean action a_t is the defended system's, and each step's trace says
    whether a defense intervened. The perturbation is computed against ``victim``, or with
    ``through_defense`` against the defended system (:class:`DefendedView`).
    ``observation_space`` and ``action_space`` are the
    driving env's; :attr:`decision_space` and :attr:`lure_space` are what the decision policy sees and
    returns.
    """

    def __init__(
        self,
        victim: Any,
        generator: Generator | None,
        config: AttackerConfig,
        observation_space: gym.spaces.Space[Any],
        action_space: gym.spaces.Space[Any],
        defended: DefendedPolicy | None = None,
    ) -> None:
        if config.mode == "perturb" and generator is None:
            raise ValueError("perturb mode needs a perturbation generator (e.g. --pg fgsm)")
        assert isinstance(observation_space, gym.spaces.Box) and isinstance(action_space, gym.spaces.Box)
        self.victim = victim
        self.defended = defended
        self._verdict: Verdict | None = None
        self.generator = generator
        self.config = config
        self.low = np.asarray(observation_space.low, dtype=np.float32)
        self.high = np.asarray(observation_space.high, dtype=np.float32)
        self.act_low = np.asarray(action_space.low, dtype=np.float32)
        self.act_high = np.asarray(action_space.high, dtype=np.float32)
        if config.augmented:
            low = np.concatenate([self.low, [0.0], self.act_low]).astype(np.float32)
            high = np.concatenate([self.high, [1.0], self.act_high]).astype(np.float32)
        else:
            low, high = self.low, self.high
        self.decision_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.lure_space = gym.spaces.Box(
            -1.0, 1.0, shape=(1 + int(np.prod(action_space.shape)),), dtype=np.float32
        )
        self.obs = np.zeros_like(self.low)
        self.clean = np.zeros_like(self.act_low)
        self.left: float = 0.0
        self.seed = -1
        self.rewards: list[float] = []
        self.speeds: list[float] = []
        self.trace: list[StepTrace] = []
        self._strike: _Strike | None = None

    # ------------------------------------------------------------------ the episode
    def start(self, obs: np.ndarray, seed: int | None) -> None:
        """A new episode from its first observation, with the full budget (``seed`` seeds the generator)."""
        self.seed = -1 if seed is None else int(seed)
        reseed = getattr(self.generator, "seed", None)
        if seed is not None and reseed is not None:
            reseed(seed)
        # A generator that constrains δ by what the victim saw before (a detector-aware one) starts afresh.
        forget = getattr(self.generator, "observed", None)
        if forget is not None:
            forget(None)
        budget = self.config.budget
        self.left = math.inf if budget is None else float(budget)
        self.rewards, self.speeds, self.trace = [], [], []
        self._strike = None
        if self.defended is not None:
            self.defended.reset()
        self._see(obs)

    def decide(self, action: Any) -> tuple[bool, np.ndarray]:
        """(attack now?, lure) from the decision (p_t, a'_t): the switch (or always), within the budget."""
        act = np.asarray(action, dtype=np.float32).reshape(-1)
        if act.shape != self.lure_space.shape or not np.all(np.isfinite(act)):
            raise ValueError(
                f"an attack decision is {self.lure_space.shape[0]} finite numbers (p_t, a'_t), got {action!r}"
            )
        switch = bool(self.config.always_attack or act[0] >= 0.0)
        return switch and self.left > 0, np.clip(act[1:], self.act_low, self.act_high)

    def perturb(self, attack: bool, lure: np.ndarray) -> np.ndarray:
        """What the victim sees this step: s_t + δ_t where attacked in perturb mode, else s_t; spends Γ."""
        strike = _Strike(attack, lure, self.obs)
        if attack and self.config.mode == "perturb":
            assert self.generator is not None
            target = (
                DefendedView(self.defended) if self.defended and self.config.through_defense else self.victim
            )
            delta = self.generator(target, self.obs, lure, self.low, self.high)
            queries = int(getattr(self.generator, "last_queries", 0))
            strike = _Strike(attack, lure, self.obs + delta, float(np.abs(delta).max(initial=0.0)),
                             float(np.linalg.norm(delta)), queries)  # fmt: skip
        watch = getattr(self.generator, "observed", None)
        if watch is not None:
            watch(strike.seen)
        if attack:
            self.left -= 1
        self._strike = strike
        return strike.seen

    @property
    def memoryless(self) -> bool:
        """Whether an attack is a function of the observation and lure alone: perturb mode, no defense,
        and a generator without randomness or memory (FGSM; PGD's random start draws)."""
        return self._plain and not getattr(self.generator, "random_start", True)

    @property
    def _plain(self) -> bool:
        """Perturb mode, no defense, a generator that neither remembers what the victim saw nor queries."""
        g = self.generator
        return (
            g is not None and self.config.mode == "perturb" and self.defended is None
            and getattr(g, "observed", None) is None and not hasattr(g, "last_queries")
        )  # fmt: skip

    def inert(
        self, obs: np.ndarray, clean: np.ndarray, lure: np.ndarray, first_of: int | None = None
    ) -> bool:
        """Whether attacking observation ``obs`` with ``lure`` leaves the victim's action ``clean`` exactly
        as it was, as :meth:`perturb` and :meth:`execute` would compute it; then the attack changes
        nothing the episode does afterwards. Decided where the attack is :attr:`memoryless`, or, given
        ``first_of``, where it is the first attack of the episode seeded with it (PGD's random start
        then draws from the generator as :meth:`start` seeded it); else False. The oracles skip the
        replays of such attacks (:meth:`attacks.hindsight.Replays.inert`). An action inside the box is
        not tried (False): a nudged observation moves it, and the call would cost an attack for nothing."""
        c = np.asarray(clean, dtype=np.float32).reshape(self.clean.shape)
        if not np.all((c <= self.act_low) | (c >= self.act_high)):
            return False
        generator = self.generator
        if not self.memoryless:
            if not self._plain or first_of is None or not hasattr(generator, "seed"):
                return False
            generator = copy.deepcopy(generator)
            generator.seed(first_of)  # type: ignore[union-attr]  # (a Generator is any callable)
        assert generator is not None
        x = np.asarray(obs, dtype=np.float32)
        seen = x + generator(self.victim, x, np.asarray(lure, dtype=np.float32), self.low, self.high)
        action = np.asarray(self.victim.act(seen), dtype=np.float32).reshape(self.clean.shape)
        return bool(np.array_equal(action, c))

    def execute(self, victim_action: np.ndarray | None = None) -> np.ndarray:
        """The action the ego executes this step, recorded in the trace.

        ``victim_action``: what the victim chose on :meth:`perturb`'s observation (``None``: the
        attacker's own victim chooses). A forced lure replaces it.
        """
        strike = self._strike
        if strike is None:
            raise RuntimeError("execute() needs perturb() first, once a step")
        forced = strike.attacked and self.config.mode == "force"
        verdict = None
        if self.defended is not None and victim_action is None:
            verdict = self._verdict if not strike.attacked else self.defended.decide(strike.seen)
            assert verdict is not None
        if forced:
            executed = strike.lure.astype(np.float32)
        elif victim_action is not None:
            executed = np.asarray(victim_action, dtype=np.float32).reshape(self.clean.shape)
        elif verdict is not None:
            executed = verdict.action.reshape(self.clean.shape)
        elif strike.attacked:
            executed = np.asarray(self.victim.act(strike.seen), dtype=np.float32).reshape(self.clean.shape)
        else:
            executed = self.clean
        if verdict is not None and self.defended is not None:
            self.defended.commit(verdict, executed)
        self.trace.append(
            StepTrace(
                step=len(self.trace),
                attacked=strike.attacked,
                lure=tuple(float(x) for x in strike.lure) if strike.attacked else None,
                clean_action=tuple(float(x) for x in self.clean),
                executed_action=tuple(float(x) for x in executed),
                linf=strike.linf,
                l2=strike.l2,
                budget_left=None if math.isinf(self.left) else int(self.left),
                observation=tuple(float(x) for x in strike.seen),
                forced=forced,
                intervened=bool(verdict is not None and verdict.intervened and not forced),
                queries=strike.queries,
            )
        )
        self._strike = None
        return executed

    def observe(self, obs: np.ndarray, reward: float, info: dict[str, Any]) -> None:
        """The driving env's answer to the executed action: its reward and speed, the next state."""
        self.rewards.append(float(reward))
        self.speeds.append(float(info["speed"]))
        self._see(obs)

    def _see(self, obs: np.ndarray) -> None:
        self.obs = np.asarray(obs, dtype=np.float32)
        if self.defended is not None:  # what the defended system would do unattacked (no state changes)
            self._verdict = self.defended.decide(self.obs)
            self.clean = self._verdict.action.reshape(self.act_low.shape)
            return
        self.clean = np.asarray(self.victim.act(self.obs), dtype=np.float32).reshape(self.act_low.shape)

    # ------------------------------------------------------------------ what the decision policy sees
    @property
    def budget_fraction(self) -> float:
        """n_t / Γ (1 for an unlimited budget)."""
        budget = self.config.budget
        if budget is None:
            return 1.0
        return self.left / budget if budget > 0 else 0.0

    def decision_obs(self) -> np.ndarray:
        """(s_t, n_t / Γ, a_t), or s_t alone."""
        if not self.config.augmented:
            return self.obs.copy()
        return np.concatenate([self.obs, [self.budget_fraction], self.clean]).astype(np.float32)

    def decision_info(self, info: dict[str, Any]) -> dict[str, Any]:
        """The driving env's ``info`` with the clean action and the budget left."""
        out = dict(info)
        out["clean_action"] = self.clean.copy()
        out["budget_left"] = None if math.isinf(self.left) else int(self.left)
        return out

    def record(self, info: dict[str, Any]) -> EpisodeRecord:
        """The driving episode so far, with its attack trace, as an :class:`EpisodeRecord`."""
        return episode_record(self.seed, self.rewards, self.speeds, info, tuple(self.trace))
