"""make_vec_env: one libsumo env per process, SubprocVecEnv for several, and the in-process guard; the
polling workers of SpinningSubprocVecEnv."""

from __future__ import annotations

import os
import time
from functools import partial
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from robustdrive.envs import make_vec_env, observation
from robustdrive.envs.subproc import SpinningSubprocVecEnv


def test_dummy_vec_env_with_two_libsumo_envs_is_refused() -> None:
    with pytest.raises(
        ValueError, match=r"DummyVecEnv would put 2 libsumo envs in one process.*SubprocVecEnv"
    ):
        make_vec_env(n_envs=2, vec_env_cls=DummyVecEnv)


def test_in_process_vec_env_is_refused_while_another_libsumo_env_runs(env) -> None:
    env.reset(seed=0)
    with pytest.raises(ValueError, match="share one simulation"):
        make_vec_env(n_envs=1)


def test_single_env_runs_in_process_and_is_seeded() -> None:
    firsts = []
    for _ in range(2):
        venv = make_vec_env(n_envs=1, seed=3)
        try:
            assert isinstance(venv, DummyVecEnv)
            obs = venv.reset()
            assert obs.shape == (1, 26) and obs.dtype == np.float32
            obs, rewards, _dones, infos = venv.step(np.ones((1, 1), dtype=np.float32))
            assert rewards.shape == (1,) and rewards[0] == pytest.approx(infos[0]["speed"] / 15.0)
            firsts.append(obs)
        finally:
            venv.close()
    np.testing.assert_array_equal(firsts[0], firsts[1])


def test_traci_envs_may_share_a_process() -> None:
    venv = make_vec_env(n_envs=2, seed=0, vec_env_cls=DummyVecEnv, env_kwargs={"backend": "traci"})
    try:
        obs = venv.reset()
        assert obs.shape == (2, 26)
        assert not np.array_equal(obs[0], obs[1])  # two simulations, seeded 0 and 1
    finally:
        venv.close()


def test_subproc_vec_env_runs_two_libsumo_envs() -> None:
    t0 = time.perf_counter()
    venv = make_vec_env(n_envs=2, seed=0)
    try:
        assert isinstance(venv, SubprocVecEnv)
        obs = venv.reset()
        assert obs.shape == (2, 26) and obs.dtype == np.float32
        low, high = observation.bounds("paper", 3)
        for _ in range(3):
            obs, rewards, _dones, infos = venv.step(np.ones((2, 1), dtype=np.float32))
            assert obs.shape == (2, 26)
            assert np.all(obs >= low) and np.all(obs <= high)
            assert rewards.shape == (2,)
        assert [i["step"] for i in infos] == [3, 3]
        assert not np.array_equal(obs[0], obs[1])  # each subprocess has its own simulation
    finally:
        venv.close()
    assert time.perf_counter() - t0 < 60


def _rollout(venv: SubprocVecEnv, steps: int) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    venv.seed(0)
    out = [venv.reset()]
    for _ in range(steps):
        obs, rewards, dones, _infos = venv.step(rng.uniform(-1, 1, (venv.num_envs, 1)).astype(np.float32))
        out += [obs, rewards, dones]
    return out


def test_polling_workers_drive_the_same_episodes_as_sb3s() -> None:
    """Only how a worker waits differs: 80 steps of two seeded envs, episode ends and resets included."""
    runs = []
    for cls in (SubprocVecEnv, SpinningSubprocVecEnv):
        venv = make_vec_env(n_envs=2, vec_env_cls=cls)
        try:
            runs.append(_rollout(venv, 80))
        finally:
            venv.close()
    assert any(d.any() for d in runs[0][3::3])  # some episode ended (and its env reset) in the window
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads a worker's CPU time from /proc")
def test_an_idle_polling_worker_stops_polling_and_sleeps() -> None:
    venv = SpinningSubprocVecEnv([partial(gym.make, "CartPole-v1")], spin_s=0.05)
    try:
        venv.reset()
        pid = venv.processes[0].pid
        time.sleep(0.2)  # past its polling window
        before = _cpu_seconds(pid)
        time.sleep(1.0)
        assert _cpu_seconds(pid) - before < 0.1  # blocked on its pipe, not spinning
    finally:
        venv.close()
