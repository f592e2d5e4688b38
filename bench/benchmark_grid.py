"""Experiment-grid cost: wall time of a small grid with 1 and 2 workers (the scaling), the cost of one
adversary training and one cell evaluation, and the projected wall time of ``table1.yaml`` (target
≤ 15 minutes for one seed on 2 cores). With ``--ray`` also the same grid on a local Ray instance with 2
workers (``--executor ray``): its overhead against the local pool, and what the full grid of
``--cluster-grid`` would take on N nodes of 2 workers each (at mean job costs), or a finished grid
(``--cluster-from RUN_DIR``, at its own job times). A benchmark script, not a test.

    python bench/benchmark_grid.py [--timesteps 12000] [--episodes 100] [--ray] [--json PATH]

The grid: zoo:ppo-paper under no attack, RA (FGSM) and the sparse adversary (FGSM), p = 0.5. Each
worker count runs it from scratch in a fresh temporary folder.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

TARGET_TABLE1_MIN = 15.0
#: Replicates of the grid that ``--ray`` prices on a cluster (a learned result rests on 3).
REPLICATES = 3


def _grid(timesteps: int, episodes: int) -> dict[str, Any]:
    return {
        "name": "bench",
        "base": {"victim": "zoo:ppo-paper", "timesteps": timesteps, "episodes": episodes},
        "axes": {"method": [{"name": "No Attack", "attack": "none"},
                            {"name": "RA FGSM", "attack": "random", "pg": "fgsm"},
                            {"name": "Ours FGSM", "attack": "sparse", "pg": "fgsm"},
                            {"name": "Ours FGSM 2", "attack": "sparse", "pg": "fgsm", "seed": 1}]},
    }  # fmt: skip


def _run(workers: int, timesteps: int, episodes: int, executor: str = "local") -> dict[str, Any]:
    from robustdrive.experiments import Experiment, run_benchmark

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        t0 = time.perf_counter()
        exp = Experiment.from_dict(_grid(timesteps, episodes))
        run_benchmark(exp, out, workers=workers, executor=executor)
        wall = time.perf_counter() - t0
        train = [json.loads(p.read_text())["seconds"] for p in out.glob("adversaries/*/train.json")]
        evals = [json.loads(p.read_text())["seconds"] for p in out.glob("cells/*/timing.json")]
    return {"workers": workers, "executor": executor, "wall_s": wall, "train_s": train,
            "eval_s": sorted(evals)}  # fmt: skip


def _phase_wall(seconds: list[float], workers: int) -> float:
    """Longest-first list scheduling of one phase's jobs on ``workers`` workers: when the last ends."""
    free = [0.0] * workers
    for job in sorted(seconds, reverse=True):
        free[free.index(min(free))] += job
    return max(free)


def _cluster_from_run(run: Path, ray_overhead_s: float) -> list[tuple[str, ...]]:
    """A finished grid's own job times (``train.json``, ``timing.json``) rescheduled on N nodes of 2 Ray
    workers: trainings, then cells (the runner's phases), plus the fixed cost Ray added here."""
    train = [json.loads(p.read_text())["seconds"] for p in run.glob("adversaries/*/train.json")]
    cells = [json.loads(p.read_text())["seconds"] for p in run.glob("cells/*/timing.json")]
    rows = [(f"{run.name}: its jobs", f"{len(train)} + {len(cells)}",
             f"{sum(train) / 60:.0f} + {sum(cells) / 60:.0f} min summed (trainings + cells)")]  # fmt: skip
    for nodes in (1, 4, 16):
        wall = _phase_wall(train, 2 * nodes) + _phase_wall(cells, 2 * nodes) + ray_overhead_s
        rows.append((f"  on {nodes} node(s) x 2 Ray workers", f"{wall / 60:.1f} min", "its job times"))
    return rows


