"""Env throughput: ``robustdrive/LeftTurn-v0`` of this tree against a baseline revision, side by side.

A benchmark script, not a test: it prints measured figures and the ratios against issue 15's targets
(the env >= 2x the baseline's env-steps/s in one process, two processes >= 1.8x one, >= 50x
highway-env's ``intersection-v0``) and says whether each is met; it never fails on a missed target.

The baseline (``--baseline-rev``, by default the last commit before issue 15's env work) is extracted
with ``git archive`` into a temporary folder and imported from there (``PYTHONPATH``); this tree's env is
imported from the repository. Every measurement runs in its own fresh process (libsumo holds one
simulation per process), and the two codes alternate, so that load from elsewhere on the machine hits
both about equally:

1. warm states: one untimed pass builds the warmed-up SUMO state of every seed used below (both codes
   build and read the same files: a fresh temporary ``ROBUSTDRIVE_CACHE`` shared by the run);
2. one process: ``--rounds`` rounds, each running the baseline and this tree (in alternating order) on the
   same seeds and the same uniform random actions, with ``reset(seed=i)`` every episode. The episodes of
   both must be identical (a digest of every observation, reward and info is compared). After its
   env pass, this tree's process replays the same episodes with libsumo alone (load, state, ego, speed
   commands, nothing read back): the SUMO floor, which the env's own Python adds to;
3. ``--procs`` concurrent processes, one env each, for each code in turn: their total env-steps/s;
4. both codes with ``backend="traci"``; 5. highway-env ``intersection-v0`` (random meta-actions), if installed
   (``pip install -e '.[bench]'``).

Usage::

    python bench/env_throughput.py                 # full run, about 2 minutes on 2 cores
    python bench/env_throughput.py --quick         # about 25 s, noisier
    python bench/env_throughput.py --baseline-rev HEAD~3
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

#: The last commit before issue 15's env work: the "today's code" of the side-by-side comparison.
BASELINE_REV = "ee9456c"

#: Issue 15's targets.
TARGET_SPEEDUP = 2.0
TARGET_PROCS_SCALING = 1.8
TARGET_HIGHWAY_RATIO = 50.0

ENV_ID = "robustdrive/LeftTurn-v0"
HIGHWAY_ID = "intersection-v0"
#: Seed of the untimed first reset of a process (starts SUMO), outside every pass.
FIRST_RESET_SEED = 10**6
REPO = Path(__file__).resolve().parent.parent


# ---------------------------------------------------------------------------------------------- workers
def _setup() -> None:
    """Per-process setup: one torch thread (SB3 comes in with robustdrive), quiet warnings."""
    import robustdrive  # noqa: F401  (registers the env ids)

    warnings.filterwarnings("ignore")  # after the import: gymnasium sets its own filters
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _wait_for_go(spec: dict[str, Any]) -> None:
    """Tell the parent this process is ready and, when it runs beside others, wait for its go."""
    if spec.get("handshake"):
        print("ready", flush=True)
        sys.stdin.readline()


def _episode(env: Any, seed: int | None, rng: Any, digest: Any) -> tuple[int, dict[str, Any]]:
    """One episode with uniform random actions; its decisions and last info (the digest takes all)."""
    import numpy as np

    obs, info = env.reset(seed=seed)
    digest.update(obs.tobytes() + repr(sorted(info.items())).encode())
    steps = 0
    while True:
        action = rng.uniform(-1.0, 1.0, size=(1,)).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        digest.update(obs.tobytes() + repr((reward, terminated, truncated, sorted(info.items()))).encode())
        steps += 1
        if terminated or truncated:
            return steps, info


def _where() -> dict[str, str]:
    import robustdrive.configs

    return {
        "robustdrive": str(Path(robustdrive.__file__).parent),
        "configs": str(robustdrive.configs.__path__[0]),
    }


def work_env(spec: dict[str, Any]) -> dict[str, Any]:
    """Seeded episodes with random actions (and, with ``floor``, the SUMO floor of the same episodes)."""
    _setup()
    import gymnasium as gym
    import numpy as np

    env = gym.make(ENV_ID)
    env.reset(seed=FIRST_RESET_SEED)  # starts SUMO, untimed
    rng = np.random.default_rng(spec["action_seed"])
    digest = hashlib.sha256()
    episodes = []
    _wait_for_go(spec)
    c0, t0 = time.process_time(), time.perf_counter()
    steps = 0
    for seed in spec["seeds"]:
        n, last = _episode(env, seed, rng, digest)
        steps += n
        if spec.get("floor"):
            base = env.unwrapped
            episodes.append((base._episode, list(base._commands), last["collision_source"]))
    t1, c1 = time.perf_counter(), time.process_time()
    out: dict[str, Any] = {"steps": steps, "episodes": len(spec["seeds"]), "seconds": t1 - t0}
    out |= {"cpu": c1 - c0, "start": t0, "end": t1, "digest": digest.hexdigest()[:16], "where": _where()}
    if spec.get("floor"):
        inner = env.unwrapped
        context = (inner._sumo_args(0), inner._files.states, inner._depart_pos, inner.scenario.lanes)
        env.close()
        out["floor"] = _floor(context, episodes)
    else:
        env.close()
    return out


def _floor(context: tuple[Any, ...], episodes: list[Any]) -> dict[str, Any]:
    """The SUMO work of the env's episodes with libsumo alone: load, state, extra wait, the ego's
    insertion and speed commands, one step each; nothing read back but what inserting the ego needs."""
    import libsumo

    from robustdrive.envs import sumo
    from robustdrive.envs.scenario import EGO_ID, EGO_ROUTE, EGO_TYPE

    args, states, depart_pos, lanes = context
    args = list(args)
    seed_at = args.index("--seed") + 1
    vehicle, step = libsumo.vehicle, libsumo.simulationStep
    libsumo.start([sumo.binary("sumo"), *args])
    sumo.hold_xml_parser()  # as the env does
    c0, t0 = time.process_time(), time.perf_counter()
    sim_steps = 0
    for (k, sumo_seed, extra, inserted), commands, source in episodes:
        args[seed_at] = str(sumo_seed)
        libsumo.load(args)
        libsumo.simulation.loadState(str(states / f"warm_{k}.sbx"))
        for _ in range(extra):
            step()
        vehicle.add(EGO_ID, EGO_ROUTE, typeID=EGO_TYPE, depart="now", departLane=str(lanes - 1),
                    departPos=f"{depart_pos:.3f}", departSpeed="0")  # fmt: skip
        for _ in range(inserted):
            step()
        vehicle.setSpeedMode(EGO_ID, 0)
        vehicle.setLaneChangeMode(EGO_ID, 0)
        vehicle.setSpeed(EGO_ID, 0.0)
        step()
        for cmd in commands:
            vehicle.setSpeed(EGO_ID, cmd)
            step()
        if source == "footprint":  # the env removes the ego SUMO did not (one more step)
            vehicle.remove(EGO_ID)
            step()
        sim_steps += extra + inserted + 1 + len(commands) + (source == "footprint")
    t1, c1 = time.perf_counter(), time.process_time()
    libsumo.close()
    return {"seconds": t1 - t0, "cpu": c1 - c0, "sim_steps": sim_steps}


def work_prepare(spec: dict[str, Any]) -> dict[str, Any]:
    """Build the warm SUMO states of ``seeds`` (a seeded reset builds the state it draws, once)."""
    _setup()
    import gymnasium as gym

    env = gym.make(ENV_ID)
    _wait_for_go(spec)
    t0 = time.perf_counter()
    for seed in [FIRST_RESET_SEED, *spec["seeds"]]:
        env.reset(seed=seed)
    env.close()
    return {"seconds": time.perf_counter() - t0, "states": len(spec["seeds"]) + 1}


def work_traci(spec: dict[str, Any]) -> dict[str, Any]:
    """This tree's env over traci, seeded resets cycling over seeds whose states are cached."""
    _setup()
    import contextlib
    import io

    import gymnasium as gym
    import numpy as np

    env = gym.make(ENV_ID, backend="traci")
    with contextlib.redirect_stdout(io.StringIO()):
        env.reset(seed=spec["seeds"][0])  # starts the SUMO server, untimed
    rng, digest = np.random.default_rng(spec["action_seed"]), hashlib.sha256()
    steps = episodes = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < spec["seconds"]:
        steps += _episode(env, spec["seeds"][episodes % len(spec["seeds"])], rng, digest)[0]
        episodes += 1
    seconds = time.perf_counter() - t0
    env.close()
    return {"steps": steps, "episodes": episodes, "seconds": seconds}


