"""stable-baselines3 checkpoints as victims, loaded without running code from the file.

An SB3 ``.zip`` holds a JSON ``data`` file (hyper-parameters, spaces and policy class, each non-JSON
object as a cloudpickle blob beside a readable summary) and ``policy.pth`` (the weights). Unpickling
the blobs can run arbitrary code, so :func:`load_sb3` rebuilds the policy from the readable parts only
(an allow-listed policy class, plain policy kwargs, Box spaces from their bounds) and reads the weights
with ``torch.load(weights_only=True)``. A checkpoint that cannot be rebuilt that way is refused unless
the caller passes ``trust=True``, which falls back to SB3's own (pickle-based) loader.

An FNI checkpoint (:mod:`robustdrive.victims.fni`) is a SAC checkpoint with a dynamics ensemble beside
the policy (``dynamics.pth``); its policy loads the same way and the ensemble is not needed to act.

A *slim* checkpoint (:func:`slim_sb3`, what the zoo ships) is the part of one that a victim acts with:
SB3's layout (``data``, ``policy.pth``, ``_stable_baselines3_version``, ``system_info.txt``) with only
the actor's tensors in ``policy.pth`` (:data:`UNUSED_PARTS` names what is left out: value function,
critics, target networks), no optimiser states, no FNI ensemble, and a readable ``victim.json`` that
marks it slim and names its algorithm. It loads as a victim like a full one, but SB3's own loader cannot
resume training from it: that needs the full checkpoint of the run folder it was made from.
"""

from __future__ import annotations

import ast
import io
import json
import pickle
import re
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from robustdrive.io import atomic_write
from robustdrive.victims.mlp import (
    NumpyActor,
    TorchActor,
    autograd_loss_and_gradient,
    numpy_actor,
    torch_actor,
)

#: (policy module, class) → algorithm, for the policies a victim can be rebuilt from.
POLICIES: dict[tuple[str, str], str] = {
    ("stable_baselines3.common.policies", "ActorCriticPolicy"): "ppo",
    ("stable_baselines3.sac.policies", "SACPolicy"): "sac",
    ("stable_baselines3.td3.policies", "TD3Policy"): "td3",
}
#: The file beside the policy that makes a full SAC checkpoint an FNI one (the agent's dynamics ensemble).
FNI_MARKER = "dynamics.pth"
#: The entry that marks a slim checkpoint and says what it holds (its ``algo`` tells FNI from SAC).
SLIM_MARKER = "victim.json"
#: The entries of SB3's layout that a slim checkpoint keeps (``policy.pth`` cut to the actor).
SLIM_ENTRIES = ("data", "policy.pth", "_stable_baselines3_version", "system_info.txt")
#: The parts of each policy (state-dict prefixes) that a victim never runs, its action being the actor's
#: (PPO: features, policy net, action net and log-std): a slim checkpoint leaves them out, and only they
#: may be missing from one.
UNUSED_PARTS: dict[str, tuple[str, ...]] = {
    "ppo": ("mlp_extractor.value_net.", "value_net.", "vf_features_extractor."),
    "sac": ("critic.", "critic_target."),
    "fni": ("critic.", "critic_target."),
    "td3": ("actor_target.", "critic.", "critic_target."),
}
#: Policy kwargs that only shape the networks, safe to rebuild from their readable form.
SAFE_KWARGS = {
    "net_arch", "activation_fn", "log_std_init", "ortho_init", "squash_output", "use_sde", "full_std",
    "use_expln", "clip_mean", "n_critics", "share_features_extractor", "normalize_images",
    "optimizer_class", "optimizer_kwargs",
}  # fmt: skip
#: Kwargs read but not needed to run the policy (it is never trained after a safe load).
_IGNORED_KWARGS = {"optimizer_class", "optimizer_kwargs"}
ACTIVATIONS: dict[str, type[nn.Module]] = {
    name: getattr(nn, name) for name in ("ReLU", "Tanh", "ELU", "LeakyReLU", "GELU", "SiLU", "Sigmoid")
}


class UnsafeCheckpointError(ValueError):
    """The checkpoint's architecture can only be rebuilt by unpickling it."""


