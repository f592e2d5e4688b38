"""Recorded seeded episodes: the contract that env changes must keep (``tests/envs/test_seeded_episodes.py``).

A fixture is a list of *runs*; a run is one env (its config) and a sequence of episodes, each started by
``reset(seed=s)`` or, with ``seed`` None, by an unseeded ``reset()`` continuing the env's generator. For
every episode the fixture holds the actions that were played (from a scripted policy when recorded) and
everything the env returned: each observation, reward, ``terminated``/``truncated`` flag and info, plus
digests of what the public inspection methods (``lane_approaches``, ``vehicle_positions``) reported after
each step. Replaying the recorded actions must reproduce all of it exactly.

Regenerate (only when a change of the episodes is intended, and say so in the commit)::

    python tests/envs/episode_fixture.py tests/envs/data/seeded_episodes.npz

It uses only the env's public API, so it runs on any revision of the env.
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

#: (env config overrides, [(seed or None, policy), ...]); policies: "go", "random", "gap", "brake-go".
RUNS: list[tuple[dict[str, Any], list[tuple[int | None, str]]]] = [
    ({}, [(0, "random"), (3, "go"), (6, "go"), (1, "go"), (16, "go"), (3, "brake-go")]),
    ({"observation": "extended2"}, [(3, "gap"), (7, "gap"), (11, "gap"), (4, "random")]),
    ({"observation": "extended"}, [(8, "random"), (None, "random"), (None, "go")]),
    ({"observation": "extended2", "scenario": "yield"}, [(0, "gap"), (2, "go"), (3, "go"), (4, "random")]),
    ({"scenario": "flow2"}, [(2, "random"), (8, "go"), (9, "go")]),
    ({"max_steps": 80}, [(0, "go")]),
]

FIXTURE = Path(__file__).parent / "data" / "seeded_episodes.npz"


def _digest(values: list[Any]) -> str:
    return hashlib.sha256(repr(values).encode()).hexdigest()[:16]


def _inspect(base: Any) -> tuple[Any, Any]:
    lanes = [[(a.distance, a.speed, a.length) for a in cars] for cars in base.lane_approaches()]
    positions = sorted((vid, tuple(float(c) for c in xy)) for vid, xy in base.vehicle_positions().items())
    return lanes, positions


def _policy(name: str, env: Any, seed: int | None, episode: int) -> Callable[[np.ndarray, int], Any]:
    if name == "go":
        return lambda _obs, _t: np.ones(1, dtype=np.float32)
    if name == "brake-go":  # wait near the start, then go: meets different traffic at the junction
        return lambda _obs, t: np.full(1, -1.0 if t < 6 else 1.0, dtype=np.float32)
    if name == "random":
        rng = np.random.default_rng(1000 + (seed if seed is not None else 500 + episode))
        return lambda _obs, _t: rng.uniform(-1.0, 1.0, size=1).astype(np.float32)
    if name == "gap":
        from robustdrive.envs.drivers import GapAcceptingDriver

        driver = GapAcceptingDriver.for_env(env)
        return lambda obs, _t: np.asarray(driver.act(obs), dtype=np.float32).reshape(1)
    raise ValueError(f"unknown policy {name!r}")


def play(
    env: Any, seed: int | None, act: Callable[[np.ndarray, int], Any], actions: np.ndarray | None = None
) -> dict[str, Any]:
    """One episode: with ``actions`` replay them, else act with ``act``; return everything it returned."""
    obs, info = env.reset(seed=seed)
    base = env.unwrapped
    out: dict[str, Any] = {"obs": [obs], "actions": [], "rewards": [], "terminated": [], "truncated": []}
    out["infos"] = [info]
    inspected = [_inspect(base)]
    t = 0
    while True:
        action = actions[t] if actions is not None else act(obs, t)
        obs, reward, terminated, truncated, info = env.step(action)
        out["obs"].append(obs)
        out["actions"].append(np.asarray(action, dtype=np.float32).reshape(1))
        out["rewards"].append(float(reward))
        out["terminated"].append(bool(terminated))
        out["truncated"].append(bool(truncated))
        out["infos"].append(info)
        inspected.append(_inspect(base))
        t += 1
        if terminated or truncated:
            break
    out["lanes_digest"] = _digest([lanes for lanes, _ in inspected])
    out["positions_digest"] = _digest([pos for _, pos in inspected])
    return out


def record() -> tuple[list[dict[str, Any]], dict[str, np.ndarray]]:
    """Play every run with its scripted policies; return the metadata and the arrays."""
    from robustdrive.envs import LeftTurnEnv

    meta: list[dict[str, Any]] = []
    arrays: dict[str, np.ndarray] = {}
    for r, (config, episodes) in enumerate(RUNS):
        env = LeftTurnEnv(**config)
        try:
            for e, (seed, policy) in enumerate(episodes):
                if policy == "gap" and not env.conflict_zones:
                    env.reset(seed=seed)  # the privileged driver reads the geometry of a started SUMO
                ep = play(env, seed, _policy(policy, env, seed, e))
                key = f"r{r}e{e}"
                arrays[f"{key}_obs"] = np.stack(ep["obs"]).astype(np.float32)
                arrays[f"{key}_actions"] = np.stack(ep["actions"]).astype(np.float32)
                fields = ("rewards", "terminated", "truncated", "infos", "lanes_digest", "positions_digest")
                meta.append(
                    {"run": r, "episode": e, "key": key, "config": config, "seed": seed, "policy": policy}
                    | {f: ep[f] for f in fields}
                )
        finally:
            env.close()
    return meta, arrays


def write(path: Path) -> None:
    """Record the fixture and write it to ``path`` (compressed npz with the metadata as JSON)."""
    meta, arrays = record()
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, meta=np.array(json.dumps(meta)), **arrays)  # type: ignore[arg-type]


def load(path: Path = FIXTURE) -> tuple[list[dict[str, Any]], dict[str, np.ndarray]]:
    """The fixture's metadata and arrays."""
    with np.load(path) as data:
        meta = json.loads(str(data["meta"]))
        arrays = {k: data[k] for k in data.files if k != "meta"}
    return meta, arrays


if __name__ == "__main__":
    import os
    import tempfile

    os.environ.setdefault("ROBUSTDRIVE_CACHE", tempfile.mkdtemp(prefix="robustdrive-fixture-"))
    write(Path(sys.argv[1]) if len(sys.argv) > 1 else FIXTURE)
    for m in load(Path(sys.argv[1]) if len(sys.argv) > 1 else FIXTURE)[0]:
        last = m["infos"][-1]
        print(
            m["key"], m["config"], m["seed"], m["policy"], len(m["rewards"]), "steps",
            last["collision_source"], "success" if last["success"] else "", f"t={last['sim_time']:.1f}",
        )  # fmt: skip
