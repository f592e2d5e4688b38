"""Observation-anomaly detectors: fitted on clean rollouts of a victim, they score every step it drives.

A detector watches what the car's software sees: the observation the victim acted on (s_t + δ_t) and the
action the victim commanded. It never sees δ, the clean s_t or the attack flags. Step t's score uses
the observations and commands up to t, so an alarm at t can stop the car before it acts on o_t.

- ``dynamics``: an ensemble of small MLP forward models predicts o_t − o_{t−1} from (o_{t−1}, a_{t−1}); the
  score is the mean squared residual of the ensemble mean, each dimension in units of its clean residual
  RMS. A perturbed o_t breaks the prediction, and so does a forced action (the car did not do what the
  victim commanded).
- ``mahalanobis``: a Gaussian per context (MDX-style): the first step (o_0 alone: the ego always starts
  at rest at the same place) and driving ([o_t, o_t − o_{t−1}]); the score is the squared Mahalanobis
  distance divided by the dimension. Its acceptance region is an ellipsoid in δ, which the
  detector-aware generator (:mod:`defenses.stealth`) projects onto.
- ``physics``: checks that need no learning, each in physical units beyond a numerical tolerance: the
  ego's speed change must be its commanded acceleration (β per second, clipped to [0, v_max]); its heading
  can only turn as far as its travelled distance allows (minimum radius); a sector's bearing must lie in
  its own wedge and an empty sector must read exactly [1, 0, 0, 0]; and the nearest vehicle's distance
  cannot change faster than the ego and the fastest car together can drive.

Every detector is saved as one ``.npz`` of plain arrays plus a JSON header (loaded with
``allow_pickle=False``): a fitted detector file cannot run code.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from robustdrive import registry
from robustdrive.envs.observation import SECTORS, SENSOR_RANGE
from robustdrive.evaluation.detection import calibrate
from robustdrive.evaluation.rollout import EpisodeRecord


@dataclass(frozen=True)
class Stream:
    """One episode as the defender sees it: per step the observation acted on and the commanded action."""

    obs: np.ndarray
    actions: np.ndarray
    #: Ground truth for the measures (the detectors never read it).
    attacked: np.ndarray

    @classmethod
    def of(cls, record: EpisodeRecord) -> Stream:
        """From an attacked-rollout record (one that stores the observations: robustdrive ≥ detectors)."""
        if not record.trace or record.trace[0].observation is None:
            raise ValueError(
                f"episode {record.seed} has no observations in its trace; its run folder was written before "
                "detectors existed: rerun it into a new folder (robustdrive detect does)"
            )
        obs = np.asarray([t.observation for t in record.trace], dtype=np.float64)
        actions = np.asarray([t.commanded_action for t in record.trace], dtype=np.float64)
        attacked = np.asarray([t.attacked for t in record.trace], dtype=bool)
        return cls(obs, actions, attacked)


@dataclass(frozen=True)
class EnvFacts:
    """The physical constants of the driving env that the physics checks and the fit need."""

    #: Ego v_max (m/s): the speed normalisation and clip.
    v_max: float
    #: β (m/s²): acceleration of action 1.
    beta: float
    #: Seconds per decision.
    decision_period: float
    #: The fastest background car (m/s).
    other_max_speed: float

    @classmethod
    def of(cls, env: Any) -> EnvFacts:
        """Read from a LeftTurnEnv (or a wrapper around one)."""
        base = env.unwrapped
        scenario = base.scenario
        others = max((t.max_speed for t in scenario.background_types), default=scenario.ego_max_speed)
        return cls(float(base.v_max), float(base.beta), float(base.config.decision_period), float(others))


class Detector:
    """Base class: fit on clean streams, score each step, calibrate thresholds, save as arrays."""

    name: ClassVar[str] = ""

    def __init__(self, facts: EnvFacts) -> None:
        self.facts = facts
        #: Calibrated thresholds by key (``step@0.01``, ``step@0.05``, ``episode@0.05``).
        self.thresholds: dict[str, float] = {}
        #: How the detector was fitted (episodes, seeds), for the run's JSON.
        self.provenance: dict[str, Any] = {}

    def fit(self, streams: Sequence[Stream], seed: int = 0) -> None:
        """Learn from clean streams (nothing to learn by default)."""

    def score(self, stream: Stream) -> np.ndarray:
        """One anomaly score per step of ``stream`` (higher: more suspicious)."""
        raise NotImplementedError

    def calibrate(self, streams: Sequence[Stream]) -> None:
        """Thresholds from held-out clean streams (:func:`robustdrive.evaluation.detection.calibrate`)."""
        self.thresholds = calibrate([self.score(s) for s in streams])

    # ------------------------------------------------------------------ persistence
    def arrays(self) -> dict[str, np.ndarray]:
        """The fitted parameters as named arrays."""
        return {}

    def load_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Restore what :meth:`arrays` returned."""

    def save(self, path: Path) -> None:
        """One ``.npz``: the arrays and a JSON header (name, env facts, thresholds, provenance)."""
        header = {"name": self.name, "facts": asdict(self.facts), "thresholds": self.thresholds,
                  "provenance": self.provenance}  # fmt: skip
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as fh:  # a file object: savez adds no ".npz" to the temporary name
            arrays: dict[str, Any] = {"__header__": np.asarray(json.dumps(header)), **self.arrays()}
            np.savez(fh, **arrays)
        os.replace(tmp, path)


