"""Black-box perturbation generators: the paper's threat model, in which the attacker sees the victim's
observations and actions but never its gradients.

- ``query`` — at each attacked step, a gradient-free search of the ε-ball from victim action queries
  only: antithetic NES estimates of the lure loss's gradient (Ilyas et al., 2018), signed projected
  steps as PGD takes, the best queried point kept. ``queries`` is its budget per attacked step.
- ``surrogate`` — transfer: a surrogate policy distilled from (observation, action) pairs the attacker
  recorded by querying the victim (:func:`fit_surrogate`, ``queries`` in total), and PGD on the surrogate;
  the perturbation is applied to the real victim, which is not queried at attack time. The surrogate is
  fitted once per victim and budget (``robustdrive attack --pg surrogate`` fits it into the detect root,
  as the fallback's detectors are) and is a file like any other (``--surrogate``).

Every victim query goes through :class:`QueryBudget`, which counts each observation asked about (a batch
of n is n queries) and refuses one more than its budget: a generator cannot exceed it. Each attacked
step's queries are recorded in the episode's trace (``StepTrace.queries``), the surrogate's in its file.
"""

from __future__ import annotations

import json
import pickle
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from attacks.perturbation import GradientPerturbation, project_linf
from robustdrive.seeds import SURROGATE


class QueryBudgetExceeded(RuntimeError):
    """A generator asked the victim more than its budget allows."""


class QueryBudget:
    """The victim as a black box: its ``act()`` only, each observation counted, at most ``budget``."""

    def __init__(self, victim: Any, budget: int) -> None:
        self._act: Callable[[np.ndarray], np.ndarray] = victim.act
        #: robustdrive's victims (:class:`robustdrive.victims.Victim`) take a batch; any other policy (a
        #: scripted driver, a user's) is asked one observation at a time. Read from the class: the
        #: instance's gradient side is never touched.
        self._batched = callable(getattr(type(victim), "action_tensor", None))
        self.budget = int(budget)
        self.used = 0

    @property
    def left(self) -> int:
        """Queries still allowed."""
        return self.budget - self.used

    def act(self, obs: np.ndarray, batch: bool = False) -> np.ndarray:
        """The victim's action for one observation (``batch``: for each row), counted."""
        n = len(obs) if batch else 1
        if n > self.left:
            raise QueryBudgetExceeded(f"{n} more queries would exceed the budget of {self.budget}")
        self.used += n
        x = np.asarray(obs, dtype=np.float32)
        if batch and not self._batched:
            return np.stack([np.asarray(self._act(row), dtype=np.float32) for row in x])
        return np.asarray(self._act(x), dtype=np.float32)


def _lure_losses(budget: QueryBudget, points: np.ndarray, lure: np.ndarray) -> np.ndarray:
    """‖π(x) − a'‖² of each row of ``points``, from victim queries."""
    actions = budget.act(points, batch=True).reshape(len(points), -1)
    return np.asarray(((actions - lure) ** 2).sum(axis=1), dtype=np.float64)


