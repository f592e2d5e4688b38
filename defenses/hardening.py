"""Fine-tuning a victim at its critical moments: the regulariser, and a trainable model from a checkpoint.

The victim learns by its own algorithm (SB3's PPO, SAC, TD3 or our FNI) from its driving reward in an
:class:`attacks.attacked_env.AttackedEnv`, where a frozen adversary perturbs what it sees at the moments
it chooses. Between those updates, :class:`Regulariser` takes gradient steps on the actor alone on

    L = w_c · mean_{(s, a') struck} ‖π(s + δ(s, a')) − sg π(s)‖²  +  w_a · mean_{s visited} ‖π(s) − π₀(s)‖²

- the **consistency term**, at the states the adversary struck (``consistency_on: attacked``; ``all``:
  every visited state, SA-PPO's regulariser, with the lure at the bound farthest from π(s)): δ is a
  fresh batched PGD toward the adversary's lure a' against the actor *as it is now*, and the clean
  action is the target with its gradient stopped (SA-PPO's form, as CARRL applies it at attacked states);
- the **anchor**, on the clean states of all episodes: the action of the policy the loop started from
  (π₀), so that clean driving does not decay while the victim learns to hold its actions under attack.
  A victim fine-tuned with a behaviour term (``bc_weight`` > 0: FNI's own, or for SAC and TD3 a
  :class:`robustdrive.victims.behaviour.BehaviourTerm`) also gets π₀'s actions on those states as its
  demonstrations, so the anchor acts in every actor update too: with a fresh critic, FNI's actor
  between two regulariser runs otherwise undoes them (clean SR 0.96 → 0.71 in one round).

Actions are compared clipped to the action space: two actions the ego executes alike cost nothing.
The regulariser runs between rollouts for PPO (so each rollout is collected by the policy it updates)
and every ``every`` steps for the off-policy algorithms, and then copies the actor into env processes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

from robustdrive.victims import SB3Victim, inspect_sb3
from robustdrive.victims.behaviour import BehaviourTerm
from robustdrive.victims.fni import FNI
from robustdrive.victims.imitation import actor_parameters
from robustdrive.victims.sb3 import UNUSED_PARTS, policy_state
from robustdrive.victims.training import algo_class

ActionFn = Callable[[torch.Tensor], torch.Tensor]
#: Where the consistency term applies: the adversary's strikes, or every visited state (SA-PPO).
CONSISTENCY_ON = ("attacked", "all")


@dataclass(frozen=True)
class RegulariserConfig:
    """The consistency term and the anchor, and how they are optimised."""

    #: w_c; 0 turns the consistency term off.
    consistency_weight: float = 1.0
    #: ``attacked`` (the adversary's strikes) or ``all`` (every visited state, SA-PPO-style).
    consistency_on: str = "attacked"
    #: w_a; 0 turns the anchor off.
    anchor_weight: float = 1.0
    #: Gradient steps each time the regulariser runs.
    steps: int = 100
    batch_size: int = 256
    learning_rate: float = 1e-4
    #: Off-policy algorithms: env steps between two runs (PPO runs between rollouts).
    every: int = 512
    #: States kept for sampling (the newest; older ones are dropped).
    memory: int = 50_000

    def __post_init__(self) -> None:
        if self.consistency_on not in CONSISTENCY_ON:
            raise ValueError(f"consistency_on must be one of {CONSISTENCY_ON}, got {self.consistency_on!r}")
        if min(self.consistency_weight, self.anchor_weight) < 0:
            raise ValueError("consistency_weight and anchor_weight must be >= 0")
        if min(self.steps, self.batch_size, self.every, self.memory) < 1 or self.learning_rate <= 0:
            raise ValueError("steps, batch_size, every, memory and learning_rate must be positive")

    @property
    def active(self) -> bool:
        """Whether there is anything to optimise."""
        return self.consistency_weight > 0 or self.anchor_weight > 0


def batched_pgd(
    action: ActionFn, obs: torch.Tensor, lures: torch.Tensor, epsilon: float, steps: int,
    low: torch.Tensor, high: torch.Tensor,
) -> torch.Tensor:  # fmt: skip
    """δ for a batch: ``steps`` signed steps of 2.5ε/steps (ε for one) toward the lures from s itself,
    projected on the ε-ball ∩ the observation bounds; the network's parameters get no gradient."""
    delta = torch.zeros_like(obs)
    if epsilon <= 0:
        return delta
    alpha = epsilon if steps == 1 else 2.5 * epsilon / steps
    for _ in range(steps):
        delta.requires_grad_(True)
        loss = ((action(obs + delta) - lures) ** 2).sum()
        (grad,) = torch.autograd.grad(loss, delta)
        with torch.no_grad():
            delta = (delta - alpha * grad.sign()).clamp(-epsilon, epsilon)
            delta = torch.minimum(torch.maximum(obs + delta, low), high) - obs
    return delta.detach()


