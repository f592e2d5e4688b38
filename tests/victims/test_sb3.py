"""Victims from SB3 checkpoints (and FNI's): training a few hundred steps, safe loading, the protocol."""

from __future__ import annotations

import io
import json
import pickle
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

from robustdrive.victims import SB3Victim, UnsafeCheckpointError, check_spaces, inspect_sb3, load_victim
from robustdrive.victims.sb3 import slim_sb3
from robustdrive.victims.training import load_victim_config, train_victim


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One tiny run folder per algorithm (a few hundred steps, two evaluation episodes)."""
    root = tmp_path_factory.mktemp("victims")
    runs = {}
    settings = {
        "ppo": {"n_steps": 64, "batch_size": 32, "n_epochs": 2},
        "sac": {"learning_starts": 50},
        "td3": {"learning_starts": 50},
        # The ensemble fitted before the first tensorboard dump, so the fni/* scalars are there.
        "fni": {"learning_starts": 30, "model_train_freq": 30, "model_gradient_steps": 50},
    }
    for algo, extra in settings.items():
        config = load_victim_config(algo, timesteps=128, curve_every=64, curve_episodes=1, eval_episodes=2)
        config = type(config).from_dict({**config.__dict__, "hyperparams": {**config.hyperparams, **extra}})
        runs[algo] = train_victim(config, root, command=f"test {algo}")
    return runs


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3", "fni"])
def test_train_writes_a_complete_run_folder(trained: dict[str, Path], algo: str) -> None:
    run = trained[algo]
    for name in ("config.yaml", "command.txt", "meta.json", "model.zip", "metrics.json", "curve.csv"):
        assert (run / name).is_file(), name
    assert any((run / "tb").rglob("events.out.tfevents.*"))
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["episodes"] == 2 and set(metrics["metrics"]) >= {"SR", "CR", "AS", "AR"}
    assert json.loads((run / "meta.json").read_text())["sumo"]
    assert (run / "curve.csv").read_text().splitlines()[0].startswith("timesteps,SR,CR")
    assert json.loads((run / "checkpoint.json").read_text())["timesteps"] == 128  # the final checkpoint
    if algo == "fni":
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

        (events,) = (run / "tb").rglob("events.out.tfevents.*")
        tags = set(EventAccumulator(str(events)).Reload().Tags()["scalars"])
        assert {"fni/beta", "fni/fear", "fni/cost_loss", "fni/model_loss"} <= tags


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3", "fni"])
def test_safe_load_matches_sb3_and_exposes_a_differentiable_action(
    trained: dict[str, Path], algo: str
) -> None:
    from stable_baselines3 import PPO, SAC, TD3

    from robustdrive.victims.fni import FNI

    path = trained[algo] / "model.zip"
    victim = load_victim(path)
    assert isinstance(victim, SB3Victim) and victim.algo == algo
    assert victim.observation_space.shape == (26,)
    model: Any = {"ppo": PPO, "sac": SAC, "td3": TD3, "fni": FNI}[algo].load(path, device="cpu")
    obs = np.random.default_rng(0).uniform(0, 1, (8, 26)).astype(np.float32)
    np.testing.assert_allclose(victim.act(obs), model.predict(obs, deterministic=True)[0], atol=1e-6)

    x = torch.tensor(obs, requires_grad=True)
    action = victim.action_tensor(x)
    np.testing.assert_allclose(np.clip(action.detach().numpy(), -1, 1), victim.act(obs), atol=1e-5)
    action.sum().backward()
    assert x.grad is not None and torch.count_nonzero(x.grad) > 0  # gradients reach the observation


def test_space_mismatch_is_one_line_naming_both_shapes(trained: dict[str, Path]) -> None:
    victim = load_victim(trained["ppo"] / "model.zip")
    env = gym.make("robustdrive/LeftTurn-v1")
    try:
        with pytest.raises(ValueError, match=r"\(26,\).*\(33,\)") as err:
            check_spaces(victim, env)
        assert "\n" not in str(err.value)
    finally:
        env.close()


def _rewrite(
    src: Path, dst: Path, data_patch: dict[str, Any] | None = None, policy: bytes | None = None
) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.namelist():
            payload = zin.read(item)
            if item == "data" and data_patch:
                payload = json.dumps({**json.loads(payload), **data_patch}).encode()
            if item == "policy.pth" and policy is not None:
                payload = policy
            zout.writestr(item, payload)
    return dst


class _Payload:
    """Unpickling this writes a marker file: what a malicious checkpoint would do."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, ...]:
        return (Path.write_text, (self.marker, "pwned"))