def _cluster_rows(grid: str, train: float, evaluate: float, ray_overhead_s: float) -> list[tuple[str, ...]]:
    """The full grid on N nodes of 2 Ray workers: its jobs (3 replicates) at ``train`` / ``evaluate``
    seconds a job, spread over 2N workers, trainings before evaluations, plus the fixed cost Ray added
    to the grid here (its start and task dispatch; it does not grow with the jobs' size)."""
    from robustdrive.experiments import Experiment
    from robustdrive.experiments.runner import plan

    with tempfile.TemporaryDirectory() as tmp:
        _cells, trainings, evaluations = plan(Experiment.load(Path(grid)), Path(tmp), REPLICATES)
    n_train = sum(j.kind == "train" for j in trainings)
    rows = [(f"{Path(grid).name}: jobs", f"{n_train} + {len(evaluations)}",
             f"adversaries + cells, {REPLICATES} replicates")]  # fmt: skip
    for nodes in (1, 4, 16):
        workers = 2 * nodes
        wall = _phase_wall([train] * n_train, workers) + _phase_wall([evaluate] * len(evaluations), workers)
        wall += ray_overhead_s
        rows.append((f"  on {nodes} node(s) x 2 Ray workers", f"{wall / 60:.1f} min", "extrapolated"))
    return rows


def main() -> None:
    """Run the grid with 1 and 2 workers and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=12_000, help="adversary training steps")
    parser.add_argument("--episodes", type=int, default=100, help="evaluation episodes a cell")
    parser.add_argument("--ray", action="store_true", help="also run the grid on a local Ray instance")
    parser.add_argument("--cluster-grid", default="configs/experiments/table1.yaml",
                        help="the grid whose cluster cost --ray extrapolates")  # fmt: skip
    parser.add_argument(
        "--train-s", type=float, help="seconds a training for the extrapolation (default: measured)"
    )
    parser.add_argument(
        "--eval-s", type=float, help="seconds a cell for the extrapolation (default: measured)"
    )
    parser.add_argument("--cluster-from", type=Path,
                        help="a finished grid run folder: its job times on N nodes")  # fmt: skip
    parser.add_argument("--json", help="also write the figures here")
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    runs = [_run(w, args.timesteps, args.episodes) for w in (1, 2)]
    one, two = runs
    train = sum(one["train_s"]) / len(one["train_s"])
    evaluate = sum(one["eval_s"]) / len(one["eval_s"])
    speedup = one["wall_s"] / two["wall_s"]
    # table1: 20 adversaries to train and 32 cells to evaluate (tests/experiments/test_grid.py), its
    # one-worker time divided by the speed-up measured here.
    projected = (20 * train + 32 * evaluate) / speedup / 60
    rows = [
        ("grid wall time, 1 worker", f"{one['wall_s']:.0f} s", "-"),
        ("grid wall time, 2 workers", f"{two['wall_s']:.0f} s", f"{speedup:.2f}x speed-up"),
        ("one adversary training (1 worker)", f"{train:.0f} s", f"{args.timesteps} steps"),
        ("one cell evaluation (1 worker)", f"{evaluate:.1f} s", f"{args.episodes} episodes, mean of 4 cells"),
        ("table1.yaml projected, 2 workers", f"{projected:.1f} min", f"target <= {TARGET_TABLE1_MIN:g} min"),
    ]  # fmt: skip
    if args.ray:
        ray = _run(2, args.timesteps, args.episodes, executor="ray")
        runs.append(ray)
        overhead = ray["wall_s"] - two["wall_s"]
        rows.append(("grid wall time, 2 Ray workers", f"{ray['wall_s']:.0f} s",
                     f"{overhead:+.0f} s against the local pool"))  # fmt: skip
        job_train, job_eval = args.train_s or train, args.eval_s or evaluate
        given = " (given)" if args.train_s or args.eval_s else ""
        rows.append(("cluster extrapolation per job", f"{job_train:.0f} + {job_eval:.0f} s",
                     "a training + a cell" + given))  # fmt: skip
        rows += _cluster_rows(args.cluster_grid, job_train, job_eval, overhead)
        if args.cluster_from:
            rows += _cluster_from_run(args.cluster_from, overhead)
    width = max(len(r[0]) for r in rows)
    for name, value, note in rows:
        print(f"{name:<{width}}  {value:>9}  {note}")
    if args.json:
        Path(args.json).write_text(json.dumps({"runs": runs, "table1_projected_min": projected}, indent=1))


if __name__ == "__main__":
    main()