def farther_bound(actions: torch.Tensor, act_low: torch.Tensor, act_high: torch.Tensor) -> torch.Tensor:
    """Per action dimension, the bound farther from the action: the lure that moves it most."""
    mid = (act_low + act_high) / 2
    return torch.where(actions >= mid, act_low.expand_as(actions), act_high.expand_as(actions))


def consistency_loss(
    action: ActionFn, obs: torch.Tensor, lures: torch.Tensor, epsilon: float, steps: int,
    bounds: tuple[torch.Tensor, torch.Tensor], act_bounds: tuple[torch.Tensor, torch.Tensor],
) -> torch.Tensor:  # fmt: skip
    """mean ‖clip π(s + δ) − sg clip π(s)‖², δ from :func:`batched_pgd` toward ``lures``: 0 where δ = 0."""
    delta = batched_pgd(action, obs, lures, epsilon, steps, *bounds)
    lo, hi = act_bounds
    clean = torch.minimum(torch.maximum(action(obs), lo), hi).detach()
    seen = torch.minimum(torch.maximum(action(obs + delta), lo), hi)
    return ((seen - clean) ** 2).sum(-1).mean()


def anchor_loss(
    action: ActionFn, reference: ActionFn, obs: torch.Tensor, act_bounds: tuple[torch.Tensor, torch.Tensor]
) -> torch.Tensor:
    """mean ‖clip π(s) − clip π₀(s)‖² on clean states."""
    lo, hi = act_bounds
    with torch.no_grad():
        target = torch.minimum(torch.maximum(reference(obs), lo), hi)
    return ((torch.minimum(torch.maximum(action(obs), lo), hi) - target) ** 2).sum(-1).mean()


