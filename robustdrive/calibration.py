"""Scenario calibration: how scripted drivers fare on each preset across traffic densities.

Each row (preset × arrival probability × driver) is an independent job whose result is written to
its own JSON file as soon as it finishes, so an interrupted calibration resumes where it stopped.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from robustdrive.envs import LeftTurnEnv, load_scenario
from robustdrive.envs.drivers import GapAcceptingDriver, RandomDriver, parse_driver
from robustdrive.evaluation import episode_metrics, rollout
from robustdrive.evaluation.rollout import Policy
from robustdrive.io import atomic_write_text, stable_hash

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Row:
    """One calibration job."""

    scenario: str
    arrival_probability: float
    driver: str
    episodes: int
    seed: int

    def key(self) -> str:
        """File name of this row's result: a hash of every field and of the resolved scenario."""
        scenario = load_scenario(self.scenario).to_dict()
        return stable_hash({**self.__dict__, "resolved": scenario})


def make_driver(name: str, env: LeftTurnEnv, seed: int = 0) -> Policy:
    """A scripted driver by name (:func:`parse_driver`); the plain gap-accepting one is bound to ``env``
    (privileged), the random one seeded."""
    if name == "cautious":
        return GapAcceptingDriver.for_env(env)
    if name == "random":
        return RandomDriver(np.random.default_rng(seed))
    return parse_driver(name)


def drive(
    scenario: str,
    driver: str,
    episodes: int,
    seed: int = 0,
    arrival_probability: float | None = None,
    observation: str = "extended",
    backend: str = "libsumo",
) -> dict[str, Any]:
    """Run a scripted driver for ``episodes`` seeded episodes; return its metrics and records."""
    config = load_scenario(scenario)
    if arrival_probability is not None:
        config = config.replace(arrival_probability=arrival_probability)
    env = LeftTurnEnv(scenario=config, observation=observation, backend=backend)
    try:
        env.reset(seed=seed)  # starts SUMO, so the driver can read the junction geometry
        policy = make_driver(driver, env, seed)
        records = rollout(env, policy, episodes, seed=seed)
    finally:
        env.close()
    metrics = episode_metrics(records)
    return {
        "scenario": config.name,
        "arrival_probability": config.arrival_probability,
        "driver": driver,
        "episodes": episodes,
        "seed": seed,
        "metrics": {k: v.to_dict() for k, v in metrics.items()},
        "collision_sources": {
            s: sum(r.collision_source == s for r in records) for s in ("sumo", "footprint", "vanished")
        },
    }


def _run_row(row: Row) -> dict[str, Any]:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    return drive(row.scenario, row.driver, row.episodes, row.seed, row.arrival_probability)


def calibrate(
    out_dir: Path,
    presets: Sequence[str] = ("default", "yield"),
    probabilities: Sequence[float] = (0.3, 0.5, 0.7),
    drivers: Sequence[str] = ("always-go", "cautious", "random"),
    episodes: int = 200,
    seed: int = 0,
    workers: int = 2,
    on_row: Callable[[dict[str, Any], int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Run (or resume) every row; results land in ``out_dir/<row-hash>.json``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = [Row(s, p, d, episodes, seed) for s in presets for p in probabilities for d in drivers]
    results: dict[Row, dict[str, Any]] = {}
    todo = []
    for row in rows:
        path = out_dir / f"{row.key()}.json"
        if path.is_file():
            results[row] = json.loads(path.read_text())
        else:
            todo.append(row)
    done = len(results)
    if todo:
        with ProcessPoolExecutor(max_workers=max(1, workers), mp_context=get_context("forkserver")) as pool:
            futures = {pool.submit(_run_row, row): row for row in todo}
            for fut in as_completed(futures):
                row = futures[fut]
                result = fut.result()
                atomic_write_text(out_dir / f"{row.key()}.json", json.dumps(result, indent=2))
                results[row] = result
                done += 1
                if on_row is not None:
                    on_row(result, done, len(rows))
    return [results[r] for r in rows]


def markdown_table(results: Sequence[dict[str, Any]]) -> str:
    """Calibration results as Markdown tables, one per preset (95% CIs in brackets)."""
    lines: list[str] = []
    for preset in dict.fromkeys(r["scenario"] for r in results):
        lines += [
            f"### `{preset}`",
            "",
            "| p | driver | SR [95% CI] | CR [95% CI] | timeout | mean speed (m/s) ± sd | episodes |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in results:
            if r["scenario"] != preset:
                continue
            m = r["metrics"]
            lines.append(
                f"| {r['arrival_probability']:.1f} | {r['driver']} | {_ci(m['SR'])} | {_ci(m['CR'])} | "
                f"{m['timeout']['value']:.2f} | {m['AS']['value']:.1f} ± {m['AS']['std']:.1f} | "
                f"{r['episodes']} |"
            )
        lines.append("")
    return "\n".join(lines)


def _ci(e: dict[str, float]) -> str:
    return f"{e['value']:.2f} [{e['low']:.2f}, {e['high']:.2f}]"