def test_a_checkpoint_whose_pickles_would_run_code_is_refused_without_running_it(
    trained: dict[str, Path], tmp_path: Path
) -> None:
    import base64

    marker = tmp_path / "marker"
    blob = base64.b64encode(pickle.dumps(_Payload(marker))).decode()
    evil_class = {":type:": "<class 'abc.ABCMeta'>", ":serialized:": blob, "__module__": "evil.policies",
                  "__init__": "<function EvilPolicy.__init__ at 0x0>"}  # fmt: skip
    path = _rewrite(trained["ppo"] / "model.zip", tmp_path / "evil.zip", {"policy_class": evil_class})
    with pytest.raises(UnsafeCheckpointError, match=r"allow-list.*--trust-checkpoint"):
        load_victim(path)
    assert not marker.exists()

    # Weights that are a pickle of code, not tensors, are refused by torch's weights-only loader.
    buf = io.BytesIO()
    torch.save({"w": _Payload(marker)}, buf)
    path = _rewrite(trained["ppo"] / "model.zip", tmp_path / "evil2.zip", policy=buf.getvalue())
    with pytest.raises(UnsafeCheckpointError, match="not a plain tensor file"):
        load_victim(path)
    assert not marker.exists()


def test_unknown_policy_kwargs_need_the_trust_flag(trained: dict[str, Path], tmp_path: Path) -> None:
    kwargs = {":type:": "<class 'dict'>", ":serialized:": "AAAA", "features_extractor_class": "<class 'x.Y'>"}
    path = _rewrite(trained["sac"] / "model.zip", tmp_path / "odd.zip", {"policy_kwargs": kwargs})
    with pytest.raises(UnsafeCheckpointError):
        inspect_sb3(path)


def test_not_a_checkpoint_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "model.zip"
    bad.write_text("not a zip")
    with pytest.raises(ValueError, match="not a stable-baselines3 checkpoint"):
        load_victim(bad)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_victim(tmp_path / "missing.zip")


def test_a_plain_sb3_checkpoint_trained_elsewhere_loads(tmp_path: Path) -> None:
    """Any SB3 PPO with our spaces works as a victim, whatever its net_arch and activation."""
    from stable_baselines3 import PPO
    from torch import nn

    from robustdrive.envs import observation

    low, high = observation.bounds("paper", 3)

    class Dummy(gym.Env[np.ndarray, np.ndarray]):
        observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

        def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
            return self.observation_space.sample(), {}

        def step(self, action: Any) -> Any:
            return self.observation_space.sample(), 0.0, False, False, {}

    model = PPO("MlpPolicy", Dummy(), policy_kwargs={"net_arch": {"pi": [16], "vf": [8]},
                "activation_fn": nn.Tanh, "log_std_init": -1.0}, n_steps=32, batch_size=16)  # fmt: skip
    model.save(tmp_path / "elsewhere.zip")
    victim = load_victim(tmp_path / "elsewhere.zip")
    obs = np.asarray([Dummy.observation_space.sample() for _ in range(4)])
    np.testing.assert_allclose(victim.act(obs), model.predict(obs, deterministic=True)[0], atol=1e-6)


@pytest.mark.parametrize("algo", ["ppo", "td3"])
def test_a_dagger_config_trains_a_clone_that_loads_as_a_victim(
    tmp_path: Path, algo: str, small_dagger_config: Any
) -> None:
    """The packaged competent-victim config, shrunk: DAgger rounds in imitation.csv, a safe-loading victim."""
    ppo = algo == "ppo"
    config = small_dagger_config(algo, rounds=1, eval_episodes=2, timesteps=64 if ppo else 0,
                                 hyperparams={"n_steps": 64, "batch_size": 32} if ppo else {})  # fmt: skip
    run = train_victim(config, tmp_path, command="test")
    rows = (run / "imitation.csv").read_text().splitlines()
    assert rows[0].startswith("round,beta,samples,loss,SR,CR") and len(rows) == 3
    victim = load_victim(str(run / "model.zip"))  # the safe loader rebuilds the ReLU 3x256 policy
    assert victim.observation_space.shape == (39,)
    assert json.loads((run / "metrics.json").read_text())["episodes"] == 2


@pytest.mark.slow  # learning: a DAgger clone, then two PPO fine-tunes (~6 s)
def test_a_frozen_actor_keeps_the_clone_while_the_value_function_learns(
    tmp_path: Path, small_dagger_config: Any
) -> None:
    def run(timesteps: int, name: str) -> Any:
        small = {"n_steps": 64, "batch_size": 32}
        config = small_dagger_config("ppo", eval_episodes=1, timesteps=timesteps, curve_every=0,
                                     freeze_actor_steps=64, hyperparams=small)  # fmt: skip
        return _policy_state(train_victim(config, tmp_path / name))

    clone, tuned = run(0, "clone"), run(64, "frozen")
    actor = [k for k in clone if k.startswith(("mlp_extractor.policy_net", "action_net", "log_std"))]
    value = [k for k in clone if k.startswith(("mlp_extractor.value_net", "value_net"))]
    assert actor and value
    assert all(torch.equal(clone[k], tuned[k]) for k in actor)  # 64 frozen steps: the clone is intact
    assert not all(torch.equal(clone[k], tuned[k]) for k in value)  # while the value function learned


def _policy_state(run: Path) -> dict[str, torch.Tensor]:
    with zipfile.ZipFile(run / "model.zip") as zf:
        return torch.load(io.BytesIO(zf.read("policy.pth")), weights_only=True)


