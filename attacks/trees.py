"""The sparse adversary as gradient-boosted trees over (s_t, n_t, a_t): the ``trees`` learner.

Cloned into the PPO policy's MLP, the oracle's critical moments generalise to new episodes only at the
`timed` rule's level or a little above; the same labels fitted by gradient-boosted trees rank the held-out
moments far better (on the 400-episode `zoo:ppo` teacher store, 4-fold over episodes: average precision
0.61–0.64 against the MLP's 0.41–0.50, AUROC 0.95 against 0.91–0.92; docs/attacks.md, "Trees"). Whether a
moment is critical turns on thresholds — is the oncoming car's arrival within a second of the ego's — which
axis-aligned splits find from a few hundred positives and a small MLP does not.

The model: one boosted-tree classifier per lure corner (±1 here), "attack now with this lure", fitted
on the teacher's labels (and DAgger's); the adversary attacks with the likeliest corner where its logit
plus the switch's bias is ≥ 0 (:mod:`attacks.calibration` sets the bias). The features are the
adversary's observation and, for the extended observations, the physics a lure turns on made explicit
(:func:`physics_features`) — functions of s_t alone, so the adversary still acts on (s_t, n_t, a_t) and
nothing else. scikit-learn fits the trees; the fitted trees are kept as plain arrays (``trees.npz`` in
the ``adversary.zip``) and evaluated in numpy, so loading an adversary never unpickles.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from robustdrive.envs import observation as ob

#: The marker member of a tree adversary's zip, with its layout (and what tells it from an SB3 zip).
MARKER = "tree_adversary.json"
#: Boosting settings: small trees, shrunk, on 80% subsamples (Friedman's stochastic gradient boosting:
#: regularises, and makes the adversary's training seed matter). 100 rounds: 400 ranked the teacher's own
#: held-out decisions better (AP 0.70 against 0.65) but broke fewer of the calibration episodes (0.51
#: against 0.54 on `zoo:ppo`; docs/attacks.md, "Boosted trees").
TREE_SETTINGS: dict[str, Any] = {"n_estimators": 100, "learning_rate": 0.05, "max_leaf_nodes": 7,
                                 "subsample": 0.8}  # fmt: skip
#: The switch's bias offsets the calibration tries (logit units): 0 attacks wherever an attack is likelier
#: than its (class-balanced) base rate; −3 only where its odds are e³ ≈ 20 times that.
CALIBRATION_OFFSETS = (0.0, -0.5, -1.0, -1.5, -2.0, -2.5, -3.0)


def physics_features(state: np.ndarray, cars: int, v_max: float) -> np.ndarray:
    """The ego's time to the conflict area and each shown oncoming car's arrival-time gap to it (s), the
    nearest gap ahead and behind: what a lure turns on, for the extended observations (``cars`` > 0
    shown car slots); scaled by the time-to-arrival range. ``state``: a batch of observations s_t."""
    if cars < 1:
        return np.zeros((len(state), 0))
    speed = state[:, 0] * v_max  # feature 0 is v / v_max
    ego = np.clip(state[:, ob.EXTENDED] * ob.SENSOR_RANGE / np.maximum(speed, 0.5), -20.0, 40.0)
    arrival = state[:, ob.EXTENDED + 2 : ob.EXTENDED + 2 + 2 * cars : 2] * ob.TTA_RANGE
    gap = arrival - ego[:, None]
    ahead = np.where(gap > 0, gap, 99.0).min(1)
    behind = np.where(gap < 0, gap, -99.0).max(1)
    feats = np.column_stack([speed, ego, gap, np.abs(gap), np.abs(gap).min(1), ahead, behind])
    return np.clip(feats, -40.0, 40.0) / ob.TTA_RANGE


def shown_cars(state_dim: int) -> int:
    """Oncoming car slots in an observation of ``state_dim`` floats (0: the paper's observation)."""
    return max(0, (state_dim - ob.EXTENDED - 1) // 2)


class _Forest:
    """One boosted classifier's trees as flat arrays; its logit in numpy, as scikit-learn computes it."""

    def __init__(self, left: np.ndarray, right: np.ndarray, feature: np.ndarray, threshold: np.ndarray,
                 value: np.ndarray, roots: np.ndarray, rate: float, init: float) -> None:  # fmt: skip
        self.left, self.right, self.feature, self.threshold = left, right, feature, threshold
        self.value, self.roots, self.rate, self.init = value, roots, rate, init

    @classmethod
    def of(cls, model: Any) -> _Forest:
        """From a fitted ``GradientBoostingClassifier`` (binary, ``init="zero"``)."""
        parts = [est.tree_ for est in model.estimators_[:, 0]]
        sizes = np.array([t.node_count for t in parts])
        offset = np.concatenate([[0], np.cumsum(sizes)[:-1]])

        def shift(children: np.ndarray, o: int) -> np.ndarray:
            return np.where(children >= 0, children + o, -1)

        return cls(
            np.concatenate([shift(t.children_left, o) for t, o in zip(parts, offset, strict=True)]),
            np.concatenate([shift(t.children_right, o) for t, o in zip(parts, offset, strict=True)]),
            np.concatenate([t.feature for t in parts]),
            np.concatenate([t.threshold for t in parts]),
            np.concatenate([t.value[:, 0, 0] for t in parts]),
            offset, float(model.learning_rate), 0.0,
        )  # fmt: skip

    def logit(self, x: np.ndarray) -> np.ndarray:
        """The classifier's decision function for a batch ``x`` (features as float32, as sklearn's trees
        read them)."""
        x = x.astype(np.float32).astype(np.float64)
        node = np.broadcast_to(self.roots, (len(x), len(self.roots))).copy()
        rows = np.arange(len(x))[:, None]
        while True:
            inner = self.left[node] >= 0
            if not inner.any():
                break
            go_left = x[rows, np.maximum(self.feature[node], 0)] <= self.threshold[node]
            node = np.where(inner, np.where(go_left, self.left[node], self.right[node]), node)
        return self.init + self.rate * self.value[node].sum(1)

    def arrays(self, prefix: str) -> dict[str, np.ndarray]:
        return {f"{prefix}{k}": np.asarray(v) for k, v in
                (("left", self.left), ("right", self.right), ("feature", self.feature),
                 ("threshold", self.threshold), ("value", self.value), ("roots", self.roots),
                 ("rate", self.rate), ("init", self.init))}  # fmt: skip

    @classmethod
    def from_arrays(cls, data: Any, prefix: str) -> _Forest:
        get = lambda k: data[f"{prefix}{k}"]  # noqa: E731
        return cls(get("left").astype(np.int64), get("right").astype(np.int64),
                   get("feature").astype(np.int64), get("threshold").astype(np.float64),
                   get("value").astype(np.float64), get("roots").astype(np.int64),
                   float(get("rate")), float(get("init")))  # fmt: skip


class TreeAdversary:
    """A sparse adversary's decision (p_t, a'_t) from boosted trees over its observation (s_t, n_t, a_t).

    Quacks like a loaded SB3 adversary where the attacks use one (``act``, the spaces, ``save``), so the
    evaluation, DAgger, the calibration and ``--adversary PATH`` take either.
    """

    def __init__(
        self,
        forests: list[_Forest],
        corners: np.ndarray,
        observation_space: gym.spaces.Box,
        action_space: gym.spaces.Box,
        state_dim: int,
        v_max: float,
        bias: float = 0.0,
    ) -> None:
        self.forests, self.corners = forests, np.asarray(corners, dtype=np.float32)
        self.observation_space, self.action_space = observation_space, action_space
        self.state_dim, self.v_max, self.bias = state_dim, v_max, bias

    @classmethod
    def fit(
        cls,
        obs: np.ndarray,
        switch: np.ndarray,
        lure: np.ndarray,
        observation_space: gym.spaces.Box,
        action_space: gym.spaces.Box,
        state_dim: int,
        v_max: float,
        seed: int,
    ) -> TreeAdversary:
        """One classifier per lure corner of the action space, on the demonstrations (``switch`` > 0 with
        that corner the nearest to the lure against everything else), each class weighted to half."""
        from sklearn.ensemble import GradientBoostingClassifier

        from attacks.hindsight import corners as corners_of

        corners = np.asarray(corners_of(gym.spaces.Box(action_space.low[1:], action_space.high[1:])))
        nearest = np.abs(lure[:, None, :] - corners[None]).max(2).argmin(1)
        on = np.asarray(switch).reshape(-1) > 0
        x = _features(obs, state_dim, v_max)
        forests, kept = [], []
        for c in range(len(corners)):
            y = on & (nearest == c)
            if not y.any():
                continue
            weight = np.where(y, 0.5 / y.mean(), 0.5 / (1.0 - y.mean()))
            model = GradientBoostingClassifier(init="zero", random_state=seed, **TREE_SETTINGS)
            forests.append(_Forest.of(model.fit(x, y, sample_weight=weight)))
            kept.append(corners[c])
        if not forests:
            raise ValueError("the teacher's demonstrations hold no attack to learn from; label more episodes")
        return cls(forests, np.asarray(kept), observation_space, action_space, state_dim, v_max)

    def logits(self, obs: np.ndarray) -> np.ndarray:
        """Each corner's attack logit for a batch of observations, before the bias."""
        obs = np.asarray(obs, dtype=np.float32)
        width = self.observation_space.shape[0]
        if obs.shape[-1:] != (width,) or obs.ndim > 2:
            raise ValueError(f"this tree adversary takes observations of {width} floats (s_t, n_t, a_t), got "
                             f"shape {obs.shape}: it was trained against another victim or env")  # fmt: skip
        x = _features(obs.reshape(-1, width), self.state_dim, self.v_max)
        return np.column_stack([f.logit(x) for f in self.forests])

    def act(self, obs: np.ndarray) -> np.ndarray:
        """(p_t, a'_t): the likeliest corner's logit plus the bias (≥ 0 attacks), with that corner."""
        single = np.shape(obs) == self.observation_space.shape
        z = self.logits(obs)
        best = z.argmax(1)
        switch = np.clip(z[np.arange(len(z)), best] + self.bias, -1.0, 1.0)
        out = np.column_stack([switch, self.corners[best]]).astype(np.float32)
        return out[0] if single else out

    def digest(self) -> str:
        """16 hex digits of the trees and the bias: names what was labelled or measured on this very model."""
        h = hashlib.sha256()
        for key, value in sorted(self._arrays().items()):
            h.update(key.encode() + np.ascontiguousarray(value).tobytes())
        h.update(np.float64(self.bias).tobytes())
        return h.hexdigest()[:16]

    def save(self, path: str | Path) -> None:
        """A zip holding ``tree_adversary.json`` (spaces, layout, bias) and ``trees.npz`` (plain arrays)."""
        with zipfile.ZipFile(path, "w") as zf:
            zf.writestr(MARKER, json.dumps(self._meta()))
            buffer = io.BytesIO()
            np.savez(buffer, **self._arrays())
            zf.writestr("trees.npz", buffer.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> TreeAdversary:
        """From :meth:`save`'s zip."""
        with zipfile.ZipFile(path) as zf:
            meta = json.loads(zf.read(MARKER))
            with np.load(io.BytesIO(zf.read("trees.npz"))) as data:
                forests = [_Forest.from_arrays(data, f"f{i}_") for i in range(int(data["forests"]))]
                corners = data["corners"]

        def box(b: dict[str, list[float]]) -> gym.spaces.Box:
            return gym.spaces.Box(np.asarray(b["low"], np.float32), np.asarray(b["high"], np.float32))

        return cls(forests, corners, box(meta["observation_space"]), box(meta["action_space"]),
                   int(meta["state_dim"]), float(meta["v_max"]), float(meta["bias"]))  # fmt: skip

    def _meta(self) -> dict[str, Any]:
        def box(b: gym.spaces.Box) -> dict[str, list[float]]:
            return {"low": b.low.tolist(), "high": b.high.tolist()}

        return {"learner": "trees", "observation_space": box(self.observation_space),
                "action_space": box(self.action_space), "state_dim": self.state_dim, "v_max": self.v_max,
                "bias": self.bias}  # fmt: skip

    def _arrays(self) -> dict[str, Any]:
        arrays: dict[str, Any] = {"forests": np.asarray(len(self.forests)), "corners": self.corners}
        for i, f in enumerate(self.forests):
            arrays |= f.arrays(f"f{i}_")
        return arrays


def _features(obs: np.ndarray, state_dim: int, v_max: float) -> np.ndarray:
    """The trees' inputs: the adversary's observation and the physics of its s_t."""
    obs = np.asarray(obs, dtype=np.float64)
    return np.column_stack([obs, physics_features(obs[:, :state_dim], shown_cars(state_dim), v_max)])


def is_tree_adversary(path: str | Path) -> bool:
    """Whether ``path`` is a zip :meth:`TreeAdversary.save` wrote."""
    try:
        with zipfile.ZipFile(path) as zf:
            return MARKER in zf.namelist()
    except (OSError, zipfile.BadZipFile):
        return False
