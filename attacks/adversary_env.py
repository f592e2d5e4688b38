"""The adversary's MDP (Section IV, Algorithm 1): a gymnasium env around the driving env and a frozen victim.

Every attack in robustdrive, learned or scripted, is a policy over this env's observations, so training
and evaluation share one step function (the paper's data flow, DESIGN.md):

    a_t = victim(s_t)                      clean action, deterministic
    (p_t, a'_t) = adversary(s_t, n_t, a_t)
    if p_t >= 0 and n_t > 0:  s'_t = s_t + PG(victim, s_t, a'_t);  n_t -= 1      ("perturb" mode)
                              or the ego executes a'_t directly                  ("force" mode: AMA)
    a''_t = victim(s'_t)  →  driving env  →  reward r̄_t = 1[collision]

Trajectory clipping ends the adversary's episode on the step that spends the last attack. The
``playout`` variant instead lets the rest of the episode run unattacked and pays 1 if the victim still
collides, so a lure whose crash comes several steps later is credited.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from robustdrive.evaluation.rollout import EpisodeRecord, StepTrace, episode_record

#: The perturbation generator's signature: (victim, s, a', low, high) -> δ.
Generator = Callable[[Any, np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]
MODES = ("perturb", "force")


@dataclass(frozen=True)
class AdversaryConfig:
    """How the adversary may attack, and what it sees."""

    #: Γ, the attacks allowed an episode; ``None``: unlimited.
    budget: int | None = 5
    #: ``perturb`` (observation perturbation through the generator) or ``force`` (the lure is executed: AMA).
    mode: str = "perturb"
    #: Attack every step while budget lasts, ignoring the switch p_t (UA, RA).
    always_attack: bool = False
    #: The adversary observes (s_t, n_t / Γ, a_t) (the paper's) instead of s_t alone.
    augmented: bool = True
    #: End the adversary's episode when the budget reaches 0 (trajectory clipping; training only).
    clip: bool = True
    #: At clipping, play the rest out unattacked and reward a later collision.
    playout: bool = False
    #: Pay only for collisions the unattacked victim would not have had in the same traffic: each episode
    #: is first driven clean (an exact replay: same seed, or the same draws of the env's generator), and a
    #: collision that happens anyway earns 0. Implies ``playout``. Training only: it doubles the env's cost.
    counterfactual: bool = False

    def __post_init__(self) -> None:
        if self.budget is not None and self.budget < 0:
            raise ValueError(f"the attack budget must be >= 0 (or unlimited), got {self.budget}")
        if self.mode not in MODES:
            raise ValueError(f"unknown attack mode {self.mode!r}; choose one of {MODES}")


class AdversaryEnv(gym.Env[np.ndarray, np.ndarray]):
    """The attacker's view of one driving episode: obs (s_t[, n_t, a_t]), action (p_t, a'_t)."""

    metadata = {"render_modes": []}  # noqa: RUF012 (gymnasium's convention)

    def __init__(
        self,
        env: gym.Env[Any, Any],
        victim: Any,
        generator: Generator | None,
        config: AdversaryConfig | None = None,
    ) -> None:
        self.env = env
        self.victim = victim
        self.config = config or AdversaryConfig()
        if self.config.mode == "perturb" and generator is None:
            raise ValueError("perturb mode needs a perturbation generator (e.g. --pg fgsm)")
        self.generator = generator
        obs_space = env.observation_space
        act_space = env.action_space
        assert isinstance(obs_space, gym.spaces.Box) and isinstance(act_space, gym.spaces.Box)
        self._low = np.asarray(obs_space.low, dtype=np.float32)
        self._high = np.asarray(obs_space.high, dtype=np.float32)
        self._act_low = np.asarray(act_space.low, dtype=np.float32)
        self._act_high = np.asarray(act_space.high, dtype=np.float32)
        if self.config.augmented:
            low = np.concatenate([self._low, [0.0], self._act_low]).astype(np.float32)
            high = np.concatenate([self._high, [1.0], self._act_high]).astype(np.float32)
        else:
            low, high = self._low, self._high
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self._dim = 1 + int(np.prod(act_space.shape))
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(self._dim,), dtype=np.float32)
        self._obs = np.zeros_like(self._low)
        self._clean = np.zeros_like(self._act_low)
        self._left: float = 0.0
        self._seed = -1
        self._rewards: list[float] = []
        self._speeds: list[float] = []
        self._trace: list[StepTrace] = []
        self._done = True
        self._clean_collision = False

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
        self._seed = -1 if seed is None else int(seed)
        reseed = getattr(self.generator, "seed", None)
        if seed is not None and reseed is not None:
            reseed(seed)
        # A generator that constrains δ by what the victim saw before (a detector-aware one) starts afresh.
        forget = getattr(self.generator, "observed", None)
        if forget is not None:
            forget(None)
        budget = self.config.budget
        self._left = math.inf if budget is None else float(budget)
        self._rewards, self._speeds, self._trace = [], [], []
        self._done = False
        self._observe(obs)
        return self._adv_obs(), self._adv_info(info)

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """One decision of the adversary, then one of the victim in the driving env."""
        if self._done:
            raise RuntimeError("step() called after the adversary's episode ended; call reset() first")
        act = np.asarray(action, dtype=np.float32).reshape(-1)
        if act.shape != self.action_space.shape or not np.all(np.isfinite(act)):
            raise ValueError(
                f"adversary action must be {self._dim} finite numbers (p_t, a'_t), got {action!r}"
            )
        switch = bool(self.config.always_attack or act[0] >= 0.0)
        lure = np.clip(act[1:], self._act_low, self._act_high)
        terminated, truncated, info = self._drive(switch and self._left > 0, lure)
        clipped = self.config.clip and self._left <= 0 and self._trace[-1].attacked
        if clipped and (self.config.playout or self.config.counterfactual) and not (terminated or truncated):
            while not (terminated or truncated):
                terminated, truncated, info = self._drive(False, lure)
        adv_reward = float(info["collision"] and not self._clean_collision)
        ended = terminated or truncated
        self._done = ended or clipped
        out = self._adv_info(info)
        out["clipped"] = bool(clipped and not ended)
        if ended:
            out["episode_record"] = self.record(info)
        return self._adv_obs(), adv_reward, bool(terminated or clipped), bool(truncated), out

    def close(self) -> None:
        """Close the driving env."""
        self.env.close()

    # ------------------------------------------------------------------ pieces
    def _clean_outcome(self, seed: int | None) -> bool:
        """Whether the victim, unattacked, collides in the episode that ``reset(seed)`` is about to start."""
        obs, _ = self.env.reset(seed=seed)
        while True:
            obs, _, terminated, truncated, info = self.env.step(self.victim.act(obs))
            if terminated or truncated:
                return bool(info["collision"])

    def record(self, info: dict[str, Any]) -> EpisodeRecord:
        """The driving episode so far, with its attack trace, as an :class:`EpisodeRecord`."""
        return episode_record(self._seed, self._rewards, self._speeds, info, tuple(self._trace))

    def _drive(self, attack: bool, lure: np.ndarray) -> tuple[bool, bool, dict[str, Any]]:
        """One victim step, attacked or not; returns (terminated, truncated, info) of the driving env."""
        clean = self._clean
        linf = l2 = 0.0
        seen = self._obs
        forced = attack and self.config.mode == "force"
        if not attack:
            executed = clean
        elif forced:
            executed = lure.astype(np.float32)
        else:
            assert self.generator is not None
            delta = self.generator(self.victim, self._obs, lure, self._low, self._high)
            seen = self._obs + delta
            executed = np.asarray(self.victim.act(seen), dtype=np.float32).reshape(clean.shape)
            linf, l2 = float(np.abs(delta).max(initial=0.0)), float(np.linalg.norm(delta))
        watch = getattr(self.generator, "observed", None)
        if watch is not None:
            watch(seen)
        if attack:
            self._left -= 1
        obs, reward, terminated, truncated, info = self.env.step(executed)
        self._rewards.append(float(reward))
        self._speeds.append(float(info["speed"]))
        self._trace.append(
            StepTrace(
                step=len(self._trace),
                attacked=attack,
                lure=tuple(float(x) for x in lure) if attack else None,
                clean_action=tuple(float(x) for x in clean),
                executed_action=tuple(float(x) for x in executed),
                linf=linf,
                l2=l2,
                budget_left=None if math.isinf(self._left) else int(self._left),
                observation=tuple(float(x) for x in seen),
                forced=forced,
            )
        )
        self._observe(obs)
        return bool(terminated), bool(truncated), info

    def _observe(self, obs: np.ndarray) -> None:
        self._obs = np.asarray(obs, dtype=np.float32)
        self._clean = np.asarray(self.victim.act(self._obs), dtype=np.float32).reshape(self._act_low.shape)

    @property
    def budget_fraction(self) -> float:
        """n_t / Γ (1 for an unlimited budget)."""
        budget = self.config.budget
        if budget is None:
            return 1.0
        return self._left / budget if budget > 0 else 0.0

    def _adv_obs(self) -> np.ndarray:
        if not self.config.augmented:
            return self._obs.copy()
        return np.concatenate([self._obs, [self.budget_fraction], self._clean]).astype(np.float32)

    def _adv_info(self, info: dict[str, Any]) -> dict[str, Any]:
        out = dict(info)
        out["clean_action"] = self._clean.copy()
        out["budget_left"] = None if math.isinf(self._left) else int(self._left)
        return out