def work_highway(spec: dict[str, Any]) -> dict[str, Any]:
    """highway-env intersection-v0 with random meta-actions and reset(seed=episode index)."""
    import gymnasium as gym

    try:
        import highway_env  # noqa: F401  (registers intersection-v0)
    except ImportError:
        return {"missing": True}
    warnings.filterwarnings("ignore")
    env = gym.make(HIGHWAY_ID)
    env.action_space.seed(spec["action_seed"])
    env.reset(seed=FIRST_RESET_SEED)  # first-call setup, untimed
    steps = episodes = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < spec["seconds"]:
        env.reset(seed=episodes)
        episodes += 1
        while True:
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            steps += 1
            if terminated or truncated:
                break
    seconds = time.perf_counter() - t0
    env.close()
    return {"steps": steps, "episodes": episodes, "seconds": seconds}


WORKERS = {"env": work_env, "prepare": work_prepare, "traci": work_traci, "highway": work_highway}


# ---------------------------------------------------------------------------------------------- driver
class Runner:
    """Starts workers as fresh processes of this script, importing robustdrive from a chosen tree."""

    def __init__(self, cache: Path, trees: dict[str, Path]) -> None:
        self.cache = cache
        self.trees = trees

    def _env(self, code: str) -> dict[str, str]:
        env = dict(os.environ, ROBUSTDRIVE_CACHE=str(self.cache), OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
        env["PYTHONPATH"] = os.pathsep.join([str(self.trees[code]), env.get("PYTHONPATH", "")]).rstrip(
            os.pathsep
        )
        return env

    def run(self, code: str, kind: str, specs: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """Run one worker per spec, concurrently (lined up by a ready/go handshake when several)."""
        many = len(specs) > 1
        procs = []
        for spec in specs:
            cmd = [
                sys.executable,
                str(Path(__file__).resolve()),
                "--worker",
                kind,
                json.dumps({**spec, "handshake": many}),
            ]
            pipe = subprocess.PIPE
            cwd = tempfile.gettempdir()  # not the repository: robustdrive comes from the tree's folder only
            procs.append(
                subprocess.Popen(
                    cmd, env=self._env(code), stdin=pipe, stdout=pipe, stderr=pipe, text=True, cwd=cwd
                )
            )
        if many:
            for p in procs:
                line = p.stdout.readline() if p.stdout else ""
                if line.strip() != "ready":
                    raise RuntimeError(f"{kind} worker ({code}) failed to start:\n{p.communicate()[1]}")
            for p in procs:
                assert p.stdin is not None
                p.stdin.write("go\n")
                p.stdin.flush()
        out = []
        for p in procs:
            stdout, stderr = p.communicate()
            lines = [ln for ln in stdout.splitlines() if ln.startswith("{")]
            if p.returncode != 0 or not lines:
                raise RuntimeError(f"{kind} worker ({code}) failed (exit {p.returncode}):\n{stderr[-3000:]}")
            out.append(json.loads(lines[-1]))
        return out


#: What a worker imports: the packages, with ``configs/`` where an install puts it (robustdrive.configs).
PACKAGES = ("robustdrive", "attacks", "defenses")


def extract(rev: str, into: Path) -> str:
    """Write the packages of ``rev`` into ``into`` (git archive); return its full commit id."""
    commit = subprocess.run(["git", "rev-parse", "--verify", f"{rev}^{{commit}}"], cwd=REPO, check=True,
                            capture_output=True, text=True).stdout.strip()  # fmt: skip
    archive = subprocess.run(["git", "archive", "--format=tar", commit, *PACKAGES, "configs"], cwd=REPO,
                             check=True, capture_output=True).stdout  # fmt: skip
    into.mkdir(parents=True)
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    if not (into / "robustdrive" / "envs" / "left_turn.py").is_file():
        raise SystemExit(f"revision {rev} has no robustdrive/envs/left_turn.py")
    (into / "configs").rename(into / "robustdrive" / "configs")
    return commit


def snapshot_tree(into: Path) -> None:
    """Copy this working tree's packages (uncommitted changes included) into ``into``, laid out as above,
    so that both codes import everything, presets included, from their own folder."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for pkg in PACKAGES:
        shutil.copytree(REPO / pkg, into / pkg, ignore=ignore)
    shutil.copytree(REPO / "configs", into / "robustdrive" / "configs", ignore=ignore)


def rate(parts: list[dict[str, Any]]) -> float:
    """Steps/s: of sequential parts, their steps over their summed seconds; of concurrent ones (a list
    of concurrent groups), all steps over each group's span from first start to last end."""
    return sum(p["steps"] for p in parts) / sum(p["seconds"] for p in parts)


def span_rate(groups: list[list[dict[str, Any]]]) -> float:
    """Total steps/s of concurrent processes: per group, steps over the span first start to last end."""
    steps = sum(p["steps"] for g in groups for p in g)
    seconds = sum(max(p["end"] for p in g) - min(p["start"] for p in g) for g in groups)
    return steps / seconds


def cpu_share(parts: list[dict[str, Any]]) -> float:
    """Mean of process CPU seconds per wall second: well under 1 means other load took the cores."""
    return sum(p["cpu"] / p["seconds"] for p in parts) / len(parts)


def busy_share(seconds: float = 1.0) -> float:
    """Fraction of all cores busy over ``seconds`` (from /proc/stat), sampled while this script idles."""

    def sample() -> tuple[int, int]:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
        return sum(fields), fields[3] + fields[4]

    total0, idle0 = sample()
    time.sleep(seconds)
    total1, idle1 = sample()
    return 1.0 - (idle1 - idle0) / max(1, total1 - total0)


def machine() -> dict[str, str]:
    """The machine and versions the figures belong to."""
    from importlib.metadata import PackageNotFoundError, version

    model = "unknown"
    with open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break

    def ver(name: str) -> str:
        try:
            return version(name)
        except PackageNotFoundError:
            return "not installed"

    return {"nproc": str(len(os.sched_getaffinity(0))), "cpu": model, "python": platform.python_version(),
            "sumo": ver("eclipse-sumo"), "libsumo": ver("libsumo"), "gymnasium": ver("gymnasium"),
            "highway-env": ver("highway-env"), "numpy": ver("numpy"),
            "platform": platform.platform()}  # fmt: skip


def fmt_rate(x: float) -> str:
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
    """Run every measurement; print the machine, the table and the details."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add = parser.add_argument
    add("--worker", nargs=2, metavar=("KIND", "SPEC"), help=argparse.SUPPRESS)
    add("--baseline-rev", default=BASELINE_REV, help=f"revision to compare against (default {BASELINE_REV})")
    add("--quick", action="store_true", help="a shorter, noisier run")
    add("--episodes", type=int, help="seeded episodes per code and round, 1 process (default 50; quick 20)")
    add("--rounds", type=int, help="alternations of the two codes in 1 process (default 4; quick 2)")
    add("--procs", type=int, default=2, help="concurrent processes of the multi-process rows (default 2)")
    add("--proc-rounds", type=int, help="alternations of the multi-process rows (default 2; quick 1)")
    add("--traci-seconds", type=float, help="traci backend phase, s (default 15; quick 4)")
    add("--highway-seconds", type=float, help="highway-env phase, s (default 20; quick 5)")
    add("--seed", type=int, default=0, help="seed of the random actions")
    add("--json", type=Path, help="also write the raw figures here")
    a = parser.parse_args(argv)
    if a.worker:
        kind, spec = a.worker
        print(json.dumps(WORKERS[kind](json.loads(spec))), flush=True)
        return 0
    quick = a.quick
    episodes = a.episodes or (20 if quick else 50)
    rounds = a.rounds or (2 if quick else 4)
    proc_rounds = a.proc_rounds or (1 if quick else 2)
    traci_s = a.traci_seconds or (4.0 if quick else 15.0)
    highway_s = a.highway_seconds or (5.0 if quick else 20.0)
    n = a.procs

    info = machine()
    print(f"machine: {info['nproc']} cores, {info['cpu']} ({info['platform']})")
    print(f"versions: python {info['python']}, SUMO {info['sumo']} (libsumo {info['libsumo']}), "
          f"gymnasium {info['gymnasium']}, highway-env {info['highway-env']}, "
          f"numpy {info['numpy']}")  # fmt: skip
    load0 = os.getloadavg()
    busy = busy_share()
    print(f"at start: load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}; "
          f"other processes used {busy:.0%} of the cores over 1 s")  # fmt: skip
    if busy > 0.1:
        print("WARNING: the machine is busy; absolute figures will be low and noisy (ratios less so)")

    root = Path(tempfile.mkdtemp(prefix="robustdrive-bench-"))
    wall0 = time.perf_counter()
    try:
        commit = extract(a.baseline_rev, root / "baseline")
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True
        )
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO,
                               capture_output=True, text=True).stdout.strip()  # fmt: skip
        print(f"baseline: {a.baseline_rev} = {commit[:10]}; this tree: {head.stdout.strip()}"
              f"{' + uncommitted changes' if dirty else ''}")  # fmt: skip
        print(f"settings: 1 process {rounds} rounds x {episodes} seeded episodes per code, {n} processes "
              f"{proc_rounds} rounds x {episodes} episodes each, traci {traci_s:g} s, "
              f"highway-env {highway_s:g} s", flush=True)  # fmt: skip
        snapshot_tree(root / "new")
        runner = Runner(root / "cache", {"baseline": root / "baseline", "new": root / "new"})
        one_seeds = [list(range(r * episodes, (r + 1) * episodes)) for r in range(rounds)]
        many_base = rounds * episodes
        many_seeds = [[[many_base + (g * n + i) * episodes + s for s in range(episodes)] for i in range(n)]
                      for g in range(proc_rounds)]  # fmt: skip
        every = sorted({s for c in one_seeds for s in c} | {s for g in many_seeds for c in g for s in c})

        print("[1/5] building the warm states of every seed (untimed for the comparison) ...", flush=True)
        halves = [every[i::n] for i in range(n)]
        prep = runner.run("new", "prepare", [{"seeds": h} for h in halves])
        print(
            f"      {sum(p['states'] for p in prep)} states in {max(p['seconds'] for p in prep):.0f} s",
            flush=True,
        )

        print(f"[2/5] 1 process: baseline and this tree alternating, {rounds} rounds ...", flush=True)
        one: dict[str, list[dict[str, Any]]] = {"baseline": [], "new": []}
        for r, seeds in enumerate(one_seeds):
            order = ("baseline", "new") if r % 2 == 0 else ("new", "baseline")
            for code in order:
                spec = {"seeds": seeds, "action_seed": a.seed + r, "floor": code == "new"}
                (res,) = runner.run(code, "env", [spec])
                one[code].append(res)
                print(f"      round {r + 1} {code:8s}: {res['steps'] / res['seconds']:6.0f} env-steps/s "
                      f"(cpu share {res['cpu'] / res['seconds']:.2f})", flush=True)  # fmt: skip

        print(f"[3/5] {n} concurrent processes, each code in turn, {proc_rounds} rounds ...", flush=True)
        many: dict[str, list[list[dict[str, Any]]]] = {"baseline": [], "new": []}
        for g, group in enumerate(many_seeds):
            order = ("baseline", "new") if g % 2 == 0 else ("new", "baseline")
            for code in order:
                specs = [
                    {"seeds": seeds, "action_seed": a.seed + 100 + 10 * g + i}
                    for i, seeds in enumerate(group)
                ]
                res_group = runner.run(code, "env", specs)
                many[code].append(res_group)
                print(
                    f"      round {g + 1} {code:8s}: {span_rate([res_group]):6.0f} env-steps/s in total",
                    flush=True,
                )

        print("[4/5] backend='traci', this tree and the baseline ...", flush=True)
        traci_spec = {"seeds": one_seeds[0], "seconds": traci_s, "action_seed": a.seed}
        (tr,) = runner.run("new", "traci", [traci_spec])
        (tr_base,) = runner.run("baseline", "traci", [traci_spec])
        print("[5/5] highway-env intersection-v0 ...", flush=True)
        (hw,) = runner.run("new", "highway", [{"seconds": highway_s, "action_seed": a.seed}])
    finally:
        shutil.rmtree(root, ignore_errors=True)
    wall = time.perf_counter() - wall0

    r = {code: rate(one[code]) for code in one}
    m = {code: span_rate(many[code]) for code in many}
    floor = [p["floor"] for p in one["new"]]
    floor_rate = sum(p["steps"] for p in one["new"]) / sum(f["seconds"] for f in floor)
    hw_rate = hw["steps"] / hw["seconds"] if not hw.get("missing") else float("nan")
    tr_rate = tr["steps"] / tr["seconds"]
    tr_base_rate = tr_base["steps"] / tr_base["seconds"]
    speedup, many_speedup = r["new"] / r["baseline"], m["new"] / m["baseline"]
    scaling = {code: m[code] / r[code] for code in r}

    def met(ok: bool) -> str:
        return "yes" if ok else "NO"

    hw_ratio = r["new"] / hw_rate
    rows = [
        ("baseline, 1 proc, seeded", fmt_rate(r["baseline"]), "-", "-", "-"),
        ("this tree, 1 proc, seeded", fmt_rate(r["new"]), f"{speedup:.2f}x baseline",
         f">= {TARGET_SPEEDUP:g}x", met(speedup >= TARGET_SPEEDUP)),
        (f"baseline, {n} procs total, seeded", fmt_rate(m["baseline"]), f"{scaling['baseline']:.2f}x 1 proc",
         "-", "-"),
        (f"this tree, {n} procs total, seeded", fmt_rate(m["new"]), f"{scaling['new']:.2f}x 1 proc",
         f">= {TARGET_PROCS_SCALING:g}x", met(scaling["new"] >= TARGET_PROCS_SCALING)),
        (f"this tree / baseline, {n} procs", "-", f"{many_speedup:.2f}x", "-", "-"),
        ("SUMO floor of this tree's episodes", fmt_rate(floor_rate), f"{r['new'] / floor_rate:.2f} env/floor",
         "-", "-"),
        ("baseline, backend=traci, seeded", fmt_rate(tr_base_rate),
         f"{tr_base_rate / r['baseline']:.2f}x libsumo", "-", "-"),
        ("this tree, backend=traci, seeded", fmt_rate(tr_rate),
         f"{tr_rate / r['new']:.2f}x libsumo, {tr_rate / tr_base_rate:.2f}x baseline", "-", "-"),
    ]  # fmt: skip
    if hw.get("missing"):
        rows.append((f"highway-env {HIGHWAY_ID}", "not installed", "pip install -e '.[bench]'",
                     f">= {TARGET_HIGHWAY_RATIO:.0f}x", "-"))  # fmt: skip
    else:
        ratio = f"{hw_ratio:.1f}x LeftTurn/highway"
        rows.append((f"highway-env {HIGHWAY_ID}, seeded", fmt_rate(hw_rate), ratio,
                     f">= {TARGET_HIGHWAY_RATIO:.0f}x", met(hw_ratio >= TARGET_HIGHWAY_RATIO)))  # fmt: skip
    print()
    print(table(rows))
    print()
    for code, parts in one.items():  # each code ran from its own folder
        where = {p["where"]["robustdrive"] for p in parts} | {p["where"]["configs"] for p in parts}
        assert all(w.startswith(str(root / code)) for w in where), (code, where)
    same = [b["digest"] == c["digest"] for b, c in zip(one["baseline"], one["new"], strict=True)]
    same += [b["digest"] == c["digest"] for gb, gc in zip(many["baseline"], many["new"], strict=True)
             for b, c in zip(gb, gc, strict=True)]  # fmt: skip
    steps_new = sum(p["steps"] for p in one["new"])
    print("details:")
    print(f"  identical episodes (observations, rewards, infos) in {sum(same)}/{len(same)} chunks of "
          f"{episodes} episodes, baseline vs this tree")  # fmt: skip
    per = {code: [p["steps"] / p["seconds"] for p in one[code]] for code in one}
    print(
        "  1 proc per round: "
        + "; ".join(
            f"{b:.0f} -> {c:.0f} ({c / b:.2f}x)" for b, c in zip(per["baseline"], per["new"], strict=True)
        )
    )
    sim_steps = sum(f["sim_steps"] for f in floor)
    print(f"  this tree, 1 proc: {steps_new} steps in {sum(p['seconds'] for p in one['new']):.1f} s "
          f"({sum(p['seconds'] for p in one['new']) / steps_new * 1e3:.2f} ms per env step incl. resets); "
          f"SUMO floor {sum(f['seconds'] for f in floor) / sim_steps * 1e6:.0f} us per SUMO step "
          f"({sim_steps / steps_new:.1f} SUMO steps per env step incl. resets)")  # fmt: skip
    print(f"  traci: {tr['steps']} steps in {tr['episodes']} episodes; highway-env: "
          f"{hw.get('steps', 0)} steps in {hw.get('episodes', 0)} episodes")  # fmt: skip
    shares = [("1 proc baseline", one["baseline"]), ("1 proc this tree", one["new"]),
              (f"{n} procs baseline", [p for g in many["baseline"] for p in g]),
              (f"{n} procs this tree", [p for g in many["new"] for p in g])]  # fmt: skip
    print(
        "  CPU share of the timed phases (process CPU s / wall s; well under 1.0 means other load took "
        "the cores): " + ", ".join(f"{name} {cpu_share(parts):.2f}" for name, parts in shares)
    )
    load1 = os.getloadavg()
    print(f"  load average at end: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}; wall time {wall:.0f} s")
    if not all(same):
        print("WARNING: the baseline and this tree played different episodes")
    if a.json is not None:
        raw = {"machine": info, "baseline": commit, "rates": r, "multi_rates": m, "floor_rate": floor_rate,
               "traci_rate": tr_rate, "traci_baseline_rate": tr_base_rate, "highway_rate": hw_rate,
               "one_proc": one, "multi_proc": many, "identical": same, "wall_s": wall}  # fmt: skip
        a.json.write_text(json.dumps(raw, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