def test_a_bad_imitation_key_or_activation_is_one_line() -> None:
    with pytest.raises(ValueError, match=r"unknown imitation keys \['rounds_'\]"):
        load_victim_config("ppo", imitation={"rounds_": 1})
    with pytest.raises(ValueError, match="timesteps must be >= 1"):
        load_victim_config("ppo", timesteps=0)
    with pytest.raises(ValueError, match="bc_weight needs demonstrations: add an imitation: section"):
        load_victim_config("fni", hyperparams={"bc_weight": 1.0})
    from robustdrive.victims.training import _hyperparams

    with pytest.raises(ValueError, match="unknown activation_fn 'Relu'; choose one of"):
        _hyperparams({"policy_kwargs": {"activation_fn": "Relu"}})


def _members(path: Path) -> set[str]:
    with zipfile.ZipFile(path) as zf:
        return set(zf.namelist())


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3", "fni"])
def test_a_slim_checkpoint_acts_as_the_full_one_without_its_training_parts(
    trained: dict[str, Path], tmp_path: Path, algo: str
) -> None:
    full = trained[algo] / "model.zip"
    slim = slim_sb3(full, tmp_path / "slim.zip")
    assert _members(slim) == {"data", "policy.pth", "_stable_baselines3_version", "system_info.txt",
                              "victim.json"}  # fmt: skip
    unused = {"ppo": ("value_net.", "mlp_extractor.value_net."), "td3": ("critic", "actor_target.")}
    dropped = unused.get(algo, ("critic",))
    kept, everything = _policy_file_state(slim), _policy_file_state(full)
    assert any(k.startswith(dropped) for k in everything) and not any(k.startswith(dropped) for k in kept)
    for key, tensor in kept.items():  # the actor, bit for bit
        assert torch.equal(tensor, everything[key]), key
    assert slim.stat().st_size < full.stat().st_size / 2

    info = inspect_sb3(slim)
    assert info["slim"] and info["algo"] == algo and not inspect_sb3(full)["slim"]  # FNI without dynamics.pth
    a, b = load_victim(full), load_victim(slim)
    assert isinstance(b, SB3Victim) and b.algo == algo
    obs = np.random.default_rng(1).uniform(-1.1, 1.1, (2000, 26)).astype(np.float32)
    np.testing.assert_array_equal(a.act(obs), b.act(obs))
    for x in obs[:20]:
        np.testing.assert_array_equal(a.act(x), b.act(x))
    x = torch.tensor(obs[:64], requires_grad=True)  # gradients for the perturbation generators too
    b.action_tensor(x).sum().backward()
    y = torch.tensor(obs[:64], requires_grad=True)
    a.action_tensor(y).sum().backward()
    assert x.grad is not None and y.grad is not None and torch.equal(x.grad, y.grad)
    # What was not shipped reads as NaN, not as freshly initialised weights.
    state = b.policy.state_dict()
    assert all(torch.isnan(state[k]).all() for k in everything if k.startswith(dropped))


def _policy_file_state(path: Path) -> dict[str, torch.Tensor]:
    with zipfile.ZipFile(path) as zf:
        state: dict[str, torch.Tensor] = torch.load(io.BytesIO(zf.read("policy.pth")), weights_only=True)
    return state


def test_a_slim_checkpoint_without_an_actor_tensor_is_refused(
    trained: dict[str, Path], tmp_path: Path
) -> None:
    slim = slim_sb3(trained["sac"] / "model.zip", tmp_path / "slim.zip")
    state = _policy_file_state(slim)
    del state["actor.mu.weight"]
    buf = io.BytesIO()
    torch.save(state, buf)
    broken = _rewrite(slim, tmp_path / "broken.zip", policy=buf.getvalue())
    with pytest.raises(ValueError, match=r"slim checkpoint lacks actor\.mu\.weight, which the victim") as err:
        load_victim(broken)
    assert "\n" not in str(err.value)


def test_a_full_checkpoint_still_needs_every_tensor(trained: dict[str, Path], tmp_path: Path) -> None:
    state = _policy_file_state(trained["td3"] / "model.zip")
    del state["critic.qf0.0.weight"]
    buf = io.BytesIO()
    torch.save(state, buf)
    broken = _rewrite(trained["td3"] / "model.zip", tmp_path / "broken.zip", policy=buf.getvalue())
    with pytest.raises(ValueError, match="weights do not fit the architecture"):
        load_victim(broken)


def test_a_slim_marker_naming_another_algorithm_is_refused(trained: dict[str, Path], tmp_path: Path) -> None:
    slim = slim_sb3(trained["td3"] / "model.zip", tmp_path / "slim.zip")
    odd = tmp_path / "odd.zip"
    with zipfile.ZipFile(slim) as zin, zipfile.ZipFile(odd, "w") as zout:
        for item in zin.namelist():
            payload = zin.read(item)
            zout.writestr(item, json.dumps({"algo": "ppo"}) if item == "victim.json" else payload)
    with pytest.raises(ValueError, match=r"says algo .ppo. but its policy is stable_baselines3\.td3"):
        load_victim(odd)