@dataclass
class QueryPerturbation:
    """Targeted L∞ perturbation from victim action queries alone (antithetic NES, signed steps)."""

    #: L∞ radius of δ, in observation units.
    epsilon: float = 0.1
    #: Victim queries per attacked step (the random start counts one).
    queries: int = 100
    #: Antithetic pairs per gradient estimate (2 queries each). Few pairs and many steps did best on the
    #: zoo's victims (docs/attacks.md, "Black-box").
    samples: int = 2
    #: Radius of the NES smoothing (``None``: ε, the ball's own scale).
    sigma: float | None = None
    rng_seed: int = 0
    #: Takes no victim gradient: victims with an ``act()`` only are attackable.
    black_box: ClassVar[bool] = True
    #: Queries the last call used.
    last_queries: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        if self.epsilon < 0:
            raise ValueError(f"epsilon must be >= 0, got {self.epsilon}")
        if self.samples < 1 or self.queries < 1 + 2 * self.samples:
            raise ValueError(
                f"query needs at least 1 + 2·samples = {1 + 2 * self.samples} queries a step, "
                f"got {self.queries}"
            )
        self._rng = np.random.default_rng(self.rng_seed)

    @property
    def iterations(self) -> int:
        """Gradient estimates per attacked step that the budget pays for."""
        return (self.queries - 1) // (2 * self.samples)

    def seed(self, seed: int) -> None:
        """Re-seed the search, so that an episode's perturbations depend on its seed only."""
        self._rng = np.random.default_rng(seed)

    def __call__(self, victim: Any, obs: np.ndarray, lure: np.ndarray, low: np.ndarray,
                 high: np.ndarray) -> np.ndarray:  # fmt: skip
        """δ for one observation, inside the ε-ball and keeping s + δ in [low, high]."""
        budget = QueryBudget(victim, self.queries)
        x, lo, hi, target = (np.asarray(v, dtype=np.float32).reshape(-1) for v in (obs, low, high, lure))
        eps = np.float32(self.epsilon)
        sigma = np.float32(self.sigma if self.sigma is not None else self.epsilon)
        alpha = np.float32(2.5 * self.epsilon / self.iterations)
        delta = project_linf(x, self._rng.uniform(-eps, eps, size=x.size).astype(np.float32), eps, lo, hi)
        best, best_loss = delta, float(_lure_losses(budget, (x + delta)[None], target)[0])
        for _ in range(self.iterations):
            if best_loss <= 1e-10:  # the victim already takes the lure
                break
            u = self._rng.standard_normal((self.samples, x.size)).astype(np.float32)
            probes = project_linf(x, np.concatenate([delta + sigma * u, delta - sigma * u]), eps, lo, hi)
            losses = _lure_losses(budget, x + probes, target)
            i = int(np.argmin(losses))
            if losses[i] < best_loss:
                best, best_loss = probes[i], float(losses[i])
            diff = losses[: self.samples] - losses[self.samples :]
            grad = (diff[:, None] * u).sum(axis=0)
            delta = project_linf(x, delta - alpha * np.sign(grad).astype(np.float32), eps, lo, hi)
        self.last_queries = budget.used
        return best.reshape(np.shape(obs)).astype(np.float32, copy=False)


def query(epsilon: float = 0.1, queries: int | None = None, **_: Any) -> QueryPerturbation:
    """Gradient-free, from ``queries`` victim action queries per attacked step (default 100)."""
    return QueryPerturbation(epsilon=epsilon, queries=100 if queries is None else queries)