class Regulariser(BaseCallback):
    """The consistency term and the anchor as gradient steps on the actor, between the algorithm's own
    updates; it also keeps the attacker's copies of the victim in env processes up to date.

    ``reference`` is π₀ (a frozen victim); ``epsilon`` and ``pgd_steps`` are the attack's;
    ``behaviour_weight`` > 0 adds the behaviour term to a SAC or TD3 victim's actor updates.
    ``critical``: (clean states, lures) of critical moments found elsewhere (the hindsight oracle's, on
    episodes of their own), kept for the whole run beside the attacker's strikes: the consistency term
    draws its states from both pools alike.
    """

    def __init__(
        self, config: RegulariserConfig, algo: str, reference: Any, epsilon: float, pgd_steps: int,
        seed: int = 0, behaviour_weight: float = 0.0, critical: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:  # fmt: skip
        super().__init__()
        self.config, self.algo, self.reference = config, algo, reference
        self.behaviour_weight = behaviour_weight
        states, lures = critical if critical is not None else (np.zeros((0, 0)), np.zeros((0, 0)))
        if len(states) != len(lures):
            raise ValueError(f"critical: {len(states)} states but {len(lures)} lures")
        self._critical = (np.asarray(states, np.float32), np.asarray(lures, np.float32))
        self.epsilon, self.pgd_steps = epsilon, pgd_steps
        self._rng = np.random.default_rng(seed)
        self._strikes = np.zeros((0, 0), dtype=np.float32)
        self._lures = np.zeros((0, 0), dtype=np.float32)
        self._visited = np.zeros((0, 0), dtype=np.float32)
        self._rollouts = 0
        self._last = 0
        #: How many demonstrations (clean states labelled by π₀) the behaviour term has now; 0 without.
        self.demonstrations = 0
        #: Mean losses of the latest run (for logs and tests).
        self.losses: dict[str, float] = {}

    def _on_training_start(self) -> None:
        self.live = SB3Victim(self.model.policy, self.algo)
        self.model.policy.set_training_mode(False)
        space, act = self.model.observation_space, self.model.action_space
        assert isinstance(space, gym.spaces.Box) and isinstance(act, gym.spaces.Box)
        self.bounds = (torch.as_tensor(space.low), torch.as_tensor(space.high))
        self.act_bounds = (torch.as_tensor(act.low), torch.as_tensor(act.high))
        self.optimizer = torch.optim.Adam(actor_parameters(self.model.policy), lr=self.config.learning_rate)
        self._behaviour: BehaviourTerm | FNI | None = None
        if self.behaviour_weight > 0:
            self._behaviour = BehaviourTerm(self.model, self.behaviour_weight)  # type: ignore[arg-type]
        elif isinstance(self.model, FNI) and self.model.bc_weight > 0:
            self._behaviour = self.model
        self._sync()

    def _on_step(self) -> bool:
        if (
            not isinstance(self.model, OnPolicyAlgorithm)
            and self.num_timesteps - self._last >= self.config.every
        ):
            self._last = self.num_timesteps
            self.run()
        return True

    def _on_rollout_start(self) -> None:
        # PPO: after the previous update and before the next rollout is collected by this policy.
        if isinstance(self.model, OnPolicyAlgorithm):
            self._rollouts += 1
            if self._rollouts > 1:
                self.run()

    def _on_rollout_end(self) -> None:
        # The behaviour term needs demonstrations before the first update: the first states seen.
        if self._behaviour is not None and not self.demonstrations:
            self._collect()
            self._demonstrate()

    def _on_training_end(self) -> None:
        self.run()
        if isinstance(self._behaviour, BehaviourTerm):
            self._behaviour.close()

    def run(self) -> None:
        """Pull the envs' samples, take the configured gradient steps, copy the actor to env processes."""
        self._collect()
        self._demonstrate()
        if self.config.active and len(self._visited):
            self._optimise()
        if isinstance(self._behaviour, BehaviourTerm) and self._behaviour.losses:
            # The term's loss over the actor updates since the last run (FNI logs its own).
            self.losses["behaviour"] = float(np.mean(self._behaviour.losses))
            self.logger.record("harden/behaviour", self.losses["behaviour"])
            self._behaviour.losses.clear()
        self._sync()

    def _demonstrate(self) -> None:
        """π₀'s clipped actions on the clean states kept, in the actor's range, as the demonstrations."""
        if self._behaviour is None or not len(self._visited):
            return
        obs = torch.as_tensor(self._visited)
        with torch.no_grad():
            actions = torch.clamp(self.reference.action_tensor(obs), *self.act_bounds).numpy()
        low, high = self.act_bounds
        if not (bool(torch.all(low == -1.0)) and bool(torch.all(high == 1.0))):
            actions = self.model.policy.scale_action(actions)  # SB3's actors act in [-1, 1]
        self._behaviour.set_demonstrations(self._visited, actions)
        self.demonstrations = len(self._visited)

    def _collect(self) -> None:
        keep = self.config.memory
        for batch in self.training_env.env_method("take_samples"):
            for name in ("strikes", "lures", "visited"):
                old = getattr(self, f"_{name}")
                new = batch[name]
                joined = new if old.size == 0 else np.concatenate([old, new])
                setattr(self, f"_{name}", joined[-keep:])

    def _optimise(self) -> None:
        c = self.config
        sums = {"consistency": 0.0, "anchor": 0.0}
        policy = self.model.policy
        params = actor_parameters(policy)
        frozen = [p.requires_grad for p in params]  # the actor may be frozen for the algorithm's updates
        for p in params:
            p.requires_grad_(True)
        for _ in range(c.steps):
            loss = torch.zeros(())
            if c.anchor_weight > 0:
                obs = self._sample(self._visited)
                anchor = anchor_loss(
                    self.live.action_tensor, self.reference.action_tensor, obs, self.act_bounds
                )
                loss = loss + c.anchor_weight * anchor
                sums["anchor"] += float(anchor.detach())
            states, lures = self._consistency_batch() if c.consistency_weight > 0 else (None, None)
            if states is not None and lures is not None:
                term = consistency_loss(self.live.action_tensor, states, lures, self.epsilon, self.pgd_steps,
                                        self.bounds, self.act_bounds)  # fmt: skip
                loss = loss + c.consistency_weight * term
                sums["consistency"] += float(term.detach())
            if not loss.requires_grad:
                break
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
        for p, flag in zip(params, frozen, strict=True):
            p.requires_grad_(flag)
        policy.set_training_mode(False)
        self.losses = {k: v / c.steps for k, v in sums.items()}
        for k, v in self.losses.items():
            self.logger.record(f"harden/{k}", v)
        self.logger.record("harden/strikes_seen", len(self._strikes))
        if len(self._critical[0]):
            self.logger.record("harden/critical_states", len(self._critical[0]))

    def _consistency_batch(self) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        if self.config.consistency_on == "all":
            states = self._sample(self._visited)
            with torch.no_grad():
                lures = farther_bound(self.live.action_tensor(states), *self.act_bounds)
            return states, lures
        found, (fixed, fixed_lures) = len(self._strikes), self._critical
        if not found + len(fixed):
            return None, None
        idx = self._rng.integers(found + len(fixed), size=self.config.batch_size)
        if not len(fixed):
            return torch.as_tensor(self._strikes[idx]), torch.as_tensor(self._lures[idx])
        ours, theirs = idx[idx < found], idx[idx >= found] - found
        picked, picked_lures = fixed[theirs], fixed_lures[theirs]
        if found:
            picked = np.concatenate([self._strikes[ours], picked])
            picked_lures = np.concatenate([self._lures[ours], picked_lures])
        return torch.as_tensor(picked), torch.as_tensor(picked_lures)

    def _sample(self, pool: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(pool[self._rng.integers(len(pool), size=self.config.batch_size)])

    def _sync(self) -> None:
        # The attackers hold copies of the victim (loaded from its checkpoint, or in env processes).
        state = {k: v.detach().clone() for k, v in self.model.policy.state_dict().items()}
        self.training_env.env_method("load_victim_state", state)


def trainable_model(
    path: str, env: Any, hyperparams: dict[str, Any], seed: int, tensorboard_log: str | None = None
) -> tuple[BaseAlgorithm, bool]:
    """A new model of the checkpoint's algorithm with its architecture and weights, and whether its value
    function / critics start fresh (a slim checkpoint has none: the actor's warm-up is for them).

    TD3's target actor starts as the actor. The checkpoint is read without unpickling; optimiser states
    and replay buffers are not carried over.
    """
    info = inspect_sb3(path)
    algo = info["algo"]
    kwargs = dict(hyperparams)
    kwargs["policy_kwargs"] = {**info["policy_kwargs"], **kwargs.get("policy_kwargs", {})}
    model = algo_class(algo)("MlpPolicy", env, seed=seed, device="cpu", verbose=0,
                             tensorboard_log=tensorboard_log, **kwargs)  # fmt: skip
    unused = UNUSED_PARTS[algo]
    try:
        missing, unexpected = model.policy.load_state_dict(policy_state(path), strict=False)
    except RuntimeError as exc:
        raise ValueError(f"{path}: weights do not fit the {algo} architecture in its data ({exc})") from None
    if unexpected:
        raise ValueError(f"{path}: weights do not fit a {algo} policy (unexpected {unexpected})")
    lacking = [k for k in missing if not k.startswith(unused)]
    if lacking:
        raise ValueError(f"{path}: its checkpoint lacks the actor's {', '.join(lacking)}")
    target, actor = getattr(model.policy, "actor_target", None), getattr(model.policy, "actor", None)
    if target is not None and actor is not None and any(k.startswith("actor_target.") for k in missing):
        target.load_state_dict(actor.state_dict())
    return model, bool(missing)
