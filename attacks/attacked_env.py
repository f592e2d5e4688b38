"""The victim's side of the attacked step: a wrapper that shows the wrapped policy s + δ when attacked.

``AttackedEnv(env, victim, decision, generator)`` is the driving env as a victim under attack meets it:
at each step a *frozen* decision policy (a trained adversary, ``timed``, random lures, a hindsight
``Schedule``) chooses, from (s_t, n_t, a_t), whether to strike and with which lure; where it strikes
within the budget, the observation the wrapper returns is s_t + δ_t from the perturbation generator
(or, in force mode, the lure replaces whatever action comes back). The step is the same
:class:`attacks.attacker.Attacker` the adversary's env runs, so both sides record identical
:class:`StepTrace`\\ s; the finished episode's :class:`EpisodeRecord` is in ``info["episode_record"]``.

``victim`` is read at every step (its clean action a_t, and the gradients of the generator), so a victim
that is being trained through this wrapper is attacked with its current network. A copy in a subprocess
(SB3's ``SubprocVecEnv``) is brought up to date with :meth:`AttackedEnv.load_victim_state` (the
hardening loop does so before every rollout).

For a victim that learns here (:mod:`defenses.hardening`), the wrapper also keeps, with ``collect=True``,
what its regulariser needs (:meth:`AttackedEnv.take_samples`): the clean state and lure of every
perturbed step, and the clean state of every step. ``attack_probability`` < 1 leaves a share of the
episodes unattacked (drawn per episode from the wrapper's seeded generator), so a learner meets clean
and attacked episodes mixed. ``show=False`` keeps the strikes (recorded, Γ spent) but returns the clean
state: the regulariser gets the attacker's moments while the learner's own RL drives clean.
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
        attack_probability: float = 1.0,
        collect: bool = False,
        show: bool = True,
    ) -> None:
        super().__init__(env)
        if not 0.0 <= attack_probability <= 1.0:
            raise ValueError(f"attack_probability must be in [0, 1], got {attack_probability}")
        self.decision = decision
        self.attacker = Attacker(victim, generator, config or AttackerConfig(), env.observation_space,
                                 env.action_space)  # fmt: skip
        self.attack_probability = attack_probability
        self.collect = collect
        self.show = show
        self._rng = np.random.default_rng()
        self._attacking = True
        self._strikes: list[np.ndarray] = []
        self._lures: list[np.ndarray] = []
        self._visited: list[np.ndarray] = []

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
        self._attacking = self.attack_probability >= 1.0 or bool(self._rng.random() < self.attack_probability)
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
        clean = self.attacker.obs.copy()
        if self.collect:
            self._visited.append(clean)
        if not self._attacking:
            return self.attacker.perturb(False, self.attacker.clean)
        choice = self.decision.decide(self.attacker.decision_obs(), self.attacker.decision_info(info))
        attack, lure = self.attacker.decide(choice)
        if self.collect and attack and self.attacker.config.mode == "perturb":
            self._strikes.append(clean)
            self._lures.append(lure.copy())
        seen = self.attacker.perturb(attack, lure)
        return seen if self.show else clean

    def take_samples(self) -> dict[str, np.ndarray]:
        """The clean states and lures of the perturbed steps and the clean states of all steps since the
        last call (``strikes``, ``lures``, ``visited``), and forget them."""
        dim, act = self.attacker.low.shape[0], self.attacker.act_low.shape[0]
        out = {
            "strikes": np.asarray(self._strikes, dtype=np.float32).reshape(-1, dim),
            "lures": np.asarray(self._lures, dtype=np.float32).reshape(-1, act),
            "visited": np.asarray(self._visited, dtype=np.float32).reshape(-1, dim),
        }
        self._strikes, self._lures, self._visited = [], [], []
        return out

    def load_victim_state(self, state: dict[str, Any]) -> None:
        """Copy a learner's weights into this wrapper's victim (a copy of it, in a subprocess)."""
        self.attacker.victim.policy.load_state_dict(state)

    @property
    def trace(self) -> list[Any]:
        """The current episode's :class:`StepTrace`\\ s so far."""
        return self.attacker.trace
