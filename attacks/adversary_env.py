"""The adversary's MDP (Section IV, Algorithm 1): a gymnasium env around the driving env and a frozen victim.

Every attack in robustdrive, learned or scripted, is a policy over this env's observations, so training
and evaluation share one step function: the adversary's action (p_t, a'_t) goes through the
:class:`attacks.attacker.Attacker` (the attacked step both sides share), the victim acts on what it
saw, the driving env steps, and the adversary's reward is r̄_t = 1[collision].

Trajectory clipping ends the adversary's episode on the step that spends the last attack. The
``playout`` variant instead lets the rest of the episode run unattacked and pays 1 if the victim still
collides, so a lure whose crash comes several steps later is credited.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from attacks.attacker import Attacker, AttackerConfig, Generator
from robustdrive.defense import DefendedPolicy
from robustdrive.evaluation.rollout import EpisodeRecord


@dataclass(frozen=True)
class AdversaryConfig(AttackerConfig):
    """How the adversary may attack, what it sees, and how its training episodes end and pay."""

    #: End the adversary's episode when the budget reaches 0 (trajectory clipping; training only).
    clip: bool = True
    #: At clipping, play the rest out unattacked and reward a later collision.
    playout: bool = False
    #: Pay only for collisions the unattacked victim would not have had in the same traffic: each episode
    #: is first driven clean (an exact replay: same seed, or the same draws of the env's generator), and a
    #: collision that happens anyway earns 0. Implies ``playout``. Training only: it doubles the env's cost.
    counterfactual: bool = False
    #: Subtracted from the reward at every step on which a runtime defense intervened: an adversary that
    #: is penalised for alarms learns to stay under a detector-based defense.
    alarm_penalty: float = 0.0


class AdversaryEnv(gym.Env[np.ndarray, np.ndarray]):
    """The attacker's view of one driving episode: obs (s_t[, n_t, a_t]), action (p_t, a'_t)."""

    metadata = {"render_modes": []}  # noqa: RUF012 (gymnasium's convention)

    def __init__(
        self,
        env: gym.Env[Any, Any],
        victim: Any,
        generator: Generator | None,
        config: AdversaryConfig | None = None,
        defended: DefendedPolicy | None = None,
    ) -> None:
        self.env = env
        self.victim = victim
        self.config = config or AdversaryConfig()
        self.generator = generator
        self.attacker = Attacker(victim, generator, self.config, env.observation_space, env.action_space,
                                 defended)  # fmt: skip
        self.observation_space = self.attacker.decision_space
        self.action_space = self.attacker.lure_space
        self._done = True
        self._clean_collision = False
        #: Driving-env steps taken (clean replays included): what training and labelling cost.
        self.env_steps = 0

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """A new driving episode with the full budget (``seed`` seeds the driving env and the generator)."""
        super().reset(seed=seed)
        self._clean_collision = False
        if self.config.counterfactual:
            rng = self.env.unwrapped.np_random.bit_generator
            saved = copy.deepcopy(rng.state)
            self._clean_collision = self._clean_outcome(seed)
            rng.state = saved
        obs, info = self.env.reset(seed=seed)
        self.attacker.start(obs, seed)
        self._done = False
        return self.attacker.decision_obs(), self.attacker.decision_info(info)

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """One decision of the adversary, then one of the victim in the driving env."""
        if self._done:
            raise RuntimeError("step() called after the adversary's episode ended; call reset() first")
        attack, lure = self.attacker.decide(action)
        terminated, truncated, info = self._drive(attack, lure)
        alarm = self.attacker.trace[-1].intervened
        clipped = self.config.clip and self.attacker.left <= 0 and self.attacker.trace[-1].attacked
        if clipped and (self.config.playout or self.config.counterfactual) and not (terminated or truncated):
            while not (terminated or truncated):
                terminated, truncated, info = self._drive(False, lure)
        adv_reward = float(info["collision"] and not self._clean_collision)
        adv_reward -= self.config.alarm_penalty * alarm
        ended = terminated or truncated
        self._done = ended or clipped
        out = self.attacker.decision_info(info)
        out["clipped"] = bool(clipped and not ended)
        if ended:
            out["episode_record"] = self.record(info)
        return self.attacker.decision_obs(), adv_reward, bool(terminated or clipped), bool(truncated), out

    def close(self) -> None:
        """Close the driving env."""
        self.env.close()

    # ------------------------------------------------------------------ pieces
    def _clean_outcome(self, seed: int | None) -> bool:
        """Whether the victim (behind its defenses), unattacked, collides in the episode that
        ``reset(seed)`` is about to start."""
        obs, _ = self.env.reset(seed=seed)
        policy = self.attacker.defended or self.victim
        if self.attacker.defended is not None:
            self.attacker.defended.reset()
        while True:
            obs, _, terminated, truncated, info = self.env.step(policy.act(obs))
            self.env_steps += 1
            if terminated or truncated:
                return bool(info["collision"])

    def record(self, info: dict[str, Any]) -> EpisodeRecord:
        """The driving episode so far, with its attack trace, as an :class:`EpisodeRecord`."""
        return self.attacker.record(info)

    def _drive(self, attack: bool, lure: np.ndarray) -> tuple[bool, bool, dict[str, Any]]:
        """One victim step, attacked or not; returns (terminated, truncated, info) of the driving env."""
        self.attacker.perturb(attack, lure)
        obs, reward, terminated, truncated, info = self.env.step(self.attacker.execute())
        self.env_steps += 1
        self.attacker.observe(obs, float(reward), info)
        return bool(terminated), bool(truncated), info