def load_detector(path: str | Path) -> Detector:
    """A fitted detector from its ``.npz`` (no pickle: a detector file cannot run code)."""
    with np.load(path, allow_pickle=False) as data:
        header = json.loads(str(data["__header__"]))
        arrays = {k: data[k] for k in data.files if k != "__header__"}
    cls = registry.load(registry.DETECTORS, header["name"])
    detector: Detector = cls(EnvFacts(**header["facts"]))
    detector.load_arrays(arrays)
    detector.thresholds = {k: float(v) for k, v in header["thresholds"].items()}
    detector.provenance = header.get("provenance", {})
    return detector


def make_detector(name: str, facts: EnvFacts) -> Detector:
    """A fresh detector of the registered ``name``."""
    detector: Detector = registry.load(registry.DETECTORS, name)(facts)
    return detector


def transitions(streams: Sequence[Stream]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(o_{t−1}, a_{t−1}, o_t) for every step t ≥ 1 of every stream, stacked."""
    prev = [s.obs[:-1] for s in streams if len(s.obs) > 1]
    act = [s.actions[:-1] for s in streams if len(s.obs) > 1]
    cur = [s.obs[1:] for s in streams if len(s.obs) > 1]
    if not prev:
        raise ValueError("fitting needs episodes of at least two steps")
    return np.concatenate(prev), np.concatenate(act), np.concatenate(cur)


# ---------------------------------------------------------------------------------------------- dynamics
class Dynamics(Detector):
    """Ensemble of MLP forward models; score = normalised residual of the ensemble-mean prediction."""

    name = "dynamics"
    #: Ensemble members, hidden width, Adam steps and minibatch of each member's fit.
    members = 5
    hidden = 64
    train_steps = 1500
    batch = 256

    def __init__(self, facts: EnvFacts) -> None:
        super().__init__(facts)
        self._p: dict[str, np.ndarray] = {}

    def fit(self, streams: Sequence[Stream], seed: int = 0) -> None:
        """Each member on its own bootstrap resample of the clean transitions (Adam, MSE on Δo)."""
        import torch

        prev, act, cur = transitions(streams)
        x = np.concatenate([prev, act], axis=1)
        y = cur - prev
        x_mean, x_std = x.mean(0), np.maximum(x.std(0), 1e-3)
        y_std = np.maximum(y.std(0), 1e-3)
        xs = torch.as_tensor((x - x_mean) / x_std, dtype=torch.float32)
        ys = torch.as_tensor(y / y_std, dtype=torch.float32)
        rng = np.random.default_rng(seed)
        layers: list[list[np.ndarray]] = [[] for _ in range(6)]
        for k in range(self.members):
            with torch.random.fork_rng():
                torch.manual_seed(seed * 1000 + k)
                net = torch.nn.Sequential(
                    torch.nn.Linear(x.shape[1], self.hidden), torch.nn.ReLU(),
                    torch.nn.Linear(self.hidden, self.hidden), torch.nn.ReLU(),
                    torch.nn.Linear(self.hidden, y.shape[1]),
                )  # fmt: skip
                opt = torch.optim.Adam(net.parameters(), lr=1e-3)
                sample = rng.integers(0, len(xs), len(xs))
                for _ in range(self.train_steps):
                    idx = torch.as_tensor(sample[rng.integers(0, len(sample), self.batch)])
                    loss = ((net(xs[idx]) - ys[idx]) ** 2).mean()
                    opt.zero_grad()
                    loss.backward()
                    opt.step()
            for i, layer in enumerate(m for m in net if isinstance(m, torch.nn.Linear)):
                layers[2 * i].append(layer.weight.detach().numpy().T.astype(np.float64))
                layers[2 * i + 1].append(layer.bias.detach().numpy().astype(np.float64))
        self._p = {"x_mean": x_mean, "x_std": x_std, "y_std": y_std}
        for i, name in enumerate(("w1", "b1", "w2", "b2", "w3", "b3")):
            self._p[name] = np.stack(layers[i])
        residual = (cur - prev) - self.predict(prev, act)
        self._p["res_rms"] = np.maximum(np.sqrt((residual**2).mean(0)), 1e-3)

    def predict(self, prev: np.ndarray, act: np.ndarray) -> np.ndarray:
        """The ensemble-mean predicted o_t − o_{t−1} for rows of (o_{t−1}, a_{t−1})."""
        p = self._p
        x = (np.concatenate([prev, act], axis=1) - p["x_mean"]) / p["x_std"]
        h = np.maximum(np.einsum("ni,kih->knh", x, p["w1"]) + p["b1"][:, None], 0.0)
        h = np.maximum(np.einsum("kni,kih->knh", h, p["w2"]) + p["b2"][:, None], 0.0)
        out = np.einsum("kni,kih->knh", h, p["w3"]) + p["b3"][:, None]
        return np.asarray(out.mean(0) * p["y_std"])

    def score(self, stream: Stream) -> np.ndarray:
        """0 at the first step (nothing to predict it from), then the mean squared normalised residual."""
        out = np.zeros(len(stream.obs))
        if len(stream.obs) > 1:
            prev, cur = stream.obs[:-1], stream.obs[1:]
            residual = ((cur - prev) - self.predict(prev, stream.actions[:-1])) / self._p["res_rms"]
            out[1:] = (residual**2).mean(1)
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """Normalisers, the members' weights and the residual scale."""
        return dict(self._p)

    def load_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Restore the weights."""
        self._p = dict(arrays)


# ---------------------------------------------------------------------------------------------- mahalanobis
#: Ridge added to each context's covariance (observation units², i.e. a floor of 0.01 on every std).
RIDGE = 1e-4


@dataclass(frozen=True)
class Ellipsoid:
    """Acceptance region of one step in δ: ‖A δ + b‖₂² ≤ r², r² = τ · dim (τ: a threshold of the score)."""

    a: np.ndarray
    b: np.ndarray
    dim: int


class Mahalanobis(Detector):
    """Squared Mahalanobis distance / dim of o_0 (start context) and of [o_t, o_t − o_{t−1}] (driving)."""

    name = "mahalanobis"
    contexts = ("start", "drive")

    def __init__(self, facts: EnvFacts) -> None:
        super().__init__(facts)
        self._p: dict[str, np.ndarray] = {}

    def fit(self, streams: Sequence[Stream], seed: int = 0) -> None:
        """Mean and ridge-regularised covariance of each context; the precision kept as a Cholesky factor."""
        start = np.stack([s.obs[0] for s in streams])
        prev, _, cur = transitions(streams)
        for name, z in (("start", start), ("drive", np.concatenate([cur, cur - prev], axis=1))):
            cov = np.cov(z, rowvar=False) + RIDGE * np.eye(z.shape[1])
            # precision P = C^T C with C upper triangular, so (z − μ)^T P (z − μ) = ‖C (z − μ)‖².
            self._p[f"{name}_mean"] = z.mean(0)
            self._p[f"{name}_chol"] = np.linalg.cholesky(np.linalg.inv(cov)).T

    def _features(self, obs: np.ndarray, prev: np.ndarray | None) -> tuple[str, np.ndarray]:
        if prev is None:
            return "start", obs
        return "drive", np.concatenate([obs, obs - prev], axis=-1)

    def score(self, stream: Stream) -> np.ndarray:
        """Step 0 in the start context, every later step in the driving one."""
        out = np.empty(len(stream.obs))
        ctx, z = self._features(stream.obs[0], None)
        out[0] = self._distance(ctx, z[None])[0]
        if len(stream.obs) > 1:
            ctx, z = self._features(stream.obs[1:], stream.obs[:-1])
            out[1:] = self._distance(ctx, z)
        return out

    def _distance(self, ctx: str, z: np.ndarray) -> np.ndarray:
        v = (z - self._p[f"{ctx}_mean"]) @ self._p[f"{ctx}_chol"].T
        return np.asarray((v**2).sum(1) / z.shape[1])

    def ellipsoid(self, obs: np.ndarray, prev: np.ndarray | None) -> Ellipsoid:
        """The step's acceptance region as an affine map of δ (o_t = obs + δ; ``prev``: o_{t−1} or None)."""
        ctx, z = self._features(np.asarray(obs, dtype=np.float64), prev)
        chol = self._p[f"{ctx}_chol"]
        d = len(obs)
        # z(δ) = z(0) + M δ with M = I (start) or [I; I] (driving: δ enters o_t and o_t − o_{t−1}).
        m = np.eye(d) if ctx == "start" else np.vstack([np.eye(d), np.eye(d)])
        return Ellipsoid(a=chol @ m, b=chol @ (z - self._p[f"{ctx}_mean"]), dim=len(z))

    def arrays(self) -> dict[str, np.ndarray]:
        """Means and precision factors of both contexts."""
        return dict(self._p)

    def load_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Restore them."""
        self._p = dict(arrays)


# ---------------------------------------------------------------------------------------------- physics
#: Observation layout of the paper's 26 features (every LeftTurn observation starts with them).
SPEED, HEADING = 0, 1
#: Per sector, the bearing wedge (degrees, positive = left) its vehicle must lie in.
WEDGES = {
    "front": (-30.0, 30.0), "left_front": (30.0, 90.0), "left_rear": (90.0, 150.0),
    "right_front": (-90.0, -30.0), "right_rear": (-150.0, -90.0), "rear": (150.0, 180.0),
}  # fmt: skip


class Physics(Detector):
    """No learning: the largest violation of four physical checks, each in units of :attr:`units`."""

    name = "physics"
    #: Smallest turning radius of the ego (m): bounds how far its heading can turn per metre driven.
    min_radius = 4.0
    #: Tolerances (float32 rounding, SUMO's reference points) and the unit each excess is divided by.
    tolerances: ClassVar[dict[str, float]] = {"speed": 0.05, "heading": 1.0, "sector": 0.5, "distance": 2.0}
    units: ClassVar[dict[str, float]] = {"speed": 1.0, "heading": 10.0, "sector": 10.0, "distance": 10.0}

    def violations(self, stream: Stream) -> dict[str, np.ndarray]:
        """Per check, the excess over its tolerance at each step (m/s, degrees, degrees, metres)."""
        f = self.facts
        o = stream.obs
        n = len(o)
        out = {key: np.zeros(n) for key in self.tolerances}
        out["sector"] = self._sector_errors(o)
        if n > 1:
            v0, v1 = o[:-1, SPEED] * f.v_max, o[1:, SPEED] * f.v_max
            accel = np.clip(stream.actions[:-1, 0], -1.0, 1.0) * f.beta * f.decision_period
            out["speed"][1:] = np.abs(v1 - np.clip(v0 + accel, 0.0, f.v_max))
            turned = np.abs((o[1:, HEADING] - o[:-1, HEADING] + 0.5) % 1.0 - 0.5) * 360.0
            travelled = 0.5 * (v0 + v1) * f.decision_period
            out["heading"][1:] = turned - np.degrees(travelled / self.min_radius)
            nearest = o[:, [2 + 4 * k for k in range(len(SECTORS))]].min(1) * SENSOR_RANGE
            reach = (0.5 * (v0 + v1) + f.other_max_speed) * f.decision_period
            out["distance"][1:] = np.abs(np.diff(nearest)) - reach
        return {k: np.maximum(v - self.tolerances[k], 0.0) for k, v in out.items()}

    @staticmethod
    def _sector_errors(o: np.ndarray) -> np.ndarray:
        """Degrees by which a sector's bearing leaves its wedge, or an empty sector's entries are not 0."""
        err = np.zeros(len(o))
        for k, sector in enumerate(SECTORS):
            dist, bearing, speed, heading = (o[:, 2 + 4 * k + j] for j in range(4))
            lo, hi = WEDGES[sector]
            deg = np.abs(bearing) * 180.0 if sector == "rear" else bearing * 180.0
            outside = np.maximum(lo - deg, 0.0) + np.maximum(deg - hi, 0.0)
            empty = dist >= 1.0
            filled = np.max(np.abs(np.stack([bearing, speed, heading])), axis=0) * 180.0
            err = np.maximum(err, np.where(empty, filled, outside))
        return err

    def score(self, stream: Stream) -> np.ndarray:
        """max over checks of excess / unit (0: everything physically possible)."""
        v = self.violations(stream)
        return np.max(np.stack([v[k] / self.units[k] for k in v]), axis=0)

    def admissible_box(self, obs: np.ndarray, prev: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Bounds on δ under which o_t = obs + δ passes every check that the clean obs passes.

        What an attacker who knows these checks may change: nothing of the ego's own speed and heading
        (they must follow from the last step and command), nothing of an empty sector, a bearing only
        inside its wedge, a distance only while the sector stays occupied and the nearest vehicle stays
        within reach of where it was one step earlier. Every bound is a box, so it is convex.
        """
        o = np.asarray(obs, dtype=np.float64)
        low, high = np.full(o.shape, -np.inf), np.full(o.shape, np.inf)
        low[[SPEED, HEADING]] = high[[SPEED, HEADING]] = 0.0
        dist_idx = [2 + 4 * k for k in range(len(SECTORS))]
        for k, sector in enumerate(SECTORS):
            d, b = dist_idx[k], dist_idx[k] + 1
            if o[d] >= 1.0:
                low[d : d + 4] = high[d : d + 4] = 0.0
                continue
            high[d] = 1.0 - 1e-4 - o[d]
            lo, hi = WEDGES[sector]
            if sector == "rear":  # |bearing| ≥ 150°: stay on the side it is on
                lo, hi = (lo, hi) if o[b] >= 0 else (-hi, -lo)
            low[b], high[b] = lo / 180.0 - o[b], hi / 180.0 - o[b]
        if prev is not None:
            f = self.facts
            p = np.asarray(prev, dtype=np.float64)
            reach = (0.5 * (p[SPEED] + o[SPEED]) * f.v_max + f.other_max_speed) * f.decision_period
            before = p[dist_idx].min() * SENSOR_RANGE
            low[dist_idx] = np.maximum(low[dist_idx], (before - reach) / SENSOR_RANGE - o[dist_idx])
            nearest = dist_idx[int(np.argmin(o[dist_idx]))]
            high[nearest] = min(high[nearest], (before + reach) / SENSOR_RANGE - o[nearest])
        stuck = low > high  # the clean step already fails a check: leave that entry alone
        low[stuck] = high[stuck] = 0.0
        return low, high


__all__ = ["Detector", "Dynamics", "EnvFacts", "Mahalanobis", "Physics", "Stream", "load_detector"]
