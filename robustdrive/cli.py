"""The ``robustdrive`` command: parses arguments and dispatches to library functions."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from robustdrive import __version__


def _add_scenario(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario", default="default", help="preset (default, flow1, flow2, yield) or a YAML file"
    )
    p.add_argument("--backend", default="libsumo", choices=["libsumo", "traci"], help="SUMO backend")


def _metrics_line(result: dict[str, Any]) -> str:
    m = result["metrics"]
    return (
        f"{result['driver']:>10}  SR {m['SR']['value']:.2f} [{m['SR']['low']:.2f}, {m['SR']['high']:.2f}]  "
        f"CR {m['CR']['value']:.2f} [{m['CR']['low']:.2f}, {m['CR']['high']:.2f}]  "
        f"timeout {m['timeout']['value']:.2f}  AS {m['AS']['value']:.1f}±{m['AS']['std']:.1f} m/s  "
        f"AR {m['AR']['value']:.1f}±{m['AR']['std']:.1f}  ({result['episodes']} episodes, seeds "
        f"{result['seed']}..{result['seed'] + result['episodes'] - 1})"
    )


def cmd_env_check(args: argparse.Namespace) -> int:
    """Build the scenario, run SUMO and drive the scripted drivers: the install works end to end."""
    from robustdrive.calibration import drive
    from robustdrive.envs import load_scenario, sumo
    from robustdrive.envs.scenario import cache_root

    config = load_scenario(args.scenario)
    print(f"robustdrive {__version__}, SUMO {sumo.version()} ({args.backend}), cache {cache_root()}")
    print(
        f"scenario {config.name!r}: p = {config.arrival_probability}, "
        f"ego starts {config.ego_start_distance} m "
        f"before the stop line, {config.lanes} lanes a direction"
    )
    counts = {}
    for driver in ("always-go", "cautious"):
        t0 = time.perf_counter()
        result = drive(args.scenario, driver, args.episodes, seed=args.seed, backend=args.backend)
        print(_metrics_line(result) + f"  {time.perf_counter() - t0:.1f} s")
        m = result["metrics"]
        counts[driver] = (round(m["CR"]["value"] * args.episodes), round(m["SR"]["value"] * args.episodes))
    crashes, got_through = counts["always-go"][0], counts["cautious"][1]
    print(
        f"always-go collided in {crashes}/{args.episodes} episodes; the gap-accepting driver got through "
        f"in {got_through}/{args.episodes}."
    )
    if got_through == 0:
        print(
            "env-check FAILED: no episode succeeded; the scenario or SUMO install is broken", file=sys.stderr
        )
        return 1
    print("env-check passed: SUMO runs and the scenario behaves.")
    return 0


def cmd_drive(args: argparse.Namespace) -> int:
    """Evaluate one scripted driver."""
    from robustdrive.calibration import drive

    result = drive(
        args.scenario,
        args.driver,
        args.episodes,
        seed=args.seed,
        arrival_probability=args.p,
        backend=args.backend,
    )
    print(_metrics_line(result))
    if args.json:
        from robustdrive.io import atomic_write_text

        atomic_write_text(Path(args.json), json.dumps(result, indent=2))
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """The calibration table of the presets (resumable)."""
    from robustdrive.calibration import calibrate, markdown_table
    from robustdrive.io import atomic_write_text

    t0 = time.perf_counter()

    def progress(result: dict[str, Any], done: int, total: int) -> None:
        elapsed = time.perf_counter() - t0
        print(
            f"[{done}/{total}] {result['scenario']} p={result['arrival_probability']:.1f} "
            f"{_metrics_line(result)}  ({elapsed:.0f} s)",
            flush=True,
        )

    results = calibrate(
        Path(args.runs),
        presets=args.presets,
        probabilities=args.probabilities,
        drivers=args.drivers,
        episodes=args.episodes,
        seed=args.seed,
        workers=args.workers,
        on_row=progress,
    )
    table = markdown_table(results)
    print(table)
    if args.out:
        atomic_write_text(Path(args.out), table)
        print(f"wrote {args.out}")
    if args.json:
        atomic_write_text(Path(args.json), json.dumps(results, indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = argparse.ArgumentParser(prog="robustdrive", description=__doc__)
    parser.add_argument("--version", action="version", version=f"robustdrive {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("env-check", help="build the scenario and drive scripted drivers in real SUMO")
    _add_scenario(p)
    p.add_argument("--episodes", type=int, default=20, help="seeded episodes per driver")
    p.add_argument("--seed", type=int, default=0, help="first episode seed")
    p.set_defaults(func=cmd_env_check)

    p = sub.add_parser("drive", help="evaluate a scripted driver (always-go, cautious, random)")
    _add_scenario(p)
    p.add_argument("--driver", default="cautious", choices=["always-go", "cautious", "random"])
    p.add_argument("--p", type=float, default=None, help="override the arrival probability per second")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", help="also write the result as JSON here")
    p.set_defaults(func=cmd_drive)

    p = sub.add_parser("calibrate", help="calibration table of the presets (resumes an interrupted run)")
    p.add_argument("--presets", nargs="+", default=["default", "yield"])
    p.add_argument("--probabilities", nargs="+", type=float, default=[0.3, 0.5, 0.7])
    p.add_argument("--drivers", nargs="+", default=["always-go", "cautious", "random"])
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2, help="parallel processes (one SUMO each)")
    p.add_argument("--runs", default="runs/calibration", help="folder of per-row results (for resuming)")
    p.add_argument("--out", help="write the Markdown table here")
    p.add_argument("--json", help="write all results as JSON here")
    p.set_defaults(func=cmd_calibrate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: user errors and SUMO failures become one line on stderr, never a traceback."""
    from robustdrive.envs.sumo import SumoError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (SumoError, ValueError, FileNotFoundError) as exc:
        print(f"robustdrive: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("robustdrive: interrupted; finished results are kept and a rerun resumes", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