class SB3Victim:
    """A deterministic SB3 policy with a differentiable action for gradient-based perturbations.

    ``action_tensor`` is the action in the action space's units before clipping: the Gaussian mean
    for PPO, the tanh-squashed mean for SAC and FNI and the actor's output for TD3 (rescaled from [-1, 1]).
    """

    def __init__(self, policy: Any, algo: str, source: str = "") -> None:
        self.policy = policy.eval()
        self.algo = algo
        self.source = source
        self.observation_space: gym.spaces.Box = policy.observation_space
        self.action_space: gym.spaces.Box = policy.action_space
        self._numpy: NumpyActor | bool | None = None  # built on first use; False: not a plain MLP
        self._torch: TorchActor | bool | None = None  # the same for act()

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic action for one observation or a batch, clipped to the action space.

        The same numbers as SB3's ``predict(deterministic=True)`` (the same operations on the same
        tensors), without its per-call preprocessing, which cost ~5× the network itself; a plain MLP
        actor (every zoo victim) also without ``nn.Module``'s dispatch (:class:`~.mlp.TorchActor`).
        """
        x = np.asarray(obs, dtype=np.float32)
        single = x.shape == self.observation_space.shape
        if self._torch is None:
            self._torch = torch_actor(self.policy, self.algo) or False
        forward = self._torch.action if isinstance(self._torch, TorchActor) else self.action_tensor
        with torch.no_grad():
            action = forward(torch.as_tensor(x.reshape(1, -1) if single else x))
        return self._clip(action)[0] if single else self._clip(action)

    def loss_and_gradient(self, obs: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray]:
        """‖action_tensor(s) − target‖² and its gradient in s, for one observation (the attacks' inner loop).

        Plain MLP actors (every zoo victim) run as numpy matrix products with the backward pass written
        out (:mod:`robustdrive.victims.mlp`, ≈ 10× autograd at batch 1, equal to it within float32
        rounding); any other architecture goes through autograd.
        """
        if self._numpy is None:
            self._numpy = numpy_actor(self.policy, self.algo) or False
        if isinstance(self._numpy, NumpyActor):
            return self._numpy.loss_and_gradient(obs, target)
        return autograd_loss_and_gradient(self.action_tensor, obs, target)

    def _clip(self, action: torch.Tensor) -> np.ndarray:
        return np.clip(action.numpy(), self.action_space.low, self.action_space.high).astype(np.float32)

    def action_tensor(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic action as a differentiable function of a batch of observations."""
        if self.algo == "ppo":
            features = self.policy.extract_features(obs, self.policy.pi_features_extractor)
            latent_pi = self.policy.mlp_extractor.forward_actor(features)
            return self.policy.action_net(latent_pi)
        squashed = (
            self.policy.actor(obs, deterministic=True) if self.algo != "td3" else self.policy.actor(obs)
        )
        low = torch.as_tensor(self.action_space.low, dtype=squashed.dtype)
        high = torch.as_tensor(self.action_space.high, dtype=squashed.dtype)
        return low + (squashed + 1.0) * 0.5 * (high - low)  # SAC/TD3 act in [-1, 1]; rescale as SB3 does

    def __repr__(self) -> str:
        return f"SB3Victim({self.algo}, obs {self.observation_space.shape}, from {self.source or '?'})"


def _readable(value: Any) -> Any:
    """A kwarg value from the readable part of SB3's JSON (strings hold Python literals or class reprs)."""
    if isinstance(value, dict):
        return {k: _readable(v) for k, v in value.items() if not k.startswith(":")}
    if isinstance(value, str):
        cls = re.fullmatch(r"<class '([\w.]+)'>", value)
        if cls:
            name = cls.group(1).rsplit(".", 1)[-1]
            if cls.group(1).startswith("torch.nn.") and name in ACTIVATIONS:
                return ACTIVATIONS[name]
            raise UnsafeCheckpointError(f"class {cls.group(1)} is not on the allow-list")
        try:
            return ast.literal_eval(value)
        except (ValueError, SyntaxError):
            return value
    return value


def _box(data: dict[str, Any], what: str) -> gym.spaces.Box:
    if "Box" not in str(data.get(":type:", "")):
        raise UnsafeCheckpointError(f"its {what} space is not a Box")

    def arr(key: str) -> np.ndarray:
        text = str(data[key])
        if "..." in text:
            raise UnsafeCheckpointError(f"its {what} space bounds are summarised")
        return np.array([float(x) for x in text.strip("[]").split()], dtype=np.float64)

    shape = tuple(data["_shape"])
    dtype = np.dtype(data.get("dtype", "float32"))
    low, high = (arr(k).astype(dtype).reshape(shape) for k in ("low", "high"))
    return gym.spaces.Box(low, high, shape=shape, dtype=dtype)


def _policy_class(data: dict[str, Any]) -> tuple[str, str]:
    module = str(data.get("__module__", ""))
    init = re.match(r"<function (\w+)\.__init__", str(data.get("__init__", "")))
    return module, init.group(1) if init else ""


def inspect_sb3(path: str | Path) -> dict[str, Any]:
    """The readable facts of an SB3 checkpoint: algorithm, policy class, kwargs, spaces (no unpickling)."""
    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data"))
            members = set(zf.namelist())
            slim = json.loads(zf.read(SLIM_MARKER)) if SLIM_MARKER in members else None
    except (OSError, zipfile.BadZipFile, KeyError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} is not a stable-baselines3 checkpoint ({exc}); pass a model .zip") from None
    module, name = _policy_class(data.get("policy_class", {}))
    algo = POLICIES.get((module, name))
    if algo is None:
        raise UnsafeCheckpointError(f"policy class {module}.{name} is not on the allow-list")
    if slim is not None:
        said = slim.get("algo") if isinstance(slim, dict) else None
        if said not in (algo, "fni" if algo == "sac" else algo):
            raise ValueError(
                f"{path}: its {SLIM_MARKER} says algo {said!r} but its policy is {module}.{name}"
            )
        algo = said
    elif algo == "sac" and FNI_MARKER in members:
        algo = "fni"
    raw_kwargs = data.get("policy_kwargs", {}) or {}
    kwargs = _readable(raw_kwargs)
    unknown = sorted(set(kwargs) - SAFE_KWARGS)
    if unknown:
        raise UnsafeCheckpointError(f"policy kwargs {unknown} cannot be rebuilt without unpickling")
    kwargs = {k: v for k, v in kwargs.items() if k not in _IGNORED_KWARGS}
    return {
        "algo": algo,
        "policy_class": f"{module}.{name}",
        "policy_kwargs": kwargs,
        "observation_space": _box(data["observation_space"], "observation"),
        "action_space": _box(data["action_space"], "action"),
        "num_timesteps": data.get("num_timesteps"),
        "slim": slim is not None,
    }


def load_sb3(path: str | Path, trust: bool = False) -> SB3Victim:
    """Load an SB3 PPO/SAC/TD3 (or FNI) checkpoint as a victim, safely unless ``trust`` is given."""
    try:
        info = inspect_sb3(path)
    except UnsafeCheckpointError as exc:
        if not trust:
            raise UnsafeCheckpointError(
                f"refusing {path}: {exc}; loading it would unpickle code from the file. "
                "Pass --trust-checkpoint (trust=True) only for files you trust"
            ) from None
        return _load_trusted(path)
    from stable_baselines3.common.utils import ConstantSchedule

    policy_cls = _policy_classes()[info["algo"]]
    policy = policy_cls(
        info["observation_space"], info["action_space"], ConstantSchedule(0.0), **info["policy_kwargs"]
    )
    state = policy_state(path)
    try:
        missing, unexpected = policy.load_state_dict(state, strict=not info["slim"])
    except RuntimeError as exc:
        raise ValueError(f"{path}: weights do not fit the architecture in its data ({exc})") from None
    if unexpected:
        raise ValueError(f"{path}: weights do not fit the architecture in its data (unexpected {unexpected})")
    needed = [k for k in missing if not k.startswith(UNUSED_PARTS[info["algo"]])]
    if needed:
        raise ValueError(
            f"refusing {path}: this slim checkpoint lacks {', '.join(needed)}, which the victim's action "
            "needs; slim the full checkpoint again (robustdrive.victims.sb3.slim_sb3)"
        )
    current = policy.state_dict()  # shares the parameters' storage
    for key in missing:  # not shipped: any use of them reads NaN, not freshly initialised weights
        if current[key].is_floating_point():
            current[key].fill_(float("nan"))
    return SB3Victim(policy, info["algo"], str(path))


def policy_state(path: str | Path) -> dict[str, torch.Tensor]:
    """The tensors of a checkpoint's ``policy.pth``, read without unpickling."""
    try:
        with zipfile.ZipFile(path) as zf:
            state: dict[str, torch.Tensor] = torch.load(
                io.BytesIO(zf.read("policy.pth")), map_location="cpu", weights_only=True
            )
    except (KeyError, pickle.UnpicklingError, RuntimeError) as exc:
        raise UnsafeCheckpointError(
            f"refusing {path}: its policy.pth is not a plain tensor file ({str(exc).splitlines()[0]})"
        ) from None
    return state


def slim_sb3(src: str | Path, dest: str | Path, check_observations: int = 1000) -> Path:
    """Write to ``dest`` the slim form of the SB3 (or FNI) checkpoint ``src``; returns ``dest``.

    ``policy.pth`` keeps the actor's tensors, bit for bit (:data:`UNUSED_PARTS` go), the other SB3
    entries stay as they are, optimiser states, ``pytorch_variables.pth`` (entropy coefficient, FNI's
    multiplier) and FNI's ensemble go, and :data:`SLIM_MARKER` records the algorithm and what was left
    out. Before it replaces ``dest`` (``src`` itself is fine), the slim victim's action must equal the
    full one's bit for bit on ``check_observations`` observations drawn in and around the observation
    space. ``src`` must load safely (:func:`inspect_sb3`).
    """
    src, dest = Path(src), Path(dest)
    info = inspect_sb3(src)
    algo, unused = info["algo"], UNUSED_PARTS[info["algo"]]
    state = policy_state(src)
    with zipfile.ZipFile(src) as zf:
        members = zf.namelist()
        entries = {name: zf.read(name) for name in SLIM_ENTRIES if name in members}
        before = json.loads(zf.read(SLIM_MARKER)) if SLIM_MARKER in members else {}
    kept = {k: v for k, v in state.items() if not k.startswith(unused)}
    buf = io.BytesIO()
    torch.save(kept, buf)
    entries["policy.pth"] = buf.getvalue()
    dropped_parts = {p.rstrip(".") for p in unused if any(k.startswith(p) for k in state)}
    dropped_entries = set(members) - set(SLIM_ENTRIES) - {SLIM_MARKER}
    marker = {
        "format": "robustdrive slim victim checkpoint",
        "algo": algo,
        "holds": "the policy's actor: what the deterministic action needs",
        "dropped_parts": sorted(dropped_parts | set(before.get("dropped_parts", []))),
        "dropped_entries": sorted(dropped_entries | set(before.get("dropped_entries", []))),
    }
    entries[SLIM_MARKER] = (json.dumps(marker, indent=2) + "\n").encode()

    def write(tmp: Path) -> None:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
            for name, payload in entries.items():
                # A fixed timestamp: slimming the same checkpoint twice gives the same bytes.
                item = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
                item.compress_type, item.external_attr = zipfile.ZIP_DEFLATED, 0o644 << 16
                zout.writestr(item, payload)
        _check_same_actions(src, tmp, check_observations)

    atomic_write(dest, write)
    return dest


def _check_same_actions(full: Path, slim: Path, n: int) -> None:
    """Refuse a slim checkpoint whose action differs from the full one's on ``n`` observations."""
    with torch.random.fork_rng(devices=[]):  # building the policies draws initial weights
        a, b = load_sb3(full), load_sb3(slim)
    space = a.observation_space
    low, high = np.maximum(space.low, -10.0), np.minimum(space.high, 10.0)  # a finite box to draw from
    margin = 0.1 * (high - low)  # perturbed observations may leave the box
    obs = np.random.default_rng(0).uniform(low - margin, high + margin, (n, *space.shape)).astype(np.float32)
    with torch.no_grad():
        same = torch.equal(a.action_tensor(torch.as_tensor(obs)), b.action_tensor(torch.as_tensor(obs)))
    if not same:
        raise ValueError(f"slimming {full} changed its actions; nothing was written")


def _policy_classes() -> dict[str, Any]:
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.sac.policies import SACPolicy
    from stable_baselines3.td3.policies import TD3Policy

    return {"ppo": ActorCriticPolicy, "sac": SACPolicy, "td3": TD3Policy, "fni": SACPolicy}


def _load_trusted(path: str | Path) -> SB3Victim:
    """SB3's own loader (unpickles the file): only behind the explicit trust flag."""
    from stable_baselines3 import PPO, SAC, TD3

    from robustdrive.victims.fni import FNI

    with zipfile.ZipFile(path) as zf:
        module = json.loads(zf.read("data")).get("policy_class", {}).get("__module__", "")
        fni = FNI_MARKER in zf.namelist()
    algo = "fni" if fni else "sac" if ".sac." in module else "td3" if ".td3." in module else "ppo"
    cls: Any = {"ppo": PPO, "sac": SAC, "td3": TD3, "fni": FNI}[algo]
    model = cls.load(path, device="cpu")
    return SB3Victim(model.policy, algo, str(path))
