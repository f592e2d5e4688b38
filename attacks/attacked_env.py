"""The victim's side of the attacked step: a wrapper that shows the wrapped policy s + δ when attacked.

``AttackedEnv(env, victim, decision, generator)`` is the driving env as a victim under attack meets it:
at each step a *frozen* decision policy (a trained adversary, ``timed``, random lures, a hindsight
``Schedule``) chooses, from (s_t, n_t, a_t), whether to strike and with which lure; where it strikes
within the budget, the observation the wrapper returns is s_t + δ_t from the perturbation generator
(or, in force mode, the lure replaces whatever action comes back). The step is the same
:class:`attacks.attacker.Attacker` the adversary's env runs, so both sides record identical
:class:`StepTrace`\\ s; the finished episode's :class:`EpisodeRecord` is in ``info["episode_record"]``.

``victim`` is read at every step (its clean action a_t, and the gradients of the generator), so a victim
that is being trained through this wrapper is attacked with its current network. Run the wrapper in
the learner's process (SB3's ``DummyVecEnv``): a copy in a subprocess would keep stale weights.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from attacks.attacker import Attacker, AttackerConfig, Generator
from attacks.policies import DecisionPolicy


class AttackedEnv(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """The driving env with a frozen attacker between its observations and the wrapped policy."""

    def __init__(
        self,
        env: gym.Env[np.ndarray, np.ndarray],
        victim: Any,
        decision: DecisionPolicy,
        generator: Generator | None,
        config: AttackerConfig | None = None,
    ) -> None:
        super().__init__(env)
        self.decision = decision
        self.attacker = Attacker(victim, generator, config or AttackerConfig(), env.observation_space,
                                 env.action_space)  # fmt: skip
        self._rng = np.random.default_rng()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """A new episode with the full budget; the first observation is already attacked if struck."""
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.attacker.start(obs, seed)
        # Unseeded resets (inside SB3's learn()) still give the decision policy a seed of its own.
        self.decision.reset(int(seed) if seed is not None else int(self._rng.integers(2**31)))
        return self._strike(info), self.attacker.decision_info(info)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Execute the wrapped policy's action (in force mode the lure instead), then the next strike."""
        executed = self.attacker.execute(action)
        obs, reward, terminated, truncated, info = self.env.step(executed)
        self.attacker.observe(obs, float(reward), info)
        out = self.attacker.decision_info(info)
        out["executed_action"] = executed
        if terminated or truncated:
            out["episode_record"] = self.attacker.record(info)
            return self.attacker.obs.copy(), reward, terminated, truncated, out
        return self._strike(info), reward, terminated, truncated, out

    def _strike(self, info: dict[str, Any]) -> np.ndarray:
        """Ask the decision policy about the current state and return what the wrapped policy sees."""
        choice = self.decision.decide(self.attacker.decision_obs(), self.attacker.decision_info(info))
        return self.attacker.perturb(*self.attacker.decide(choice))

    @property
    def trace(self) -> list[Any]:
        """The current episode's :class:`StepTrace`\\ s so far."""
        return self.attacker.trace
