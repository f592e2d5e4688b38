"""Env throughput: how many decisions per second ``robustdrive/LeftTurn-v0`` delivers, against its bounds.

A benchmark script, not a test: it prints measured figures and ratios against the issue's targets
(>= 3,000 env-steps/s in one process, >= 0.8x a bare libsumo loop doing the same SUMO work, >= 100x
highway-env's ``intersection-v0``) and reports whether each is met; it never fails on a missed target.

What it runs, each measurement in its own fresh process (``forkserver``, with the imports preloaded
in the server but no SUMO started there), because libsumo holds one simulation per process and a
fresh process keeps one measurement from warming the next:

1. LeftTurn-v0 (libsumo) with uniform random actions in [-1, 1]: seeded resets (``reset(seed=i)`` for
   episode i) as a cold pass, which builds the warmed-up SUMO states the env caches on disk; unseeded
   resets (``reset()`` continues the traffic stream) for a fixed time; then the timed warm pass over
   the cold pass's seeds (the steady state). Once in one process, once in two concurrent processes
   (total steps/s).
2. A bare libsumo loop in the same process as (1), alternating with the warm pass: the same files, SUMO
   args, seeds, cached states, ego insertion, sub-steps, subscriptions and per-sub-step reads, and the
   same action sequence and episode lengths as the warm pass, without the env's Python logic.
3. LeftTurn-v0 with ``backend="traci"`` (seeded resets, states already cached).
4. highway-env ``intersection-v0`` with random meta-actions and seeded resets, the pure-Python peer.

Each measurement group uses a fresh state cache (a temporary ``ROBUSTDRIVE_CACHE``, removed at the end)
so that the cold pass really is cold. Usage::

    python bench/env_throughput.py            # full run, about 3-4 minutes on 2 cores
    python bench/env_throughput.py --quick    # about 30-40 s, noisier
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import multiprocessing as mp
import os
import platform
import queue
import shutil
import sys
import tempfile
import time
import traceback
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: The issue's targets.
TARGET_STEPS = 3000.0
TARGET_BARE_RATIO = 0.8
TARGET_HIGHWAY_RATIO = 100.0

ENV_ID = "robustdrive/LeftTurn-v0"
HIGHWAY_ID = "intersection-v0"
#: Seeds of the untimed first reset of a process (starts SUMO, builds the scenario files), outside any pass.
FIRST_RESET_SEED = 10**6


# ---------------------------------------------------------------------------------------------- workers
def _worker_setup(cache_dir: str | None) -> None:
    """Per-process setup: one thread for numpy/torch (none of this should need more), quiet warnings."""
    if cache_dir is not None:
        os.environ["ROBUSTDRIVE_CACHE"] = cache_dir
    import robustdrive  # noqa: F401  (registers the env ids; pulls in torch through stable-baselines3)

    # gymnasium's "v0 is out of date" and similar noise; after the import, as gymnasium sets its own filter.
    warnings.filterwarnings("ignore")
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _run_episode(env: Any, seed: int | None, action_rng: Any) -> tuple[int, dict[str, Any]]:
    """One episode with uniform random actions; return its decisions and what the bare loop replays."""
    import numpy as np

    _, info = env.reset(seed=seed)
    t_reset = info["sim_time"]
    sumo_seed = info["sumo_seed"]
    steps = 0
    while True:
        action = action_rng.uniform(-1.0, 1.0, size=(1,)).astype(np.float32)
        _, _, terminated, truncated, info = env.step(action)
        steps += 1
        if terminated or truncated:
            break
    record = {
        "seed": seed,
        "sumo_seed": sumo_seed,
        "decisions": steps,
        "sim_from": t_reset,
        "sim_to": info["sim_time"],
        "speed": info["speed"],
        "collision": info["collision"],
    }
    return steps, record


def _seeded_pass(env: Any, seeds: list[int], action_seed: int) -> dict[str, Any]:
    """Run one episode per seed; return steps, seconds and the episode records."""
    import numpy as np

    action_rng = np.random.default_rng(action_seed)
    steps = 0
    records = []
    c0, t0 = time.process_time(), time.perf_counter()
    for seed in seeds:
        n, rec = _run_episode(env, seed, action_rng)
        steps += n
        records.append(rec)
    t1, c1 = time.perf_counter(), time.process_time()
    return {
        "steps": steps,
        "episodes": len(seeds),
        "seconds": t1 - t0,
        "cpu": c1 - c0,
        "start": t0,
        "end": t1,
        "records": records,
    }


def _unseeded_pass(env: Any, seconds: float, action_seed: int) -> dict[str, Any]:
    """Run whole episodes with ``reset()`` (continuing the traffic) until ``seconds`` have passed."""
    import numpy as np

    action_rng = np.random.default_rng(action_seed)
    steps = episodes = 0
    c0, t0 = time.process_time(), time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        n, _ = _run_episode(env, None, action_rng)
        steps += n
        episodes += 1
    t1, c1 = time.perf_counter(), time.process_time()
    return {"steps": steps, "episodes": episodes, "seconds": t1 - t0, "cpu": c1 - c0, "start": t0, "end": t1}


def _wait(barrier: Any) -> None:
    """Line the concurrent processes up before a timed phase (no-op for a single process)."""
    if barrier is not None:
        barrier.wait()


def env_worker(
    seeds: list[int],
    unseeded_seconds: float,
    cache_dir: str,
    action_seed: int,
    barrier: Any = None,
    bare: bool = False,
    rounds: int = 1,
) -> dict[str, Any]:
    """LeftTurn-v0 (libsumo): cold seeded pass, unseeded pass, warm seeded pass (+ the bare loop).

    With ``bare``, the warm pass and the bare loop alternate in ``rounds`` chunks of the seeds (env
    chunk, close the env, bare loop over the same episodes, reopen the env untimed), so that load from
    elsewhere on the machine hits both about equally.
    """
    _worker_setup(cache_dir)
    import gymnasium as gym

    env = gym.make(ENV_ID)
    first_reset = FIRST_RESET_SEED + seeds[0]
    env.reset(seed=first_reset)  # starts SUMO and builds the scenario files, untimed
    out: dict[str, Any] = {}
    _wait(barrier)
    out["cold"] = _seeded_pass(env, seeds, action_seed)
    _wait(barrier)
    out["unseeded"] = _unseeded_pass(env, unseeded_seconds, action_seed + 1)
    _wait(barrier)
    if not bare:
        out["warm"] = _seeded_pass(env, seeds, action_seed)
        env.close()
        out["cold"].pop("records")
        out["warm"].pop("records")
        return out
    inner = env.unwrapped
    context = {
        "files": inner._files,
        "args": inner._sumo_args(0),
        "pool": inner.scenario.state_pool_size,
        "window": inner.scenario.state_offset_window,
        "dt": inner.dt,
        "substeps": inner.config.substeps,
        "beta": inner.beta,
        "v_max": inner.v_max,
        "lanes": inner.scenario.lanes,
        "depart_pos": inner._depart_pos,
    }
    size = -(-len(seeds) // max(1, rounds))
    warm_parts, bare_parts = [], []
    for i in range(0, len(seeds), size):
        chunk_seed = action_seed + 7919 * (i + 1)
        warm_parts.append(_seeded_pass(env, seeds[i : i + size], chunk_seed))
        env.close()
        bare_parts.append(bare_loop(context, warm_parts[-1].pop("records"), chunk_seed))
        env.reset(seed=first_reset)  # restarts SUMO, untimed
    env.close()
    out["cold"].pop("records")
    out["warm"] = _merge(warm_parts)
    out["bare"] = _merge(bare_parts)
    return out


def _merge(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """Sum sequential parts of one measurement (counts and timed seconds)."""
    merged: dict[str, Any] = {"parts": len(parts)}
    for key in parts[0]:
        if isinstance(parts[0][key], (int, float)) and key not in ("start", "end"):
            merged[key] = sum(p[key] for p in parts)
    merged["start"], merged["end"] = parts[0]["start"], parts[-1]["end"]
    return merged


def bare_loop(ctx: dict[str, Any], records: list[dict[str, Any]], action_seed: int) -> dict[str, Any]:
    """The env's SUMO work with libsumo directly: the floor the env's Python logic adds to.

    Mirrors ``LeftTurnEnv._load``, ``_insert_ego``, ``_simulate`` and ``_collision`` minus the
    footprint test and the observation. Each episode replays one warm-pass episode: the same seed (so
    the same state, SUMO seed and extra wait, drawn from gymnasium's seeded generator as the env does),
    the same actions, and exactly as many sub-steps as the env simulated after inserting the ego.
    """
    import libsumo
    import numpy as np
    from gymnasium.utils import seeding

    from robustdrive.envs import observation, sumo
    from robustdrive.envs.scenario import EGO_ID, EGO_ROUTE, EGO_TYPE

    tc = libsumo.constants
    args = list(ctx["args"])
    seed_at = args.index("--seed") + 1
    states = ctx["files"].states
    dt, substeps, beta, v_max = ctx["dt"], ctx["substeps"], ctx["beta"], ctx["v_max"]
    offsets = max(1, round(ctx["window"] / dt))
    depart_lane, depart_pos = str(ctx["lanes"] - 1), f"{ctx['depart_pos']:.3f}"
    common = [tc.VAR_POSITION, tc.VAR_ANGLE, tc.VAR_SPEED]
    ego_vars = [*common, tc.VAR_ROAD_ID, tc.VAR_LANEPOSITION, tc.VAR_DISTANCE]
    near_vars = [*common, tc.VAR_LANE_ID, tc.VAR_LANEPOSITION, tc.VAR_TYPE]
    vehicle, simulation, step = libsumo.vehicle, libsumo.simulation, libsumo.simulationStep
    plan = [(r["seed"], round((r["sim_to"] - r["sim_from"]) / dt)) for r in records]

    libsumo.start([sumo.binary("sumo"), *args])  # the env's first start is outside its timed passes too
    action_rng = np.random.default_rng(action_seed)
    got: list[tuple[int, int, float]] = []
    decisions = sim_steps = 0
    reset_s = 0.0
    c0, t0 = time.process_time(), time.perf_counter()
    for seed, total in plan:
        r0 = time.perf_counter()
        rng, _ = seeding.np_random(seed)  # what gymnasium's Env.reset(seed=...) sets up
        k = int(rng.integers(0, ctx["pool"]))
        sumo_seed = int(rng.integers(0, 2**31 - 1))
        args[seed_at] = str(sumo_seed)
        libsumo.load(args)
        simulation.loadState(str(states / f"warm_{k}.sbx"))
        for _ in range(int(rng.integers(0, offsets))):
            step()
        vehicle.add(
            EGO_ID, EGO_ROUTE, typeID=EGO_TYPE, depart="now", departLane=depart_lane,
            departPos=depart_pos, departSpeed="0",
        )  # fmt: skip
        for _ in range(100):
            step()
            if EGO_ID in vehicle.getIDList():
                break
        vehicle.setSpeedMode(EGO_ID, 0)
        vehicle.setLaneChangeMode(EGO_ID, 0)
        vehicle.setSpeed(EGO_ID, 0.0)
        vehicle.subscribe(EGO_ID, ego_vars)
        vehicle.subscribeContext(EGO_ID, tc.CMD_GET_VEHICLE_VARIABLE, observation.SENSOR_RANGE, near_vars)
        step()
        if simulation.getCollidingVehiclesNumber() > 0:
            simulation.getCollisions()
        ego = vehicle.getSubscriptionResults(EGO_ID)
        vehicle.getContextSubscriptionResults(EGO_ID)
        reset_s += time.perf_counter() - r0
        speed_cmd = 0.0
        done = 0
        while done < total:
            accel = float(action_rng.uniform(-1.0, 1.0, size=(1,)).astype(np.float32)[0])
            decisions += 1
            for _ in range(min(substeps, total - done)):
                speed_cmd = min(max(speed_cmd + accel * beta * dt, 0.0), v_max)
                vehicle.setSpeed(EGO_ID, speed_cmd)
                step()
                if simulation.getCollidingVehiclesNumber() > 0:
                    for c in simulation.getCollisions():
                        _ = EGO_ID in (c.collider, c.victim)
                ego = vehicle.getSubscriptionResults(EGO_ID) or ego
                vehicle.getContextSubscriptionResults(EGO_ID)
                done += 1
        sim_steps += total
        got.append((sumo_seed, total, float(ego.get(tc.VAR_SPEED, 0.0)) if ego else 0.0))
    t1, c1 = time.perf_counter(), time.process_time()
    libsumo.close()
    # Same work? The SUMO seeds and sub-step counts must match; final speeds must match where the env's
    # episode ran to truncation (its reported speed is then the last sub-step's, like the bare loop's).
    same = sum(
        g[0] == r["sumo_seed"]
        and (r["collision"] or abs(g[2] - r["speed"]) < 1e-6)
        and g[1] == round((r["sim_to"] - r["sim_from"]) / dt)
        for g, r in zip(got, records, strict=True)
    )
    return {
        "steps": decisions,
        "episodes": len(plan),
        "seconds": t1 - t0,
        "cpu": c1 - c0,
        "start": t0,
        "end": t1,
        "reset_s": reset_s,
        "sim_steps": sim_steps,
        "reproduced": same,
    }


def traci_worker(seeds: list[int], seconds: float, cache_dir: str, action_seed: int) -> dict[str, Any]:
    """LeftTurn-v0 over traci, seeded resets cycling over seeds whose states are already cached."""
    _worker_setup(cache_dir)
    import gymnasium as gym
    import numpy as np

    env = gym.make(ENV_ID, backend="traci")
    with contextlib.redirect_stdout(io.StringIO()):  # traci prints every connection retry
        env.reset(seed=seeds[0])  # starts the SUMO server, untimed
    action_rng = np.random.default_rng(action_seed)
    steps = episodes = 0
    c0, t0 = time.process_time(), time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        n, _ = _run_episode(env, seeds[episodes % len(seeds)], action_rng)
        steps += n
        episodes += 1
    t1, c1 = time.perf_counter(), time.process_time()
    env.close()
    return {"steps": steps, "episodes": episodes, "seconds": t1 - t0, "cpu": c1 - c0, "start": t0, "end": t1}


def highway_worker(seconds: float, action_seed: int) -> dict[str, Any]:
    """highway-env intersection-v0 with random meta-actions and reset(seed=episode index)."""
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers intersection-v0)

    _worker_setup(None)

    env = gym.make(HIGHWAY_ID)
    env.action_space.seed(action_seed)
    env.reset(seed=FIRST_RESET_SEED)  # first-call setup, untimed
    steps = episodes = 0
    c0, t0 = time.process_time(), time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        env.reset(seed=episodes)
        episodes += 1
        while True:
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            steps += 1
            if terminated or truncated:
                break
    t1, c1 = time.perf_counter(), time.process_time()
    env.close()
    return {"steps": steps, "episodes": episodes, "seconds": t1 - t0, "cpu": c1 - c0, "start": t0, "end": t1}


def _child(fn: Callable[..., dict[str, Any]], kwargs: dict[str, Any], results: Any, index: int) -> None:
    """Process entry point: run one worker and send back its result or its traceback."""
    try:
        results.put((index, True, fn(**kwargs)))
    except BaseException:
        results.put((index, False, traceback.format_exc()))


def run_processes(
    fn: Callable[..., dict[str, Any]], kwargs_list: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    """Run ``fn`` once per kwargs, concurrently, each in a fresh process (libsumo: one simulation each).

    Concurrent processes share a barrier (keyword ``barrier``) when ``fn`` takes one, so their timed
    phases overlap.
    """
    ctx = mp.get_context("forkserver")
    # Import once in the server rather than in every worker (torch comes in through stable-baselines3).
    # No SUMO runs there: robustdrive imports libsumo only when a simulation starts.
    ctx.set_forkserver_preload(["robustdrive", "highway_env"])
    results = ctx.Queue()
    barrier = ctx.Barrier(len(kwargs_list)) if len(kwargs_list) > 1 else None
    procs = []
    for i, kwargs in enumerate(kwargs_list):
        if barrier is not None:
            kwargs = {**kwargs, "barrier": barrier}
        p = ctx.Process(target=_child, args=(fn, kwargs, results, i))
        p.start()
        procs.append(p)
    out: list[Any] = [None] * len(procs)
    failures = []
    for _ in procs:
        while True:
            try:
                index, ok, value = results.get(timeout=5)
                break
            except queue.Empty:
                if not any(p.is_alive() for p in procs):
                    raise RuntimeError(f"{fn.__name__}: a worker died without reporting") from None
        if not ok:
            failures.append(value)
            if barrier is not None:
                barrier.abort()  # release the other workers instead of leaving them waiting
        out[index] = value
    for p in procs:
        p.join()
    if failures:
        raise RuntimeError(f"{fn.__name__} failed:\n" + "\n".join(failures))
    return out


# ---------------------------------------------------------------------------------------------- report
def rate(parts: list[dict[str, Any]]) -> float:
    """Steps/s: of one measurement, its steps over its timed seconds; of concurrent ones, all their
    steps over the span from the first start to the last end (the slower process counts fully)."""
    if len(parts) == 1:
        return parts[0]["steps"] / parts[0]["seconds"]
    span = max(p["end"] for p in parts) - min(p["start"] for p in parts)
    return sum(p["steps"] for p in parts) / span


def busy_share(seconds: float = 1.0) -> float:
    """Fraction of all cores busy over ``seconds`` (from /proc/stat), sampled while this script idles."""

    def sample() -> tuple[int, int]:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
        return sum(fields), fields[3] + fields[4]  # total, idle + iowait

    total0, idle0 = sample()
    time.sleep(seconds)
    total1, idle1 = sample()
    return 1.0 - (idle1 - idle0) / max(1, total1 - total0)


def cpu_share(parts: list[dict[str, Any]]) -> float:
    """Mean over processes of CPU seconds per wall second: how much of a core each one really got."""
    return sum(p["cpu"] / p["seconds"] for p in parts) / len(parts)


def machine() -> dict[str, str]:
    """The machine and versions the figures belong to."""
    import gymnasium
    import numpy

    from robustdrive.envs import sumo

    model = "unknown"
    with open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    try:
        from importlib.metadata import version

        highway = version("highway-env")
    except Exception:
        highway = "not installed"
    return {
        "nproc": str(len(os.sched_getaffinity(0))),
        "cpu": model,
        "python": platform.python_version(),
        "sumo": sumo.version(),
        "gymnasium": gymnasium.__version__,
        "highway-env": highway,
        "numpy": numpy.__version__,
        "platform": platform.platform(),
    }


def fmt_rate(x: float) -> str:
    """Steps/s with sensible precision."""
    return f"{x:,.0f}" if x >= 100 else f"{x:,.1f}"


def table(rows: list[tuple[str, str, str, str, str]]) -> str:
    """A plain-text table (also valid Markdown)."""
    head = ("name", "steps/s", "ratio", "target", "met?")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(5)]
    lines = ["| " + " | ".join(c.ljust(w) for c, w in zip(head, widths, strict=True)) + " |"]
    lines.append("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    lines += ["| " + " | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) + " |" for r in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run every measurement, print the machine, the table and the details."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add = parser.add_argument
    add("--quick", action="store_true", help="a ~30-40 s run (fewer episodes, shorter phases)")
    add("--episodes", type=int, help="seeded episodes per process and pass (default 200; quick 15)")
    add("--unseeded-seconds", type=float, help="unseeded phase per process, s (default 15; quick 3)")
    add("--traci-seconds", type=float, help="traci backend phase, s (default 15; quick 3)")
    add("--highway-seconds", type=float, help="highway-env phase, s (default 20; quick 5)")
    add("--rounds", type=int, help="env/bare alternations in the 1-process warm pass (default 4; quick 2)")
    add("--procs", type=int, default=2, help="concurrent processes of the multi-process rows")
    add("--cache-dir", type=Path, help="state cache root (default: a fresh temporary one)")
    add("--seed", type=int, default=0, help="seed of the random actions")
    add("--json", type=Path, help="also write the raw figures here")
    a = parser.parse_args(argv)
    quick = a.quick
    episodes = a.episodes or (15 if quick else 200)
    unseeded_s = a.unseeded_seconds or (3.0 if quick else 15.0)
    traci_s = a.traci_seconds or (3.0 if quick else 15.0)
    highway_s = a.highway_seconds or (5.0 if quick else 20.0)
    rounds = a.rounds or (2 if quick else 4)

    os.environ["OMP_NUM_THREADS"] = "1"  # inherited by the workers
    os.environ["MKL_NUM_THREADS"] = "1"
    info = machine()
    warnings.filterwarnings("ignore")
    print(f"machine: {info['nproc']} cores, {info['cpu']} ({info['platform']})")
    print(
        f"versions: python {info['python']}, SUMO {info['sumo']}, gymnasium {info['gymnasium']}, "
        f"highway-env {info['highway-env']}, numpy {info['numpy']}"
    )
    load0 = os.getloadavg()
    busy = busy_share()
    print(
        f"at start: load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}; "
        f"other processes used {busy:.0%} of the cores over 1 s"
    )
    if busy > 0.1:
        print("WARNING: the machine is busy; the figures will be lower and noisier than on an idle one")
    print(
        f"settings: {episodes} seeded episodes per process and pass, unseeded {unseeded_s:g} s, "
        f"traci {traci_s:g} s, highway-env {highway_s:g} s, {a.procs} concurrent processes",
        flush=True,
    )

    root = a.cache_dir or Path(tempfile.mkdtemp(prefix="robustdrive-bench-"))
    wall0 = time.perf_counter()
    last = [wall0]

    def stage(name: str) -> None:
        now = time.perf_counter()
        if now - last[0] > 0.5:
            print(f"      ({now - last[0]:.0f} s)", flush=True)
        last[0] = now
        if name:
            print(f"{name} ...", flush=True)

    try:
        one_cache, many_cache = str(root / "one-proc"), str(root / "multi-proc")
        seeds = list(range(episodes))
        stage("[1/4] LeftTurn-v0 in 1 process (cold, unseeded, warm) + bare libsumo loop")
        (one,) = run_processes(
            env_worker,
            [{"seeds": seeds, "unseeded_seconds": unseeded_s, "cache_dir": one_cache, "action_seed": a.seed,
              "bare": True, "rounds": rounds}],
        )  # fmt: skip
        stage(f"[2/4] LeftTurn-v0 in {a.procs} concurrent processes")
        many = run_processes(
            env_worker,
            [{"seeds": [r * episodes + s for s in seeds], "unseeded_seconds": unseeded_s,
              "cache_dir": many_cache, "action_seed": a.seed + 1000 * r}
             for r in range(a.procs)],
        )  # fmt: skip
        stage("[3/4] LeftTurn-v0 with backend='traci'")
        traci_kwargs = {"seeds": seeds, "seconds": traci_s, "cache_dir": one_cache, "action_seed": a.seed}
        (tr,) = run_processes(traci_worker, [traci_kwargs])
        stage("[4/4] highway-env intersection-v0")
        (hw,) = run_processes(highway_worker, [{"seconds": highway_s, "action_seed": a.seed}])
        stage("")
    finally:
        if a.cache_dir is None:
            shutil.rmtree(root, ignore_errors=True)
    wall = time.perf_counter() - wall0

    r = {
        "cold": rate([one["cold"]]),
        "warm": rate([one["warm"]]),
        "unseeded": rate([one["unseeded"]]),
        "many_cold": rate([m["cold"] for m in many]),
        "many_warm": rate([m["warm"] for m in many]),
        "many_unseeded": rate([m["unseeded"] for m in many]),
        "bare": rate([one["bare"]]),
        "traci": rate([tr]),
        "highway": rate([hw]),
    }
    bare_ratio = r["warm"] / r["bare"]
    hw_ratio = r["warm"] / r["highway"]
    n = a.procs

    def met(ok: bool) -> str:
        return "yes" if ok else "NO"

    rows = [
        ("LeftTurn-v0, 1 proc, seeded, cold pass", fmt_rate(r["cold"]), f"{r['cold'] / r['warm']:.2f}x warm",
         "-", "-"),
        ("LeftTurn-v0, 1 proc, seeded (warm)", fmt_rate(r["warm"]), "-", f">= {TARGET_STEPS:,.0f}",
         met(r["warm"] >= TARGET_STEPS)),
        ("LeftTurn-v0, 1 proc, unseeded", fmt_rate(r["unseeded"]), f"{r['unseeded'] / r['warm']:.2f}x seeded",
         "-", "-"),
        (f"LeftTurn-v0, {n} procs total, seeded, cold", fmt_rate(r["many_cold"]),
         f"{r['many_cold'] / r['cold']:.2f}x 1 proc", "-", "-"),
        (f"LeftTurn-v0, {n} procs total, seeded (warm)", fmt_rate(r["many_warm"]),
         f"{r['many_warm'] / r['warm']:.2f}x 1 proc", "-", "-"),
        (f"LeftTurn-v0, {n} procs total, unseeded", fmt_rate(r["many_unseeded"]),
         f"{r['many_unseeded'] / r['unseeded']:.2f}x 1 proc", "-", "-"),
        ("bare libsumo loop, 1 proc, seeded", fmt_rate(r["bare"]), f"{bare_ratio:.2f} env/bare",
         f">= {TARGET_BARE_RATIO}", met(bare_ratio >= TARGET_BARE_RATIO)),
        ("LeftTurn-v0, backend=traci, seeded", fmt_rate(r["traci"]), f"{r['traci'] / r['warm']:.2f}x libsumo",
         "-", "-"),
        (f"highway-env {HIGHWAY_ID}, seeded", fmt_rate(r["highway"]), f"{hw_ratio:.1f}x LeftTurn/highway",
         f">= {TARGET_HIGHWAY_RATIO:.0f}x", met(hw_ratio >= TARGET_HIGHWAY_RATIO)),
    ]  # fmt: skip
    print()
    print(table(rows))
    print()

    bare = one["bare"]
    bare_s = bare["seconds"]
    warm_s = one["warm"]["seconds"]
    warm = one["warm"]
    per_sub = (bare_s - bare["reset_s"]) / bare["sim_steps"] * 1e6
    print("details:")
    print(
        f"  1 proc warm pass: {warm['steps']} steps in {warm['episodes']} episodes, {warm_s:.1f} s "
        f"({warm_s / warm['steps'] * 1e3:.2f} ms per env step incl. resets)"
    )
    print(
        f"  bare loop ({bare['parts']} rounds alternating with the warm pass): {bare['steps']} decisions, "
        f"{bare['sim_steps']} ego sub-steps in {bare_s:.1f} s "
        f"({bare_s / bare['steps'] * 1e3:.2f} ms per decision incl. resets; resets "
        f"{bare['reset_s'] / bare_s:.0%} of the time; decision phase {per_sub:.0f} us per sub-step)"
    )
    print(
        f"  bare loop reproduced {bare['reproduced']}/{bare['episodes']} env episodes "
        "(SUMO seed, sub-steps, final ego speed)"
    )
    extra_ms = (warm_s - bare_s) / warm["steps"] * 1e3
    print(f"  env Python logic: {extra_ms:+.2f} ms per env step over the bare loop")
    for name, part in (("traci", tr), ("highway-env", hw)):
        print(f"  {name}: {part['steps']} steps in {part['episodes']} episodes, {part['seconds']:.1f} s")
    shares = [
        ("1 proc cold", [one["cold"]]), ("1 proc unseeded", [one["unseeded"]]),
        ("1 proc warm", [warm]), ("bare", [bare]), (f"{n} procs cold", [m["cold"] for m in many]),
        (f"{n} procs unseeded", [m["unseeded"] for m in many]),
        (f"{n} procs warm", [m["warm"] for m in many]), ("highway-env", [hw]),
    ]  # fmt: skip
    print(
        "  CPU share of the timed phases (process CPU s / wall s per process; well under 1.0 means "
        "other load took the cores):\n    "
        + ", ".join(f"{name} {cpu_share(parts):.2f}" for name, parts in shares)
    )
    load1 = os.getloadavg()
    print(f"  load average at end: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}; wall time {wall:.0f} s")

    if a.json is not None:
        raw = {
            "machine": info, "rates": r, "bare_ratio": bare_ratio, "highway_ratio": hw_ratio,
            "one_proc": one, "multi_proc": many, "traci": tr, "highway": hw, "wall_s": wall,
        }  # fmt: skip
        a.json.write_text(json.dumps(raw, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
