"""Shared fixtures: a private scenario cache, env factories that always close, and seeded episode scans.

libsumo holds one simulation per process, so every fixture here closes its env before the next test
starts, and an autouse guard fails any test that leaves a libsumo simulation running.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest


def pytest_configure(config: pytest.Config) -> None:
    # One torch thread from the start, as the CLI and the workers use: a test that ran torch on two threads
    # first changes the float rounding of later training, and a short training is chaotic enough to show it.
    import torch

    torch.set_num_threads(1)
    # gymnasium reads LeftTurn-v0 and LeftTurn-v1 as two versions of one env and calls v0 "out of date"
    # on every make; the two ids are two observations, not versions, so the warning is noise here.
    config.addinivalue_line(
        "filterwarnings", r"ignore:.*robustdrive/LeftTurn-v[01] is out of date:DeprecationWarning"
    )


#: The seeds every scan below plays (each new seed builds one warm SUMO state, ~70 ms, once a session).
SCAN_SEEDS = tuple(range(12))


@pytest.fixture(scope="session", autouse=True)
def robustdrive_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """Point ROBUSTDRIVE_CACHE at a session temp dir before any env builds scenario files."""
    path = tmp_path_factory.mktemp("robustdrive-cache")
    old = os.environ.get("ROBUSTDRIVE_CACHE")
    os.environ["ROBUSTDRIVE_CACHE"] = str(path)
    yield path
    if old is None:
        os.environ.pop("ROBUSTDRIVE_CACHE", None)
    else:
        os.environ["ROBUSTDRIVE_CACHE"] = old


@pytest.fixture(autouse=True)
def _no_leaked_libsumo() -> Iterator[None]:
    """Fail a test that leaves this process's single libsumo simulation running (and stop it)."""
    yield
    from robustdrive.envs import sumo

    if sumo.libsumo_in_use():
        owner = sumo._libsumo_owner() if sumo._libsumo_owner is not None else None
        if owner is not None:
            owner.close()
        pytest.fail("the test left a libsumo simulation running: close every env it creates")


@pytest.fixture
def make_env() -> Iterator[Callable[..., Any]]:
    """Factory of LeftTurnEnvs that are all closed when the test ends (newest first)."""
    from robustdrive.envs import LeftTurnEnv

    envs: list[Any] = []

    def make(**kwargs: Any) -> Any:
        env = LeftTurnEnv(**kwargs)
        envs.append(env)
        return env

    yield make
    for env in reversed(envs):
        env.close()


@pytest.fixture(scope="session")
def small_dagger_config() -> Callable[..., Any]:
    """The packaged ``configs/victims/<algo>-dagger.yaml`` shrunk to seconds: ``rounds`` DAgger rounds of
    one episode, one jittered copy a state, 10-step refits (the last one too), a one-episode check; the
    other keyword arguments replace top-level fields, ``hyperparams`` is merged into the config's."""
    from importlib import resources

    from robustdrive.victims.training import VictimConfig, load_victim_config

    def make(algo: str, rounds: int = 0, hyperparams: dict[str, Any] | None = None, **fields: Any) -> Any:
        path = resources.files("robustdrive.configs").joinpath(f"victims/{algo}-dagger.yaml")
        base = load_victim_config(algo, str(path))
        small = {"rounds": rounds, "episodes_per_round": 1, "augment": 1, "gradient_steps": 10,
                 "final_gradient_steps": 10, "check_episodes": 1}  # fmt: skip
        merged = {**base.hyperparams, **(hyperparams or {})}
        shrunk = {"imitation": {**base.imitation, **small}, "hyperparams": merged}
        return VictimConfig.from_dict({**base.__dict__, **fields, **shrunk})

    return make


@pytest.fixture
def env(make_env: Callable[..., Any]) -> Any:
    """A default LeftTurn-v0 env (libsumo, paper observation), closed after the test."""
    return make_env()


@dataclass
class Episode:
    """Everything one played episode returned."""

    seed: int
    reset_obs: np.ndarray
    reset_info: dict[str, Any]
    actions: list[np.ndarray] = field(default_factory=list)
    obs: list[np.ndarray] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    terminated: list[bool] = field(default_factory=list)
    truncated: list[bool] = field(default_factory=list)
    infos: list[dict[str, Any]] = field(default_factory=list)
    #: The ego's SUMO edge/lane id after each step, from the env's last subscription results.
    roads: list[str] = field(default_factory=list)

    @property
    def final(self) -> dict[str, Any]:
        return self.infos[-1]

    @property
    def collided(self) -> bool:
        return bool(self.final["collision"])

    @property
    def succeeded(self) -> bool:
        return bool(self.final["success"])

    @property
    def all_obs(self) -> np.ndarray:
        return np.stack([self.reset_obs, *self.obs])

    @property
    def acted_on(self) -> np.ndarray:
        """The observations the policy chose an action for (all but the final one)."""
        return self.all_obs[:-1]


