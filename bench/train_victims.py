"""Victim training cost: wall time and steps/s of the paper's 12,000 training steps per algorithm, and of
100 seeded evaluation episodes, on this machine. A benchmark script, not a test.

    python bench/train_victims.py [--algos ppo sac td3 fni] [--timesteps 12000] [--episodes 100]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    """Train each algorithm once (no learning curve) and print the measured figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["ppo", "sac", "td3", "fni"])
    parser.add_argument("--timesteps", type=int, default=12_000)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--json", help="also write the figures here")
    args = parser.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    from robustdrive.victims.training import load_victim_config, train_victim

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for algo in args.algos:
            config = load_victim_config(
                algo, timesteps=args.timesteps, curve_every=0, eval_episodes=args.episodes
            )
            run = train_victim(config, Path(tmp), command="bench/train_victims.py")
            m = json.loads((run / "metrics.json").read_text())
            steps = sum(r["steps"] for r in m["records"])
            rows.append({
                "algo": algo, "train_s": m["train_seconds"],
                "train_steps_per_s": args.timesteps / m["train_seconds"],
                "eval_s": m["eval_seconds"], "eval_steps_per_s": steps / m["eval_seconds"],
                "SR": m["metrics"]["SR"]["value"],
            })  # fmt: skip
    print(
        f"{'algo':<5} {'train (s)':>10} {'train steps/s':>14} {'eval 100 ep (s)':>16} "
        f"{'eval steps/s':>13} {'SR':>5}"
    )
    for r in rows:
        print(f"{r['algo']:<5} {r['train_s']:10.1f} {r['train_steps_per_s']:14.0f} {r['eval_s']:16.1f} "
              f"{r['eval_steps_per_s']:13.0f} {r['SR']:5.2f}")  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
