"""The finished results of a benchmark run folder, as the report and the figures read them.

A :class:`Group` is the finished replicates of one labelled cell (their metrics, pooled records and
folders); an :class:`Entry` is one metric of one table position aggregated over them.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from robustdrive.evaluation import EpisodeRecord


@dataclass(frozen=True)
class Entry:
    """One metric of one table position, aggregated over replicates."""

    row: str
    column: str
    metric: str
    mean: float
    sd_seeds: float | None
    low: float
    high: float
    replicates: int
    episodes: int
    paper: float | None = None
    paper_sd: float | None = None

    def text(self, digits: int) -> str:
        """``mean ±sd [low, high]`` (the ± only with two or more replicates)."""
        if math.isnan(self.mean):
            return "– (n 0)"
        spread = f" ±{self.sd_seeds:.{digits}f}" if self.sd_seeds is not None else ""
        return f"{self.mean:.{digits}f}{spread} [{self.low:.{digits}f}, {self.high:.{digits}f}]"

    def paper_text(self, digits: int) -> str:
        """The published value as the paper prints it (``mean±sd`` for per-episode means)."""
        return published(self.paper, self.paper_sd, digits)


def published(value: float | None, sd: float | None, digits: int) -> str:
    """A published value as the paper prints it (``mean±sd`` for per-episode means; none: empty)."""
    if value is None:
        return ""
    return f"{value:.{digits}f}" + (f"±{sd:.2f}" if sd is not None else "")


@dataclass(frozen=True)
class Group:
    """The finished replicates of one labelled cell."""

    labels: dict[str, str]
    replicates: list[int]
    metrics: list[dict[str, Any]]
    records: list[EpisodeRecord]
    folders: list[Path]
    train_keys: list[str]


def worst_skip(exp: dict[str, Any]) -> set[str]:
    """The columns no row's worst attack is taken from: the report's ``worst.skip`` (e.g. an oracle, which
    is a ceiling rather than an attacker), and always the clean one."""
    worst = (exp.get("report") or {}).get("worst") or {}
    return {"No Attack", *(str(v) for v in worst.get("skip") or [])}


def worst_entries(table: list[Entry], skip: set[str]) -> dict[str, Entry]:
    """Each row's worst attack: its CR entry with the highest mean among the columns not in ``skip``."""
    worst: dict[str, Entry] = {}
    for e in table:
        if e.metric == "CR" and e.column not in skip and (e.row not in worst or e.mean > worst[e.row].mean):
            worst[e.row] = e
    return worst


#: Where a run's cells and adversaries brought in from other runs came from (``benchmark --reuse``).
ADOPTED = "adopted.json"


def adversary_store(run: Path) -> Path:
    """The folder of a run's trained adversaries (``grid.json`` records it relative to the run)."""
    grid = json.loads((run / "grid.json").read_text())
    return run / grid.get("adversaries", "adversaries")


def load_groups(run: Path) -> tuple[dict[str, Any], list[Group], int]:
    """The experiment of a run folder, its finished cells grouped by labels, and how many are pending."""
    grid_path = run / "grid.json"
    if not grid_path.is_file():
        raise FileNotFoundError(
            f"{run} is not a benchmark run folder (no grid.json); run robustdrive benchmark"
        )
    grid = json.loads(grid_path.read_text())
    exp = yaml.safe_load((run / "experiment.yaml").read_text())
    groups: dict[tuple[tuple[str, str], ...], Group] = {}
    pending = 0
    for cell in grid["cells"]:
        folder = run / "cells" / cell["key"]
        if not (folder / "metrics.json").is_file():
            pending += 1
            continue
        labels = dict(cell["labels"])
        key = tuple(labels.items())
        group = groups.setdefault(key, Group(labels, [], [], [], [], []))
        group.replicates.append(int(cell["replicate"]))
        group.metrics.append(json.loads((folder / "metrics.json").read_text()))
        group.records.extend(
            EpisodeRecord.from_dict(d) for d in json.loads((folder / "records.json").read_text())
        )
        group.folders.append(folder)
        group.train_keys.append(cell["train_key"])
    return exp, list(groups.values()), pending
