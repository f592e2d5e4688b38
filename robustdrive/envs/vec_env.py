"""Vectorised envs that respect libsumo's one-simulation-per-process rule.

libsumo runs SUMO in-process and holds one simulation per process: ``DummyVecEnv`` with two libsumo
envs would silently drive one shared simulation. :func:`make_vec_env` puts each env in its own
subprocess (SB3's ``SubprocVecEnv`` with polling workers, :mod:`robustdrive.envs.subproc`) and refuses
an in-process vectoriser for more than one libsumo env.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import gymnasium as gym

from robustdrive.envs import sumo

if TYPE_CHECKING:  # stable-baselines3 pulls in torch: import it only when vectorising
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv


def _factory(
    env_id: str, rank: int, seed: int | None, kwargs: dict[str, Any]
) -> Callable[[], gym.Env[Any, Any]]:
    def make() -> gym.Env[Any, Any]:
        from stable_baselines3.common.monitor import Monitor

        import robustdrive  # noqa: F401  (registers the ids in a fresh subprocess)

        env = Monitor(gym.make(env_id, **kwargs))
        if seed is not None:
            env.reset(seed=seed + rank)
        return env

    return make


def make_vec_env(
    env_id: str = "robustdrive/LeftTurn-v0",
    n_envs: int = 1,
    seed: int | None = None,
    *,
    vec_env_cls: type[DummyVecEnv] | type[SubprocVecEnv] | None = None,
    start_method: str = "forkserver",
    env_kwargs: dict[str, Any] | None = None,
) -> VecEnv:
    """``n_envs`` envs, env ``i`` seeded with ``seed + i``, each in its own process when needed.

    One libsumo env runs in this process (``DummyVecEnv``); more run in subprocesses. Passing
    ``vec_env_cls=DummyVecEnv`` with ``n_envs > 1`` on libsumo is refused.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from robustdrive.envs.subproc import SpinningSubprocVecEnv

    kwargs = dict(env_kwargs or {})
    backend = kwargs.get("backend", "libsumo")
    if vec_env_cls is None:
        vec_env_cls = DummyVecEnv if n_envs == 1 else SpinningSubprocVecEnv
    in_process = issubclass(vec_env_cls, DummyVecEnv)
    if backend == "libsumo" and in_process and (n_envs > 1 or sumo.libsumo_in_use()):
        raise ValueError(
            f"{vec_env_cls.__name__} would put {n_envs} libsumo envs in one process, where they silently "
            "share one simulation: use SubprocVecEnv (the default for n_envs > 1) or backend='traci'"
        )
    fns = [_factory(env_id, i, seed, kwargs) for i in range(n_envs)]
    if issubclass(vec_env_cls, SubprocVecEnv):
        return vec_env_cls(fns, start_method=start_method)
    return vec_env_cls(fns)
