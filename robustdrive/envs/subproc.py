"""SB3's ``SubprocVecEnv`` with workers that poll for their next command before they block.

On the 2-core VMs this project is measured on, a worker that blocks on its pipe lets its virtual CPU
halt, and waking it costs milliseconds: with two env processes SB3's workers stepped no faster than
one env in this process (`bench/vec_env.py` measures both). A worker here polls its pipe, yielding
the core to anything runnable, for up to :data:`SPIN_S` before it blocks. Everything else is SB3's: the
same worker loop, commands and auto-reset, so every episode is the same as under ``SubprocVecEnv``.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

import gymnasium as gym
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper
from stable_baselines3.common.vec_env.subproc_vec_env import _worker

#: How long a worker polls before it blocks: longer than it waits for the other envs and the policy in
#: a step (a reset is ≈ 10-30 ms), shorter than a PPO update, during which the workers then sleep.
SPIN_S = 0.05


class SpinningConnection:
    """A pipe end whose ``recv`` polls (yielding the core) for up to ``spin_s`` before it blocks."""

    def __init__(self, conn: Connection, spin_s: float = SPIN_S) -> None:
        self.conn = conn
        self.spin_s = spin_s

    def recv(self) -> Any:
        """The next message, busy-waited for with ``sched_yield`` first so that the core stays awake."""
        if not self.conn.poll():
            end = time.perf_counter() + self.spin_s
            while not self.conn.poll() and time.perf_counter() < end:
                os.sched_yield()
        return self.conn.recv()

    def send(self, message: Any) -> None:
        """Send ``message`` on the pipe."""
        self.conn.send(message)

    def close(self) -> None:
        """Close the pipe end."""
        self.conn.close()


def _spinning_worker(
    remote: Connection, parent_remote: Connection, env_fn: CloudpickleWrapper, spin_s: float
) -> None:
    _worker(SpinningConnection(remote, spin_s), parent_remote, env_fn)  # type: ignore[arg-type]


class SpinningSubprocVecEnv(SubprocVecEnv):
    """``SubprocVecEnv`` whose workers wait by polling first (:class:`SpinningConnection`)."""

    def __init__(
        self,
        env_fns: list[Callable[[], gym.Env[Any, Any]]],
        start_method: str = "forkserver",
        spin_s: float = SPIN_S,
    ) -> None:
        self.waiting = False
        self.closed = False
        ctx = mp.get_context(start_method)
        pipes = [ctx.Pipe() for _ in env_fns]
        self.remotes = [remote for remote, _ in pipes]
        self.work_remotes = [work for _, work in pipes]
        self.processes = []
        for work_remote, remote, env_fn in zip(self.work_remotes, self.remotes, env_fns, strict=True):
            args = (work_remote, remote, CloudpickleWrapper(env_fn), spin_s)
            process = ctx.Process(target=_spinning_worker, args=args, daemon=True)  # type: ignore[attr-defined]
            process.start()
            self.processes.append(process)
            work_remote.close()
        self.remotes[0].send(("get_spaces", None))
        observation_space, action_space = self.remotes[0].recv()
        VecEnv.__init__(self, len(env_fns), observation_space, action_space)


def vectorise(env_fns: list[Callable[[], gym.Env[Any, Any]]]) -> VecEnv:
    """One env in this process, more each in a polling subprocess (libsumo holds one simulation a process)."""
    return DummyVecEnv(env_fns) if len(env_fns) == 1 else SpinningSubprocVecEnv(env_fns)