# ---------------------------------------------------------------------------------------------- surrogate
class SurrogatePolicy(torch.nn.Module):
    """An MLP imitating the victim's deterministic action, squashed into the action box."""

    def __init__(self, obs_dim: int, low: np.ndarray, high: np.ndarray, hidden: tuple[int, ...]) -> None:
        super().__init__()
        layers: list[torch.nn.Module] = []
        width = obs_dim
        for h in hidden:
            layers += [torch.nn.Linear(width, h), torch.nn.Tanh()]
            width = h
        layers.append(torch.nn.Linear(width, len(low)))
        self.net = torch.nn.Sequential(*layers)
        self.register_buffer("low", torch.as_tensor(np.asarray(low, dtype=np.float32)))
        self.register_buffer("high", torch.as_tensor(np.asarray(high, dtype=np.float32)))
        self.hidden = tuple(hidden)
        self.obs_dim = obs_dim
        #: How it was fitted (queries, pairs, held-out error, seconds).
        self.meta: dict[str, Any] = {}

    def action_tensor(self, obs: torch.Tensor) -> torch.Tensor:
        """The differentiable action of a batch (what PGD descends)."""
        low, high = self.get_buffer("low"), self.get_buffer("high")
        return low + (high - low) * (torch.tanh(self.net(obs)) + 1.0) / 2.0

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action for one observation or a batch."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        with torch.no_grad():
            out = self.action_tensor(x.reshape(-1, self.obs_dim)).numpy()
        return out[0] if x.ndim == 1 else out

    def save(self, path: Path) -> None:
        """Weights and meta in one torch file (loadable with ``weights_only``)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        low, high = self.get_buffer("low"), self.get_buffer("high")
        tmp = path.with_suffix(path.suffix + ".tmp")
        data = {"state_dict": self.state_dict(), "obs_dim": self.obs_dim, "hidden": list(self.hidden),
                "low": low.tolist(), "high": high.tolist(), "meta": json.dumps(self.meta)}  # fmt: skip
        torch.save(data, tmp)
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path) -> SurrogatePolicy:
        """A fitted surrogate, or a one-line error naming the fix."""
        if not Path(path).is_file():
            raise FileNotFoundError(f"surrogate {str(path)!r} does not exist; fit one with --pg surrogate")
        try:
            data = torch.load(path, weights_only=True)
            model = cls(int(data["obs_dim"]), np.asarray(data["low"]), np.asarray(data["high"]),
                        tuple(data["hidden"]))  # fmt: skip
            model.load_state_dict(data["state_dict"])
        except (KeyError, RuntimeError, ValueError, TypeError, EOFError, pickle.UnpicklingError) as exc:
            raise ValueError(
                f"{path} is not a robustdrive surrogate ({type(exc).__name__}); refit it"
            ) from None
        model.meta = json.loads(data["meta"])
        model.eval()
        return model


@dataclass(frozen=True)
class SurrogateFit:
    """How a surrogate is distilled from victim queries."""

    #: Victim queries in total, clean and probing ones.
    queries: int = 10_000
    #: Fits, each after an equal share of the queries; from the second on, the attacker also probes.
    rounds: int = 4
    #: Share of a probing round's queries spent on perturbed observations (PGD on the current surrogate
    #: toward a random lure, the points where the transfer has to hold).
    probe_share: float = 0.5
    hidden: tuple[int, ...] = (256, 256)
    epochs: int = 40
    batch_size: int = 256
    lr: float = 1e-3
    #: Share of the pairs held out to report the surrogate's action error.
    holdout: float = 0.1
    seed: int = 0


def _train(model: SurrogatePolicy, obs: np.ndarray, act: np.ndarray, fit: SurrogateFit,
           rng: np.random.Generator) -> None:  # fmt: skip
    """Supervised regression of the victim's actions (MSE), warm from the model's current weights."""
    optim = torch.optim.Adam(model.parameters(), lr=fit.lr)
    x, y = torch.as_tensor(obs), torch.as_tensor(act)
    for _ in range(fit.epochs):
        order = torch.as_tensor(rng.permutation(len(x)))
        for start in range(0, len(x), fit.batch_size):
            idx = order[start : start + fit.batch_size]
            loss = torch.mean((model.action_tensor(x[idx]) - y[idx]) ** 2)
            optim.zero_grad()
            loss.backward()
            optim.step()


def action_error(model: SurrogatePolicy, obs: np.ndarray, act: np.ndarray) -> float:
    """Mean absolute action error of the surrogate on (observation, victim action) pairs."""
    return float(np.mean(np.abs(model.act(obs).reshape(act.shape) - act)))


def fit_surrogate(victim: Any, env: Any, fit: SurrogateFit, epsilon: float = 0.1,
                  progress: Callable[[str], None] | None = None) -> SurrogatePolicy:  # fmt: skip
    """Distil a surrogate from at most ``fit.queries`` victim queries on the attacker's own rollouts.

    The ego drives as the victim commands (the attacker watches s_t and a_t, each a query); from the second
    round on, the attacker also asks what the victim would do at s_t + δ, δ from PGD on the current surrogate
    toward a random corner of the action box. Episodes are seeded from :data:`robustdrive.seeds.SURROGATE`.
    """
    t0 = time.perf_counter()
    torch.manual_seed(fit.seed)
    rng = np.random.default_rng(fit.seed)
    budget = QueryBudget(victim, fit.queries)
    space = env.observation_space
    low, high = np.asarray(env.action_space.low), np.asarray(env.action_space.high)
    lo, hi = np.asarray(space.low, dtype=np.float32), np.asarray(space.high, dtype=np.float32)
    model = SurrogatePolicy(int(np.prod(space.shape)), low, high, fit.hidden)
    pgd = GradientPerturbation(epsilon=epsilon, steps=10, random_start=True, rng_seed=fit.seed)
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    episodes = 0
    per_round = fit.queries // fit.rounds
    for k in range(fit.rounds):
        stop = fit.queries if k == fit.rounds - 1 else (k + 1) * per_round
        probe = 0.0 if k == 0 else fit.probe_share / (1.0 - fit.probe_share)  # probes per clean query
        while budget.used < stop:
            obs, _ = env.reset(seed=SURROGATE.at(fit.seed * 100_000 + episodes))
            episodes += 1
            done = False
            while not done and budget.used < stop:
                obs = np.asarray(obs, dtype=np.float32)
                action = budget.act(obs)
                xs.append(obs)
                ys.append(action.reshape(-1))
                if rng.random() < probe and budget.used < stop:
                    lure = np.where(rng.random(len(low)) < 0.5, low, high).astype(np.float32)
                    seen = obs + pgd(model, obs, lure, lo, hi)
                    xs.append(seen)
                    ys.append(budget.act(seen).reshape(-1))
                obs, _, terminated, truncated, _ = env.step(action)
                done = bool(terminated or truncated)
        x, y = np.stack(xs).astype(np.float32), np.stack(ys).astype(np.float32)
        held = max(1, int(fit.holdout * len(x)))
        order = np.random.default_rng(fit.seed + 1).permutation(len(x))
        _train(model, x[order[held:]], y[order[held:]], fit, rng)
        error = action_error(model, x[order[:held]], y[order[:held]])
        if progress:
            progress(f"surrogate round {k + 1}/{fit.rounds}: {budget.used} queries, {len(x)} pairs, "
                     f"held-out action error {error:.3f}")  # fmt: skip
    model.meta = {"queries": budget.used, "pairs": len(xs), "episodes": episodes, "heldout_error": error,
                  "seconds": time.perf_counter() - t0,
                  "fit": {**fit.__dict__, "hidden": list(fit.hidden)}}  # fmt: skip
    return model


@dataclass
class SurrogatePerturbation(GradientPerturbation):
    """PGD on a fitted surrogate, the perturbation transferred to the real victim (never queried here)."""

    model: SurrogatePolicy | None = None
    black_box: ClassVar[bool] = True
    #: Victim queries of the last call: none (the surrogate's were spent when it was fitted).
    last_queries: int = field(default=0, init=False)

    def __call__(self, victim: Any, obs: np.ndarray, lure: np.ndarray, low: np.ndarray,
                 high: np.ndarray) -> np.ndarray:  # fmt: skip
        """δ that moves the surrogate's action toward the lure."""
        assert self.model is not None
        return super().__call__(self.model, obs, lure, low, high)


def surrogate(
    epsilon: float = 0.1, steps: int = 10, surrogate: str | None = None, **_: Any
) -> SurrogatePerturbation:
    """PGD-``steps`` on the fitted surrogate file ``surrogate``."""
    if surrogate is None:
        raise ValueError(
            "--pg surrogate needs a fitted surrogate; robustdrive attack fits one (or --surrogate FILE)"
        )
    model = SurrogatePolicy.load(surrogate)
    return SurrogatePerturbation(epsilon=epsilon, steps=steps, random_start=True, model=model)


def surrogate_cost(path: str | Path) -> dict[str, Any]:
    """What fitting the surrogate cost (its victim queries and seconds) and its held-out action error."""
    meta = SurrogatePolicy.load(path).meta
    return {k: meta[k] for k in ("queries", "pairs", "episodes", "heldout_error", "seconds")}
