"""Behaviour cloning with DAgger: a competent victim initialised from the gap-accepting driver.

Plain PPO does not learn to yield in an honest scenario (it converges to "always go",
``../shared/SUMO-NOTES.md``), so a competent victim starts by imitating the privileged gap-accepting
driver: DAgger (Ross et al., 2011) rolls out a mixture of expert and learner, labels every visited
state with the expert's action, and refits the learner's deterministic action on all labels so far.
The learner is the deterministic action of an ordinary SB3 policy — PPO's Gaussian mean, SAC's (and
FNI's) squashed mean or TD3's actor — so the result is saved as an SB3 ``.zip``, RL can fine-tune it
with the paper's reward, and it loads as a victim like any other checkpoint. The ``imitation`` library
would do this, but its 1.0 release pins stable-baselines3 ~2.2 and gymnasium ~0.29.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch

from robustdrive.envs import LeftTurnEnv
from robustdrive.envs.drivers import GapAcceptingDriver
from robustdrive.envs.observation import (
    CARS_PER_LANE,
    EXTENDED,
    SENSOR_RANGE,
    approach_features,
    read_approach,
)
from robustdrive.evaluation import episode_metrics, rollout
from robustdrive.seeds import IMITATION, IMITATION_CHECK, IMITATION_ROUND_STRIDE
from robustdrive.victims.sb3 import POLICIES, SB3Victim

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
    #: Minibatch gradient steps of each round's refit on all labels so far (a fixed count, not epochs:
    #: the sharp brake/go boundary needs thousands of steps, and epochs would grow with the data).
    gradient_steps: int = 5000
    #: Gradient steps of the last round's refit (0: ``gradient_steps``): the final clone is fitted on
    #: all the data, so it is where a long fit pays, while the earlier rounds only steer the rollouts.
    final_gradient_steps: int = 0
    #: Minibatch size.
    batch_size: int = 256
    #: Adam learning rate.
    learning_rate: float = 1e-3
    #: Loss weight of states where the expert does not floor the throttle: they are rare (≈ 16%) yet
    #: decide whether the clone yields.
    brake_weight: float = 1.0
    #: Episodes of the quick check after every round (seeds outside the evaluation range).
    check_episodes: int = 20
    #: First seed of the imitation episodes (in :data:`robustdrive.seeds.IMITATION`).
    seed: int = 200_000
    #: Label with the privileged driver (sees every car) or with the same driver reading only the
    #: observation, whose actions are a function of what the clone sees and so can be imitated exactly.
    privileged: bool = True
    #: The expert's planned braking reserve (``GapAcceptingDriver.brake_fraction``).
    brake_fraction: float = 1.0
    #: The expert's time margin around each oncoming car (s).
    margin: float = 0.5
    #: Where the expert plans to stop, metres before the conflict area: room for a clone that creeps.
    stop_buffer: float = 1.0
    #: Within this many metres of its stopping point the expert waits with full braking, not creeping.
    hold_distance: float = 0.0
    #: The expert also slows down to meet a later gap (``GapAcceptingDriver.plan_ahead``).
    plan_ahead: bool = False
    #: Jittered copies of every visited state, labelled by the expert (needs ``privileged=False``: the
    #: unprivileged expert is a function of the observation, so any observation can be labelled without
    #: simulating it). They teach the clone the boundary between braking and going around its states.
    augment: int = 0


class DaggerResult(NamedTuple):
    """What DAgger leaves besides the fitted policy."""

    #: One row a round: round, beta, samples, loss and the quick check's SR, CR, AS.
    history: list[dict[str, Any]]
    #: Every labelled observation (visited and jittered), for a behaviour term during RL fine-tuning.
    observations: np.ndarray
    #: The expert's action for each observation.
    actions: np.ndarray


def learner(policy: Any) -> SB3Victim:
    """The deterministic, differentiable action of an SB3 PPO, SAC (FNI) or TD3 policy."""
    for (module, name), algo in POLICIES.items():
        if type(policy).__module__ == module and type(policy).__name__ == name:
            return SB3Victim(policy, algo)
    raise ValueError(f"cannot imitate into a {type(policy).__name__}; expected one of PPO, SAC, TD3")


def actor_parameters(policy: Any, log_std: bool = False) -> list[torch.nn.Parameter]:
    """The parameters that shape the deterministic action (not the critics; PPO's log-std if asked)."""
    if hasattr(policy, "actor"):
        return list(policy.actor.parameters())
    std = [policy.log_std] if log_std else []
    return [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters(), *std]


def jitter(obs: np.ndarray, rng: np.random.Generator, lanes: int, cars: int, v_max: float) -> np.ndarray:
    """A nearby observation: ego speed ±3 m/s, distance to the conflict area ±10 m, and each shown car's
    distance ±10 m and speed ±2 m/s (its time to arrival kept consistent); empty slots stay empty.

    Only the features the unprivileged expert reads are moved (see ``observation.extended_features``).
    """
    out = np.array(obs, dtype=np.float32, copy=True)
    out[0] = np.clip(out[0] + rng.uniform(-3, 3) / v_max, 0.0, 1.0)
    out[EXTENDED] = np.clip(out[EXTENDED] + rng.uniform(-10, 10) / SENSOR_RANGE, -0.1, 1.0)
    for j in range(lanes * cars):
        k = EXTENDED + 1 + 2 * j
        car = read_approach(out[k], out[k + 1])
        if car is None:
            continue
        d = float(np.clip(car[0] + rng.uniform(-10, 10), -10.0, SENSOR_RANGE - 1.0))
        out[k : k + 2] = approach_features(d, max(car[1] + rng.uniform(-2, 2), 0.1))
    return out


def fit(
    policy: Any, obs: np.ndarray, actions: np.ndarray, config: DaggerConfig, rng: np.random.Generator,
    steps: int | None = None, weights: np.ndarray | None = None,
) -> float:  # fmt: skip
    """Regress the policy's deterministic action on the labels (weighted MSE) for ``steps`` (default
    ``config.gradient_steps``) minibatch steps; returns the final loss.

    ``weights``: one per label element (shape of ``actions``; default: ``config.brake_weight`` where
    the label is below full throttle, else 1).

    TD3's target actor is set to the fitted actor, so that fine-tuning starts from the clone.
    """
    act = learner(policy).action_tensor
    opt = torch.optim.Adam(actor_parameters(policy), lr=config.learning_rate)
    # Annealed to zero: the last, small steps sharpen the brake/go boundary that a constant rate blurs.
    steps = config.gradient_steps if steps is None else steps
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(steps, 1))
    x = torch.as_tensor(obs, dtype=torch.float32)
    y = torch.as_tensor(actions, dtype=torch.float32)
    w_all = torch.where(y < 0.99, config.brake_weight, 1.0) if weights is None else torch.as_tensor(weights)
    policy.train()
    losses: list[float] = []
    for _ in range(steps):
        idx = torch.as_tensor(rng.integers(0, len(x), size=min(config.batch_size, len(x))))
        w = w_all[idx]
        loss = (w * (act(x[idx]) - y[idx]) ** 2).sum() / w.sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
        schedule.step()
        losses.append(loss.item())
    # The mean of the last 10% of steps: one minibatch's loss is too noisy to report.
    loss_value = float(np.mean(losses[-max(1, len(losses) // 10) :]))
    policy.eval()
    if hasattr(policy, "actor_target"):
        policy.actor_target.load_state_dict(policy.actor.state_dict())
    return loss_value


def _check_seed(config: DaggerConfig, k: int) -> int:
    """The first seed of round ``k``'s quick check (placed in its range as the rollouts are in theirs)."""
    return IMITATION_CHECK.at(
        config.seed - IMITATION.start + k * IMITATION_ROUND_STRIDE, config.check_episodes
    )


def dagger(
    env: LeftTurnEnv,
    policy: Any,
    config: DaggerConfig = DaggerConfig(),
    on_round: Callable[[dict[str, Any]], None] | None = None,
) -> DaggerResult:
    """Train ``policy`` (an SB3 PPO, SAC or TD3 policy on an extended observation) by DAgger in ``env``."""
    IMITATION.at(config.seed - IMITATION.start, 1 + (config.rounds + 1) * config.episodes_per_round)
    rng = np.random.default_rng(config.seed)
    env.reset(seed=config.seed)  # starts SUMO so the expert can read the junction geometry
    expert = GapAcceptingDriver.for_env(
        env, brake_fraction=config.brake_fraction, margin=config.margin, plan_ahead=config.plan_ahead,
        stop_buffer=config.stop_buffer, hold_distance=config.hold_distance,
    )  # fmt: skip
    if not config.privileged:
        expert.env = None
    elif config.augment:
        raise ValueError("augment needs the unprivileged expert (privileged: false)")
    cars = CARS_PER_LANE[env.unwrapped.config.observation]  # type: ignore[attr-defined]
    student = learner(policy)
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
                for _ in range(config.augment):
                    near = jitter(obs, rng, len(expert.zones), cars, expert.v_max)
                    xs.append(near)
                    ys.append(expert.act(near))
                action = label if rng.random() < beta else student.act(obs)
                obs, _, terminated, truncated, _ = env.step(action)
                done = terminated or truncated
        last = k == config.rounds and config.final_gradient_steps
        steps = config.final_gradient_steps if last else config.gradient_steps
        loss = fit(policy, np.asarray(xs), np.asarray(ys), config, rng, steps)
        check = episode_metrics(rollout(env, student, config.check_episodes, seed=_check_seed(config, k)))
        row = {"round": k, "beta": beta, "samples": len(xs), "loss": loss,
               "SR": check["SR"].value, "CR": check["CR"].value, "AS": check["AS"].value}  # fmt: skip
        history.append(row)
        log.info("DAgger round %d: %d samples, loss %.4f, check SR %.2f CR %.2f AS %.1f",
                 k, len(xs), loss, row["SR"], row["CR"], row["AS"])  # fmt: skip
        if on_round is not None:
            on_round(row)
    return DaggerResult(history, np.asarray(xs), np.asarray(ys))