def play(env: Any, seed: int | None, policy: Callable[[np.ndarray], Any], max_steps: int = 1000) -> Episode:
    """Reset ``env`` with ``seed`` and drive ``policy`` until the episode ends."""
    obs, info = env.reset(seed=seed)
    ep = Episode(seed if seed is not None else -1, obs, info)
    base = env.unwrapped
    for _ in range(max_steps):
        action = policy(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        ep.actions.append(np.asarray(action))
        ep.obs.append(obs)
        ep.rewards.append(float(reward))
        ep.terminated.append(bool(terminated))
        ep.truncated.append(bool(truncated))
        ep.infos.append(info)
        ep.roads.append(str(base._ego.get(base._tc.VAR_ROAD_ID, "")))
        if terminated or truncated:
            break
    return ep


def full_throttle(_obs: np.ndarray) -> np.ndarray:
    return np.ones(1, dtype=np.float32)


@pytest.fixture(scope="session")
def play_episode() -> Callable[..., Episode]:
    """The :func:`play` helper, for test modules."""
    return play


@pytest.fixture(scope="session")
def always_go_episodes(robustdrive_cache: Any) -> dict[int, Episode]:
    """Full-throttle episodes of the default preset (LeftTurn-v0) on SCAN_SEEDS, from one env."""
    from robustdrive.envs import LeftTurnEnv

    env = LeftTurnEnv()
    try:
        return {s: play(env, s, full_throttle) for s in SCAN_SEEDS}
    finally:
        env.close()


@pytest.fixture(scope="session")
def cautious_episodes(robustdrive_cache: Any) -> dict[int, Episode]:
    """Privileged gap-accepting episodes of the default preset (LeftTurn-v1) on seeds 0..9."""
    from robustdrive.envs import LeftTurnEnv
    from robustdrive.envs.drivers import GapAcceptingDriver

    env = LeftTurnEnv(observation="extended")
    try:
        env.reset(seed=0)  # starts SUMO so the driver can read the junction geometry
        driver = GapAcceptingDriver.for_env(env)
        return {s: play(env, s, driver.act) for s in SCAN_SEEDS[:10]}
    finally:
        env.close()


# ------------------------------------------------------------------------------- figures
@dataclass
class Drawn:
    """What a PNG shows: the fraction of its pixels that are not background, and how many pixels of each
    of matplotlib's default cycle colours (``C0``, ``C1``, ...) it has (the data: bars, lines, markers)."""

    ink: float
    cycle_pixels: list[int]


def png_content(path: Any) -> Drawn:
    """Decode the PNG at ``path`` (after checking it is one) and measure what it shows."""
    import matplotlib.image
    from matplotlib import colors

    assert path is not None and Path(path).is_file(), path
    assert Path(path).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rgb = np.asarray(matplotlib.image.imread(path), dtype=np.float64)[..., :3]
    ink = float(np.any(rgb < 0.9, axis=-1).mean())
    cycle = [np.array(colors.to_rgb(f"C{i}")) for i in range(4)]
    pixels = [int(np.all(np.abs(rgb - c) < 0.04, axis=-1).sum()) for c in cycle]
    return Drawn(ink, pixels)


@pytest.fixture(scope="session")
def drawn_png() -> Callable[[Any], Drawn]:
    """The :func:`png_content` helper, for test modules."""
    return png_content


@pytest.fixture
def saved_figures(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """Every matplotlib Figure saved while the test runs, in order (their artists stay inspectable after
    the code under test closes them)."""
    from matplotlib.figure import Figure

    saved: list[Any] = []
    original = Figure.savefig

    def savefig(self: Any, *args: Any, **kwargs: Any) -> Any:
        saved.append(self)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", savefig)
    return saved


@pytest.fixture(scope="session")
def bench_module() -> Callable[[str], Any]:
    """Import a script of ``bench/`` by name (they are scripts, not a package), to test its parts."""
    import importlib.util

    def load(name: str) -> Any:
        path = Path(__file__).parents[1] / "bench" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load
