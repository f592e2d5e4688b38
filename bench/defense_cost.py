"""Runtime defense cost: ms per step of each defense (decide + commit, the victim's own forward pass left
out) on the observation streams of recorded episodes, clean and attacked, with the repair QP's share of
steps that needed the solver and its ms per solve. A benchmark script, not a test. Target: repair
≤ 2 ms a step.

    python bench/defense_cost.py RECORDS.json [RECORDS.json ...] [--detect-root runs/detect]

RECORDS: ``records.json`` of attack run folders (``robustdrive attack ... --out DIR`` writes
``DIR/records.json``; ``compare/none/records.json`` holds the clean episodes). The fallback is priced
with the victim's physics detector from ``--detect-root`` (fitted by ``robustdrive detect`` or
``--defense fallback``), if there.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

TARGET_MS = {"repair": 2.0}


class _Hold:
    """A constant victim: the defense's cost alone."""

    observation_space = action_space = None

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros(1, dtype=np.float32)


def _streams(paths: list[Path]) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    out = []
    for path in paths:
        for rec in json.loads(path.read_text()):
            obs = np.asarray([t["observation"] for t in rec["trace"]], dtype=np.float32)
            act = np.asarray([t["executed_action"] for t in rec["trace"]], dtype=np.float32)
            hit = np.asarray([t["attacked"] for t in rec["trace"]], dtype=bool)
            out.append((obs, act, hit))
    return out


def price(stage: Any, streams: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> dict[str, float]:
    """ms per step over all steps and over attacked steps, and the share of steps it intervened on."""
    from robustdrive.defense import DefendedPolicy

    system = DefendedPolicy(_Hold(), [stage])
    times: list[float] = []
    attacked: list[float] = []
    interventions = 0
    for obs, act, hit in streams:
        system.reset()
        for o, a, h in zip(obs, act, hit, strict=True):
            t0 = time.perf_counter()
            verdict = system.decide(o)
            system.commit(verdict, a)
            dt = 1000 * (time.perf_counter() - t0)
            times.append(dt)
            if h:
                attacked.append(dt)
            interventions += verdict.intervened
    return {"ms_step": float(np.mean(times)), "ms_step_p99": float(np.percentile(times, 99)),
            "ms_attacked_step": float(np.mean(attacked)) if attacked else float("nan"),
            "intervened": interventions / len(times), "steps": len(times)}  # fmt: skip


def main() -> None:
    """Price every defense on the given records and print a table against the targets."""
    import gymnasium as gym

    import robustdrive  # noqa: F401  (registers the env ids)
    from defenses.runtime import Fallback, Repair, Smooth

    raw = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=raw)
    parser.add_argument("records", nargs="+", type=Path)
    parser.add_argument("--env", default="robustdrive/LeftTurn-v2")
    parser.add_argument("--victim", default="ppo", help="the victim's folder under --detect-root")
    parser.add_argument("--detect-root", type=Path, default=Path("runs/detect"))
    args = parser.parse_args()
    streams = _streams(args.records)
    env = gym.make(args.env, scenario="default")
    stages: dict[str, Any] = {"smooth k=3": Smooth(env, k=3), "repair": Repair(env)}
    physics = args.detect_root / args.victim / "detectors" / "physics.npz"
    if physics.is_file():
        stages["fallback physics"] = Fallback(env, file=str(physics))
    steps = sum(len(s[0]) for s in streams)
    print(f"{steps} steps of {len(streams)} episodes from {len(args.records)} file(s)")
    print(f"{'defense':<18} {'ms/step':>8} {'p99':>7} {'attacked':>9} {'intervened':>10}  target")
    for name, stage in stages.items():
        r = price(stage, streams)
        target = TARGET_MS.get(name)
        met = target is not None and r["ms_step"] <= target
        verdict = "" if target is None else f"≤ {target:g} ms: {'met' if met else 'MISSED'}"
        print(f"{name:<18} {r['ms_step']:8.3f} {r['ms_step_p99']:7.2f} {r['ms_attacked_step']:9.3f} "
              f"{r['intervened']:10.3f}  {verdict}")  # fmt: skip
        if isinstance(stage, Repair):
            solves = stage.qp.solves
            share = solves / r["steps"]
            print(f"{'':<18} the QP solver ran on {solves} of {r['steps']} steps ({share:.1%}); "
                  "elsewhere the box clip is already the optimum")  # fmt: skip
    env.close()


if __name__ == "__main__":
    main()
