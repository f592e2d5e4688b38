"""Behaviour cloning with DAgger: a competent victim initialised from the gap-accepting driver.

Plain PPO does not learn to yield in an honest scenario (it converges to "always go",
``../shared/SUMO-NOTES.md``), so a competent victim starts by imitating the privileged gap-accepting
driver: DAgger (Ross et al., 2011) rolls out a mixture of expert and learner, labels every visited
state with the expert's action, and refits the learner's deterministic action on all labels so far.
The result is an ordinary SB3 ``MlpPolicy`` (saved as an SB3 ``.zip``) that RL can fine-tune with
the paper's reward and that loads as a victim like any other checkpoint. The ``imitation`` library
would do this, but its 1.0 release pins stable-baselines3 ~2.2 and gymnasium ~0.29.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from robustdrive.envs import LeftTurnEnv
from robustdrive.envs.drivers import GapAcceptingDriver
from robustdrive.evaluation import episode_metrics, rollout

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DaggerConfig:
    """Settings of the DAgger loop."""

    #: DAgger rounds after the first, pure-expert one.
    rounds: int = 5
    #: Episodes rolled out per round.
    episodes_per_round: int = 40
    #: Probability of executing the expert's action in round k is ``beta ** k``.
    beta: float = 0.5
    #: Passes over the aggregated data per round.
    epochs: int = 30
    #: Minibatch size.
    batch_size: int = 256
    #: Adam learning rate.
    learning_rate: float = 1e-3
    #: Loss weight of states where the expert does not floor the throttle: they are rare (≈ 16%) yet
    #: decide whether the clone yields.
    brake_weight: float = 1.0
    #: Episodes of the quick check after every round (seeds outside the evaluation range).
    check_episodes: int = 20
    #: First seed of the imitation episodes (kept apart from evaluation seeds 0..99).
    seed: int = 200_000
    #: Label with the privileged driver (sees every car) or with the same driver reading only the
    #: observation, whose actions are a function of what the clone sees and so can be imitated exactly.
    privileged: bool = True
    #: The expert's planned braking reserve (``GapAcceptingDriver.brake_fraction``).
    brake_fraction: float = 1.0


def deterministic_action(policy: Any, obs: torch.Tensor) -> torch.Tensor:
    """The mean action of an SB3 ``ActorCriticPolicy`` (what ``predict(deterministic=True)`` returns)."""
    features = policy.extract_features(obs, policy.pi_features_extractor)
    return policy.action_net(policy.mlp_extractor.forward_actor(features))


class _Learner:
    def __init__(self, policy: Any) -> None:
        self.policy = policy

    def act(self, obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            a = deterministic_action(self.policy, torch.as_tensor(obs, dtype=torch.float32)[None])
        return np.clip(a.numpy()[0], -1.0, 1.0).astype(np.float32)


def fit(
    policy: Any, obs: np.ndarray, actions: np.ndarray, config: DaggerConfig, rng: np.random.Generator
) -> float:
    """Regress the policy's deterministic action on the labels (MSE); returns the last epoch's loss."""
    params = [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters()]
    opt = torch.optim.Adam(params, lr=config.learning_rate)
    x = torch.as_tensor(obs, dtype=torch.float32)
    y = torch.as_tensor(actions, dtype=torch.float32)
    loss_value = float("nan")
    policy.train()
    for _ in range(config.epochs):
        order = rng.permutation(len(x))
        total = 0.0
        for start in range(0, len(x), config.batch_size):
            idx = torch.as_tensor(order[start : start + config.batch_size])
            weight = torch.where(y[idx] < 0.99, config.brake_weight, 1.0)
            loss = (weight * (deterministic_action(policy, x[idx]) - y[idx]) ** 2).sum() / weight.sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        loss_value = total / len(x)
    policy.eval()
    return loss_value


def dagger(
    env: LeftTurnEnv,
    policy: Any,
    config: DaggerConfig = DaggerConfig(),
    on_round: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Train ``policy`` (an SB3 ActorCriticPolicy on the extended observation) by DAgger in ``env``."""
    rng = np.random.default_rng(config.seed)
    env.reset(seed=config.seed)  # starts SUMO so the expert can read the junction geometry
    expert = GapAcceptingDriver.for_env(env, brake_fraction=config.brake_fraction)
    if not config.privileged:
        expert.env = None
    learner = _Learner(policy)
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    history = []
    seed = config.seed
    for k in range(config.rounds + 1):
        beta = config.beta**k
        for _ in range(config.episodes_per_round):
            seed += 1
            obs, _ = env.reset(seed=seed)
            done = False
            while not done:
                label = expert.act(obs)
                xs.append(obs)
                ys.append(label)
                action = label if rng.random() < beta else learner.act(obs)
                obs, _, terminated, truncated, _ = env.step(action)
                done = terminated or truncated
        loss = fit(policy, np.asarray(xs), np.asarray(ys), config, rng)
        check = episode_metrics(
            rollout(env, learner, config.check_episodes, seed=config.seed + 100_000 + k * 1000)
        )
        row = {"round": k, "beta": beta, "samples": len(xs), "loss": loss,
               "SR": check["SR"].value, "CR": check["CR"].value, "AS": check["AS"].value}  # fmt: skip
        history.append(row)
        log.info("DAgger round %d: %d samples, loss %.4f, check SR %.2f CR %.2f AS %.1f",
                 k, len(xs), loss, row["SR"], row["CR"], row["AS"])  # fmt: skip
        if on_round is not None:
            on_round(row)
    return history
