"""Adversarial-training cost: wall time per round (attacker training, hardening, each evaluation attacker)
and for the whole loop of one victim, against the target of 45 minutes on 2 cores. A benchmark script,
not a test.

    python bench/adversarial_training.py --run runs/adversarial/ppo__s0          # report a finished run
    python bench/adversarial_training.py --victim zoo:ppo [--config default] --out DIR   # run, then report

The figures are read from the run folder's ``round-*/metrics.json`` (every step records its seconds), so
a resumed run's report adds the sessions up; it says how busy the machine was only through the numbers.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

TARGET_MINUTES = 45.0


def round_costs(run: Path) -> list[dict[str, Any]]:
    """Per round: seconds of attacker training, hardening, and each evaluation attacker."""
    rows = []
    for path in sorted(run.glob("round-*/metrics.json")):
        m = json.loads(path.read_text())
        cost = m.get("cost", {})
        evals = {name: r["seconds"] for name, r in m["attacks"].items()}
        rows.append({
            "round": m["round"],
            "attacker_s": cost.get("attacker", {}).get("seconds", 0.0),
            "harden_s": cost.get("harden", {}).get("seconds", 0.0),
            "eval_s": evals,
        })  # fmt: skip
    return rows


def report(run: Path) -> str:
    """A Markdown table of the run's costs and the loop's total against the target."""
    rows = round_costs(run)
    if not rows:
        raise SystemExit(f"{run} has no finished round (round-*/metrics.json)")
    names = list(rows[0]["eval_s"])
    lines = [
        "| round | attacker training | hardening | " + " | ".join(f"eval {n}" for n in names) + " | total |",
        "|---" * (4 + len(names)) + "|",
    ]
    total = 0.0
    for r in rows:
        evals = [r["eval_s"].get(n, 0.0) for n in names]
        row_total = r["attacker_s"] + r["harden_s"] + sum(evals)
        total += row_total
        minutes = [r["attacker_s"], r["harden_s"], *evals]
        cells = [f"{x / 60:.1f}" for x in minutes]
        lines.append(f"| {r['round']} | " + " | ".join(cells) + f" | {row_total / 60:.1f} |")
    loop = total - sum(rows[0]["eval_s"].values()) if rows[0]["round"] == 0 else total
    lines.append("")
    if loop <= 0:
        return "\n".join([*lines, f"minutes; round 0 only ({total / 60:.1f} min): no hardening round yet"])
    verdict = "met" if loop <= TARGET_MINUTES * 60 else "missed"
    lines.append(f"minutes; whole loop {total / 60:.1f} min ({loop / 60:.1f} without round 0's evaluation "
                 f"of the starting victim), target {TARGET_MINUTES:.0f} min: ratio "
                 f"{TARGET_MINUTES * 60 / loop:.2f} ({verdict})")  # fmt: skip
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", help="a finished (or partly finished) adversarial-train run folder")
    parser.add_argument("--victim", help="run the loop on this victim first")
    parser.add_argument("--config", default=None, help="adversarial-training config (default: default)")
    parser.add_argument("--out", help="run folder of the loop to run")
    args = parser.parse_args()
    if args.victim:
        from defenses.adversarial import adversarial_train, load_loop_config

        if not args.out:
            parser.error("--victim needs --out")
        adversarial_train(load_loop_config(args.config), args.victim, Path(args.out))
        args.run = args.out
    if not args.run:
        parser.error("pass --run DIR or --victim V --out DIR")
    print(report(Path(args.run)))


if __name__ == "__main__":
    main()
