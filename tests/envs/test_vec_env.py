"""make_vec_env: one libsumo env per process, SubprocVecEnv for several, and the in-process guard."""

from __future__ import annotations

import time

import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from robustdrive.envs import make_vec_env, observation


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
