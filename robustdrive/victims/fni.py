"""An FNI-RL-style safe victim: SAC that learns to fear the collisions it can imagine.

FNI-RL (the paper's safe victim, ref. [39]; public code TMIS-Turbo/FNI-RL) adds a learned model of the
near future to SAC. This is that agent built on stable-baselines3's SAC:

- :class:`DynamicsEnsemble`: 5 Gaussian MLPs from (obs, action) to the normalised Δobs and a collision
  logit, each fitted on its own bootstrap batches of the replay buffer every ``model_train_freq`` steps.
- *fear* ``f(s, a)``: from a real state, imagine ``horizon`` steps (``a`` first, then the current actor,
  the ensemble's mean prediction as the next state); ``f = (1 − w)·P(collision within the horizon)
  + w·disagreement``, the disagreement being the ensemble's spread of predicted Δobs, clipped to [0, 1].
- critic target ``r + γ(1 − d)(min Q'(s', a') − α log π(a'|s') − β·f(s', a'))``; a collision
  transition's target is the pessimistic ``−C/(1 − γ)`` with SMBPO's penalty
  ``C = (r_max − r_min)/γ^H − r_max + (1 − γ)β/γ^H`` (as FNI-RL computes it), so a crash is worth less
  than any safe future within ``safe_horizon`` steps.
- actor loss ``α log π(a|s) − min Q(s, a) + β·f(s, a)``, ``a = π(s)``, differentiable through the
  imagined rollout; ``β = exp(log β)`` is a Lagrange multiplier moved each update toward ``target_fear``.
- optionally (``bc_weight`` > 0, after :meth:`FNI.set_demonstrations`) a behaviour term
  ``bc_weight·mean|Q|·(μ(s_D) − a_D)²`` on demonstration pairs, TD3+BC's regulariser (Fujimoto & Gu,
  2021; ``bc_weight`` = 1/α, their α = 2.5): fine-tuning an imitated actor then improves on what it
  imitated instead of climbing the critic's extrapolation off the demonstrated actions.

Where this differs from FNI-RL's code: the fear is per state and carries the actor's gradient (FNI-RL's is
one batch scalar computed without gradient, so it only shifts its losses by a constant); there is no
adversarial actor mixed into the imagined actions; the SAC parts keep SB3's defaults (batch 256, one
update a step) instead of FNI-RL's eight updates of 64.

The policy is SB3's ``SACPolicy``, so a checkpoint is an ordinary SAC zip that the safe victim loader
reads without unpickling; the ensemble rides beside it as ``dynamics.pth`` (a plain state dict) and the
multiplier in ``pytorch_variables.pth``.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.common.vec_env import VecNormalize
from torch import nn

from robustdrive.victims.behaviour import as_demonstrations, behaviour_loss, sample_demonstrations

#: Floor of the normaliser's standard deviations: constant features must not blow up imagined inputs.
_MIN_STD = 1e-2


class CostSamples(NamedTuple):
    """A replay batch with the collision label of each transition."""

    observations: torch.Tensor
    actions: torch.Tensor
    next_observations: torch.Tensor
    dones: torch.Tensor
    rewards: torch.Tensor
    costs: torch.Tensor


class CostReplayBuffer(ReplayBuffer):
    """SB3's replay buffer plus a cost column: 1 where the step's ``info["collision"]`` was true.

    SB3 passes each step's infos to :meth:`add` but stores none of them; the cost model needs the label.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if self.optimize_memory_usage:
            raise ValueError("CostReplayBuffer does not support optimize_memory_usage=True")
        self.costs = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Store one vectorised step; the cost goes in the row :meth:`ReplayBuffer.add` fills."""
        self.costs[self.pos] = [float(bool(info.get("collision", False))) for info in infos]
        super().add(obs, next_obs, action, reward, done, infos)

    def sample_costs(self, batch_size: int, env: VecNormalize | None = None) -> CostSamples:
        """A uniform batch of transitions with their costs (timeouts are not terminal, as in SB3)."""
        inds = np.random.randint(0, self.size(), size=batch_size)
        envs = np.random.randint(0, self.n_envs, size=batch_size)
        dones = self.dones[inds, envs] * (1 - self.timeouts[inds, envs])
        data = (
            self._normalize_obs(self.observations[inds, envs], env),
            self.actions[inds, envs],
            self._normalize_obs(self.next_observations[inds, envs], env),
            dones.reshape(-1, 1),
            self._normalize_reward(self.rewards[inds, envs].reshape(-1, 1), env),
            self.costs[inds, envs].reshape(-1, 1),
        )
        return CostSamples(*(self.to_torch(np.asarray(x)) for x in data))

    def flat(self) -> dict[str, np.ndarray]:
        """Every stored transition (all envs) as flat arrays, for fitting the dynamics model."""
        n = self.size()
        return {
            name: getattr(self, name)[:n].reshape(n * self.n_envs, -1)
            for name in ("observations", "actions", "next_observations", "costs")
        }


class _EnsembleLinear(nn.Module):
    """``E`` independent linear layers applied as one batched matmul to inputs of shape (E, B, in)."""

    def __init__(self, members: int, n_in: int, n_out: int) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(n_in)  # nn.Linear's default initialisation, per member
        self.weight = nn.Parameter(torch.empty(members, n_in, n_out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(members, 1, n_out).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class DynamicsEnsemble(nn.Module):
    """Gaussian models of Δobs with a collision logit, one per member, and their imagined step.

    Inputs and Δobs targets are normalised with the replay buffer's statistics at each fit (kept as
    buffers, so they are saved with the weights). The log-variances are softly bounded by learned limits,
    as in PETS/MBPO, so the Gaussian NLL cannot run away on rarely seen states.
    """

    obs_mean: torch.Tensor
    obs_std: torch.Tensor
    delta_mean: torch.Tensor
    delta_std: torch.Tensor
    fitted: torch.Tensor

    def __init__(self, obs_dim: int, act_dim: int, members: int = 5, hidden: int = 128) -> None:
        super().__init__()
        self.obs_dim, self.members = obs_dim, members
        self.layers = nn.ModuleList(
            [_EnsembleLinear(members, n_in, n_out)
             for n_in, n_out in ((obs_dim + act_dim, hidden), (hidden, hidden), (hidden, 2 * obs_dim + 1))]
        )  # fmt: skip
        self.max_log_var = nn.Parameter(torch.full((obs_dim,), 0.5))
        self.min_log_var = nn.Parameter(torch.full((obs_dim,), -10.0))
        for name, size in (("obs_mean", obs_dim), ("delta_mean", obs_dim)):
            self.register_buffer(name, torch.zeros(size))
        for name, size in (("obs_std", obs_dim), ("delta_std", obs_dim)):
            self.register_buffer(name, torch.ones(size))
        #: 1 once fitted: an unfitted model's fear is noise, so the agent ignores it until then.
        self.register_buffer("fitted", torch.zeros(()))

    def set_normalizer(self, obs: torch.Tensor, delta: torch.Tensor) -> None:
        """Normalise inputs and targets with these samples' statistics."""
        for name, x in (("obs", obs), ("delta", delta)):
            getattr(self, f"{name}_mean").copy_(x.mean(0))
            getattr(self, f"{name}_std").copy_(x.std(0).clamp_min(_MIN_STD) if len(x) > 1 else 1.0)

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Normalised Δobs mean, raw log-variance and collision logit of every member.

        ``obs``/``actions`` are (B, ·), shared by all members, or (E, B, ·), one batch per member.
        """
        x = torch.cat([(obs - self.obs_mean) / self.obs_std, actions], dim=-1)
        if x.dim() == 2:
            x = x.expand(self.members, *x.shape)
        for layer in self.layers[:-1]:
            x = F.relu(layer(x))
        mean, log_var, logit = self.layers[-1](x).split([self.obs_dim, self.obs_dim, 1], dim=-1)
        return mean, log_var, logit.squeeze(-1)

    def losses(
        self, obs: torch.Tensor, actions: torch.Tensor, next_obs: torch.Tensor, costs: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(Gaussian NLL of Δobs + log-variance bound penalty, collision BCE) on per-member batches."""
        mean, log_var, logit = self(obs, actions)
        log_var = self.max_log_var - F.softplus(self.max_log_var - log_var)
        log_var = self.min_log_var + F.softplus(log_var - self.min_log_var)
        target = (next_obs - obs - self.delta_mean) / self.delta_std
        nll = (((mean - target) ** 2) * torch.exp(-log_var) + log_var).mean()
        bound = 0.01 * (self.max_log_var.sum() - self.min_log_var.sum())
        return nll + bound, F.binary_cross_entropy_with_logits(logit, costs)

    def imagine(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """One imagined step: the members' mean next obs, collision probability and disagreement."""
        mean, _, logit = self(obs, actions)
        next_obs = obs + self.delta_mean + self.delta_std * mean.mean(0)
        # The members' spread (biased std: torch.std over the member dim is ~10x slower on CPU).
        disagreement = (mean - mean.mean(0)).square().mean(0).sqrt().mean(-1)
        return next_obs, torch.sigmoid(logit).mean(0), disagreement


class FNI(SAC):
    """SAC with a fear of imagined collisions (see the module docstring for the equations)."""

    def __init__(
        self,
        policy: Any,
        env: Any,
        *,
        ensemble_size: int = 5,
        model_hidden: int = 128,
        model_lr: float = 1e-3,
        model_batch_size: int = 64,
        model_train_freq: int = 250,
        model_gradient_steps: int = 250,
        horizon: int = 3,
        fear_batch_size: int = 64,
        uncertainty_weight: float = 0.1,
        target_fear: float = 0.05,
        beta_init: float = 1.0,
        beta_lr: float = 1e-4,
        safe_horizon: int = 10,
        bc_weight: float = 0.0,
        _init_setup_model: bool = True,
        **sac_kwargs: Any,
    ) -> None:
        buffer_cls = sac_kwargs.pop("replay_buffer_class", None) or CostReplayBuffer
        if not issubclass(buffer_cls, CostReplayBuffer):
            raise ValueError("FNI needs the collision labels of CostReplayBuffer; drop replay_buffer_class")
        if sac_kwargs.get("n_steps", 1) != 1:
            raise ValueError("FNI supports one-step returns only; drop n_steps")
        if min(horizon, ensemble_size, model_train_freq, fear_batch_size) < 1:
            raise ValueError("horizon, ensemble_size, model_train_freq and fear_batch_size must be >= 1")
        if not 0.0 <= uncertainty_weight <= 1.0 or beta_init <= 0.0 or bc_weight < 0.0:
            raise ValueError("uncertainty_weight must be in [0, 1], beta_init > 0 and bc_weight >= 0")
        super().__init__(policy, env, replay_buffer_class=buffer_cls, _init_setup_model=False, **sac_kwargs)
        #: Members of the dynamics ensemble.
        self.ensemble_size = ensemble_size
        #: Width of each member's two hidden layers.
        self.model_hidden = model_hidden
        #: Adam learning rate of the ensemble.
        self.model_lr = model_lr
        #: Transitions per member per model update (each member draws its own: a bootstrap).
        self.model_batch_size = model_batch_size
        #: Environment steps between two fits of the ensemble.
        self.model_train_freq = model_train_freq
        #: Model updates per fit.
        self.model_gradient_steps = model_gradient_steps
        #: Imagined steps behind each fear value.
        self.horizon = horizon
        #: States of each batch whose fear enters the actor loss (FNI-RL imagines from 64 states).
        self.fear_batch_size = fear_batch_size
        #: Weight w of the ensemble disagreement in the fear (1 − w weighs the collision probability).
        self.uncertainty_weight = uncertainty_weight
        #: Fear the multiplier β steers the policy's mean fear toward.
        self.target_fear = target_fear
        #: Initial β.
        self.beta_init = beta_init
        #: Adam learning rate of log β.
        self.beta_lr = beta_lr
        #: H in SMBPO's violation penalty: a crash must cost more than H steps of the best reward.
        self.safe_horizon = safe_horizon
        #: Weight of the behaviour term on the demonstrations (0: none).
        self.bc_weight = bc_weight
        #: Demonstration observations and actions of the behaviour term: per session, not saved.
        self.demonstrations: tuple[torch.Tensor, torch.Tensor] | None = None
        self._last_model_fit = 0
        self._last_fear = 0.0
        #: One row per fit (timesteps, model_loss, cost_loss, beta, fear): not saved.
        self.fit_history: list[dict[str, float]] = []
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        space = self.observation_space
        assert isinstance(space, spaces.Box) and isinstance(self.action_space, spaces.Box)  # SAC's spaces
        obs_dim, act_dim = int(np.prod(space.shape)), int(np.prod(self.action_space.shape))
        self.dynamics = DynamicsEnsemble(obs_dim, act_dim, self.ensemble_size, self.model_hidden)
        self.dynamics.to(self.device).requires_grad_(False)  # only _fit_dynamics trains it
        self.dynamics_optimizer = torch.optim.Adam(self.dynamics.parameters(), lr=self.model_lr)
        self.log_beta = torch.full((1,), math.log(self.beta_init), device=self.device, requires_grad=True)
        self.beta_optimizer = torch.optim.Adam([self.log_beta], lr=self.beta_lr)
        self._obs_low = torch.as_tensor(space.low, dtype=torch.float32, device=self.device)
        self._obs_high = torch.as_tensor(space.high, dtype=torch.float32, device=self.device)

    def _excluded_save_params(self) -> list[str]:
        # The buffer class is fixed by __init__; the bounds are rebuilt; the history is per session.
        extra = ["replay_buffer_class", "fit_history", "demonstrations", "_obs_low", "_obs_high"]
        return [*super()._excluded_save_params(), *extra]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return [*state_dicts, "dynamics", "dynamics_optimizer", "beta_optimizer"], [*variables, "log_beta"]

    def set_demonstrations(self, obs: np.ndarray, actions: np.ndarray) -> None:
        """The (observation, action) pairs the behaviour term keeps the actor's mean near."""
        self.demonstrations = as_demonstrations(obs, actions, self.device)

    def _behaviour_loss(self, batch_size: int) -> torch.Tensor:
        """Mean squared gap between the actor's mean action and the demonstrated one, on a minibatch."""
        if self.demonstrations is None:
            raise ValueError("FNI's bc_weight needs demonstrations: add an imitation: section to the config")
        obs, actions = sample_demonstrations(self.demonstrations, batch_size)
        return behaviour_loss(self.actor(obs, deterministic=True), actions)

    @property
    def beta(self) -> float:
        """The current multiplier of the fear."""
        return float(self.log_beta.detach().exp())

    def fear(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Fear of each (state, action) from a ``horizon``-step imagined rollout; shape (B,)."""
        safe = torch.ones(len(obs), device=obs.device)
        doubt = torch.zeros(len(obs), device=obs.device)
        for t in range(self.horizon):
            next_obs, p_collision, disagreement = self.dynamics.imagine(obs, actions)
            safe = safe * (1.0 - p_collision)
            doubt = doubt + disagreement.clamp(0.0, 1.0)
            if t + 1 < self.horizon:
                obs = torch.maximum(torch.minimum(next_obs, self._obs_high), self._obs_low)
                actions, _ = self.actor.action_log_prob(obs)
        w = self.uncertainty_weight
        return (1.0 - w) * (1.0 - safe) + w * doubt / self.horizon

    def violation_value(self) -> float:
        """SMBPO's pessimistic value of a collision, from the replay buffer's reward bounds."""
        assert self.replay_buffer is not None
        rewards = self.replay_buffer.rewards[: self.replay_buffer.size()]
        r_min, r_max = float(rewards.min()), float(rewards.max())
        decay = self.gamma**self.safe_horizon
        cost = (r_max - r_min) / decay - r_max + (1.0 - self.gamma) * self.beta / decay
        return -cost / (1.0 - self.gamma)

    def _fit_dynamics(self) -> None:
        """Refit the ensemble on the whole replay buffer (bootstrap batches per member)."""
        assert isinstance(self.replay_buffer, CostReplayBuffer)
        data = {k: torch.as_tensor(v, device=self.device) for k, v in self.replay_buffer.flat().items()}
        obs, actions, next_obs = data["observations"], data["actions"], data["next_observations"]
        costs = data["costs"].squeeze(-1)
        self.dynamics.set_normalizer(obs, next_obs - obs)
        self.dynamics.requires_grad_(True)
        model_losses, cost_losses = [], []
        for _ in range(self.model_gradient_steps):
            idx = torch.randint(len(obs), (self.ensemble_size, self.model_batch_size), device=self.device)
            model_loss, cost_loss = self.dynamics.losses(obs[idx], actions[idx], next_obs[idx], costs[idx])
            self.dynamics_optimizer.zero_grad()
            (model_loss + cost_loss).backward()
            self.dynamics_optimizer.step()
            model_losses.append(model_loss.item())
            cost_losses.append(cost_loss.item())
        self.dynamics.requires_grad_(False)
        self.dynamics.fitted.fill_(1.0)
        self._last_model_fit = self.num_timesteps
        self.fit_history.append({"timesteps": self.num_timesteps, "model_loss": float(np.mean(model_losses)),
                                 "cost_loss": float(np.mean(cost_losses)), "beta": self.beta,
                                 "fear": self._last_fear})  # fmt: skip

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """SAC's update with the fear in the critic target and actor loss, and β's dual step."""
        assert isinstance(self.replay_buffer, CostReplayBuffer)
        if self.num_timesteps - self._last_model_fit >= self.model_train_freq:
            self._fit_dynamics()
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        fitted = bool(self.dynamics.fitted)
        violation = self.violation_value()
        stats: dict[str, list[float]] = {k: [] for k in ("ent_coef", "ent_coef_loss", "actor", "critic")}
        stats["fear"] = []
        stats["bc"] = []

        for step in range(gradient_steps):
            data = self.replay_buffer.sample_costs(batch_size, env=self._vec_normalize_env)
            if self.use_sde:
                self.actor.reset_noise()
            actions_pi, log_prob = self.actor.action_log_prob(data.observations)
            log_prob = log_prob.reshape(-1, 1)
            ent_coef = self._entropy_step(log_prob, stats)
            beta = self.log_beta.detach().exp()

            with torch.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(data.next_observations)
                next_q = torch.cat(self.critic_target(data.next_observations, next_actions), dim=1)
                next_q = next_q.min(dim=1, keepdim=True).values - ent_coef * next_log_prob.reshape(-1, 1)
                if fitted:
                    next_q = next_q - beta * self.fear(data.next_observations, next_actions).reshape(-1, 1)
                target = data.rewards + (1 - data.dones) * self.gamma * next_q
                target = torch.where(data.costs > 0.5, torch.full_like(target, violation), target)

            current_q = self.critic(data.observations, data.actions)
            critic_loss = 0.5 * sum(F.mse_loss(q, target) for q in current_q)
            assert isinstance(critic_loss, torch.Tensor)
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            q_pi = torch.cat(self.critic(data.observations, actions_pi), dim=1)
            actor_loss = ent_coef * log_prob - q_pi.min(dim=1, keepdim=True).values
            actor_loss = actor_loss.mean()
            if fitted:
                # The imagined rollouts with gradient are the costly part: a sub-batch is enough here.
                k = self.fear_batch_size
                fear = self.fear(data.observations[:k], actions_pi[:k])
                actor_loss = actor_loss + beta * fear.mean()
            if self.bc_weight > 0:
                # TD3+BC's scale: the Q term's size, so bc_weight means the same whatever the reward scale.
                q_scale = q_pi.detach().abs().mean()
                bc = self._behaviour_loss(batch_size)
                actor_loss = actor_loss + self.bc_weight * q_scale * bc
                stats["bc"].append(bc.item())
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()

            if fitted:
                # Dual ascent: β grows while the policy's fear is above the target, shrinks below it.
                mean_fear = float(fear.detach().mean())
                beta_loss = -(self.log_beta * (mean_fear - self.target_fear)).sum()
                self.beta_optimizer.zero_grad()
                beta_loss.backward()
                self.beta_optimizer.step()
                stats["fear"].append(mean_fear)

            if step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
            stats["actor"].append(actor_loss.item())
            stats["critic"].append(critic_loss.item())

        self._n_updates += gradient_steps
        if stats["fear"]:
            self._last_fear = float(np.mean(stats["fear"]))
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", np.mean(stats["ent_coef"]))
        self.logger.record("train/actor_loss", np.mean(stats["actor"]))
        self.logger.record("train/critic_loss", np.mean(stats["critic"]))
        if stats["ent_coef_loss"]:
            self.logger.record("train/ent_coef_loss", np.mean(stats["ent_coef_loss"]))
        if stats["bc"]:
            self.logger.record("fni/bc_loss", np.mean(stats["bc"]))
        self.logger.record("fni/beta", self.beta)
        self.logger.record("fni/fear", self._last_fear)
        self.logger.record("fni/violation_value", violation)
        if self.fit_history:
            self.logger.record("fni/model_loss", self.fit_history[-1]["model_loss"])
            self.logger.record("fni/cost_loss", self.fit_history[-1]["cost_loss"])

    def _entropy_step(self, log_prob: torch.Tensor, stats: dict[str, list[float]]) -> torch.Tensor:
        """SAC's entropy coefficient, with its own update when it is learned (as SB3 does it)."""
        if self.ent_coef_optimizer is None or self.log_ent_coef is None:
            stats["ent_coef"].append(float(self.ent_coef_tensor))
            return self.ent_coef_tensor
        ent_coef = torch.exp(self.log_ent_coef.detach())
        assert isinstance(self.target_entropy, float)
        loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
        self.ent_coef_optimizer.zero_grad()
        loss.backward()
        self.ent_coef_optimizer.step()
        stats["ent_coef"].append(ent_coef.item())
        stats["ent_coef_loss"].append(loss.item())
        return ent_coef


__all__ = ["FNI", "CostReplayBuffer", "CostSamples", "DynamicsEnsemble"]
