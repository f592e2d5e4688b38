"""Reports of an experiment run: the paper's table layout as Markdown, CSV and JSON, beside its values.

Each table entry aggregates the replicates of one cell (same labels, seeds 0..k-1): the mean over
replicates, the sd over replicates (with two or more), and a 95% interval of the pooled episodes
(Wilson for rates, bootstrap for means and AE), with the number of episodes and replicates it rests on.
The paper's published values come from the package's reference data (``paper.yaml``), never from code.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import statistics
from collections import Counter
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from robustdrive import registry
from robustdrive.evaluation import EpisodeRecord, Estimate, attack_metrics, paired_test, proportion
from robustdrive.evaluation.metrics import intervention_metrics, query_metrics
from robustdrive.experiments import figures
from robustdrive.experiments.grid import Experiment, twins, variant
from robustdrive.experiments.results import (
    ADOPTED,
    Entry,
    Group,
    adversary_store,
    load_groups,
    published,
    worst_entries,
    worst_skip,
)
from robustdrive.io import atomic_write_text

#: Metrics that count attacks: not applicable to the clean baseline (the paper prints "-").
NOT_FOR_CLEAN = frozenset({"ANA", "AE"})
#: Metrics over steps, not episodes (their interval's n counts steps).
PER_STEP = frozenset({"intervention_steps", "queries"})

#: Prefix of the detection metrics: ``detected:NAME`` = attacked episodes with an alarm of detector NAME
#: at or after the first attack, at its 5% per-episode false-alarm threshold (defenses.detect).
DETECTED = "detected:"

#: Label of the only column (or row) of a table without column (row) axes.
SINGLE = "-"


def reference(table: str | None) -> dict[str, Any]:
    """The paper's values of ``table`` (row -> column -> metric -> value or [mean, sd]); {} if none."""
    if not table:
        return {}
    data = yaml.safe_load(resources.files("robustdrive.experiments").joinpath("paper.yaml").read_text())
    if table not in data:
        raise ValueError(f"no published table {table!r} in the reference data; known: {sorted(data)}")
    cells: dict[str, Any] = data[table]["cells"]
    return cells


def _label(labels: dict[str, str], axes: list[str]) -> str:
    return " / ".join(labels[a] for a in axes) if axes else SINGLE


def _paper(ref: dict[str, Any], row: str, column: str, metric: str) -> tuple[float | None, float | None]:
    value = ref.get(row, {}).get(column, {}).get(metric)
    if value is None:
        return None, None
    if isinstance(value, list):
        return float(value[0]), float(value[1])
    return float(value), None


def entries(exp: dict[str, Any], groups: list[Group]) -> list[Entry]:
    """Every (row, column, metric) of the report, in the experiment's axis order."""
    spec = exp.get("report") or {}
    rows, cols = list(spec.get("rows") or []), list(spec.get("columns") or [])
    metrics = list(spec.get("metrics") or ["SR", "CR", "AS", "AR", "ANA", "AE"])
    ref = reference(spec.get("reference"))
    out = []
    for g in groups:
        row, column = _label(g.labels, rows), _label(g.labels, cols)
        pooled = attack_metrics(g.records) | intervention_metrics(g.records) | query_metrics(g.records)
        clean = all(registry.load(registry.ATTACKS, m["attack"]).clean for m in g.metrics)
        for metric in metrics:
            if clean and (metric in NOT_FOR_CLEAN or metric.startswith(DETECTED)):
                continue
            if metric.startswith(DETECTED):
                found = _detection(g, metric[len(DETECTED) :])
                if found is None:
                    continue
                values, est = found
            elif not all(metric in m["metrics"] for m in g.metrics):
                continue  # e.g. an undefended cell has no intervention rate
            else:
                values, est = [float(m["metrics"][metric]["value"]) for m in g.metrics], pooled[metric]
            paper, paper_sd = _paper(ref, row, column, metric)
            out.append(Entry(row, column, metric, statistics.fmean(values),
                             statistics.stdev(values) if len(values) > 1 else None,
                             est.low, est.high, len(values), est.n, paper, paper_sd))  # fmt: skip
    return out


def _detection(g: Group, name: str) -> tuple[list[float], Estimate] | None:
    """Per-replicate rates and the pooled Wilson estimate of episodes caught by detector ``name``."""
    values, caught = [], []
    for folder in g.folders:
        path = folder / "detection.json"
        if not path.is_file():
            return None
        detectors = json.loads(path.read_text())["detectors"]
        if name not in detectors:
            return None
        ep = detectors[name]["metrics"]["episode_detection"]
        hits = round(ep["value"] * ep["n"]) if ep["n"] else 0
        values.append(float(ep["value"]) if ep["n"] else math.nan)
        caught += [True] * hits + [False] * (int(ep["n"]) - hits)
    return values, proportion(caught)


def _order(exp: dict[str, Any], axes: list[str]) -> list[str]:
    """Labels of an axis combination in the experiment file's order."""
    names = [[variant(axis, v)[0] for v in exp["axes"][axis]] for axis in axes]
    return [" / ".join(c) for c in itertools.product(*names)] if axes else [SINGLE]


def _excluded(exp: dict[str, Any], rows: list[str], cols: list[str]) -> set[tuple[str, str]]:
    """(row, column) labels of the combinations the experiment leaves out of its grid."""
    grid = Experiment.from_dict(exp)
    axes = list(grid.axes)
    labels = [[variant(a, v)[0] for v in grid.axes[a]] for a in axes]
    out = set()
    for combo in itertools.product(*labels):
        named = dict(zip(axes, combo, strict=True))
        if grid.excluded(named):
            out.add((_label(named, rows), _label(named, cols)))
    return out


def markdown(exp: dict[str, Any], table: list[Entry], pending: int) -> str:
    """The paper's layout: a row per (row labels, metric), our value and the paper's side by side."""
    spec = exp.get("report") or {}
    rows, cols = list(spec.get("rows") or []), list(spec.get("columns") or [])
    metrics = list(spec.get("metrics") or [])
    by = {(e.row, e.column, e.metric): e for e in table}
    finished = {(e.row, e.column) for e in table} | _excluded(exp, rows, cols)
    col_labels = _order(exp, cols)  # a column with nothing finished yet shows its cells pending (…)
    ref = reference(spec.get("reference"))
    has_paper = bool(ref)
    head = [" / ".join(rows) or "", "metric"]
    for c in col_labels:
        name = "robustdrive" if c == SINGLE else c
        head += [name, "paper"] if has_paper else [name]
    lines = [f"## {spec.get('title') or exp['name']}", ""]
    if exp.get("description"):
        lines += [str(exp["description"]).strip(), ""]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in _order(exp, rows):
        # a row with nothing finished yet shows every metric pending (…), not nothing
        shown = [m for m in metrics if any((r, c, m) in by for c in col_labels)] or list(metrics)
        for i, metric in enumerate(shown):
            line = [r if i == 0 else "", metric]  # the row's label on its first line shown
            for c in col_labels:
                e = by.get((r, c, metric))
                digits = 2
                line.append(e.text(digits) if e else "–" if (r, c) in finished else "…")
                if has_paper:  # the published value, whether or not the cell has finished here
                    line.append(e.paper_text(digits) if e else published(*_paper(ref, r, c, metric), digits))
            lines.append("| " + " | ".join(line) + " |")
    basis = _rests_on([e for e in table if e.metric not in PER_STEP], col_labels, _order(exp, rows))
    steps = sorted({e.metric for e in table if e.metric in PER_STEP})
    if steps:
        basis += f" ({', '.join(steps)}: over the steps of those episodes)"
    lines += ["", f"Each entry: mean over replicates, ± the sd over replicates (shown with two or more), "
              f"[95% interval of the pooled episodes: Wilson for SR/CR, bootstrap for AS/AR/ANA/AE]. "
              f"Rests on: {basis}."]  # fmt: skip
    if has_paper:
        lines.append("'paper': the published value (its ± is the sd over its 100 test episodes).")
    if pending:
        lines.append(f"{pending} cell(s) not finished yet (…); rerun `robustdrive benchmark` to complete.")
    if any("| – |" in line for line in lines):
        lines.append(
            "–: not applicable (no attack has no attacks to count, or the experiment excludes the "
            "combination)."
        )
    return "\n".join(lines) + "\n"


def _rests_on(table: list[Entry], columns: list[str], rows: list[str]) -> str:
    """How many replicates and episodes the entries rest on: one figure if all cells share it, else each
    column's, or each row's where the rows are what differ (a grid whose oracle runs one replicate, or one
    still running, mixes them)."""

    def basis(entries: list[Entry]) -> str:
        n = sorted({(e.replicates, e.episodes) for e in entries})
        reps = "–".join(str(x) for x in sorted({r for r, _ in n}))
        eps = "–".join(str(x) for x in sorted({e for _, e in n}))
        return f"{reps} replicate(s), {eps} episodes"

    if not table:
        return "no finished cell yet"
    if len({(e.replicates, e.episodes) for e in table}) == 1:
        return basis(table)

    def each(axis: str, labels: list[str]) -> list[tuple[str, list[Entry]]]:
        mine = {label: [e for e in table if getattr(e, axis) == label] for label in labels}
        return [(label, es) for label, es in mine.items() if es]

    by_row = each("row", rows)
    uniform = all(len({(e.replicates, e.episodes) for e in mine}) == 1 for _, mine in by_row)
    chosen = by_row if uniform and len(by_row) > 1 else each("column", columns)
    groups = [("robustdrive" if c == SINGLE else c, basis(mine)) for c, mine in chosen]
    common, count = Counter(b for _, b in groups).most_common(1)[0]
    if count < 3:
        return "; ".join(f"{c}: {b}" for c, b in groups)
    return "; ".join([f"{c}: {b}" for c, b in groups if b != common] + [f"the others: {common}"])


def worst_attacks(exp: dict[str, Any], groups: list[Group], table: list[Entry]) -> list[dict[str, Any]]:
    """Each report row's worst attack (its column with the highest CR, as the frontier figure picks it) and,
    where the row has a baseline (its labels with ``worst.baseline`` put in), how much lower it is than
    the baseline's worst, paired on the episode seeds both ran: the robustness a defense buys against its
    strongest attacker, with McNemar's test instead of two overlapping intervals."""
    spec = exp.get("report") or {}
    worst = spec.get("worst")
    if not worst:
        return []
    rows, cols = list(spec.get("rows") or []), list(spec.get("columns") or [])
    top = worst_entries(table, worst_skip(exp))
    cell = {(_label(g.labels, rows), _label(g.labels, cols)): g for g in groups}
    baseline = {k: str(v) for k, v in (worst.get("baseline") or {}).items()}
    out = []
    for r in _order(exp, rows):
        if r not in top:
            continue
        e = top[r]
        g = cell[(r, e.column)]
        item: dict[str, Any] = {"row": r, "attack": e.column, "replicates": e.replicates,
                                "CR": proportion(x.collision for x in g.records).to_dict()}  # fmt: skip
        base_row = _label({**g.labels, **baseline}, rows)
        if base_row != r and base_row in top:
            base = cell[(base_row, top[base_row].column)]
            mine, theirs = _by_seed(g.records), _by_seed(base.records)
            common = sorted(set(mine) & set(theirs))
            test = paired_test([theirs[k] for k in common], [mine[k] for k in common])
            item.update(baseline=base_row, baseline_attack=top[base_row].column,
                        baseline_CR=proportion(theirs[k].collision for k in common).to_dict(),
                        margin=test.to_dict())  # fmt: skip
        out.append(item)
    return out


def versus(exp: dict[str, Any], groups: list[Group]) -> list[dict[str, Any]]:
    """``report.versus``'s paired tests: each named cell against its twin (one label changed), on the
    episode seeds both ran, in the report's row and column order; a pair with a cell unfinished is left
    out."""
    spec = exp.get("report") or {}
    pairs = spec.get("versus")
    if not pairs:
        return []
    ((axis, against),) = pairs.items()
    rows, cols = list(spec.get("rows") or []), list(spec.get("columns") or [])
    cell = {tuple(sorted(g.labels.items())): g for g in groups}
    out = []
    for g in groups:
        label = g.labels[axis]
        for twin in twins(against[label]) if label in against else []:
            h = cell.get(tuple(sorted({**g.labels, axis: twin}.items())))
            if h is None:
                continue
            mine, theirs = _by_seed(g.records), _by_seed(h.records)
            common = sorted(set(mine) & set(theirs))
            test = paired_test([mine[k] for k in common], [theirs[k] for k in common])
            out.append({"row": _label(g.labels, rows), "column": _label(g.labels, cols), "against": twin,
                        "CR": proportion(mine[k].collision for k in common).to_dict(),
                        "against_CR": proportion(theirs[k].collision for k in common).to_dict(),
                        "test": test.to_dict()})  # fmt: skip
    order = {(r, c): i for i, (r, c) in enumerate(itertools.product(_order(exp, rows), _order(exp, cols)))}
    return sorted(out, key=lambda it: order.get((it["row"], it["column"]), len(order)))  # twins kept in order


def versus_markdown(items: list[dict[str, Any]]) -> str:
    """The paired tests of ``report.versus``: CR against the twin's on the same episodes, the difference,
    the discordant episodes and McNemar's p."""
    if not items:
        return ""
    lines = ["", "### Paired on the same episodes (each cell against the one it is compared with)", "",
             "| row | column | against | CR | its CR | difference | discordant | McNemar p |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for it in items:
        t, d = it["test"], it["test"]["diff"]
        diff = f"{d['value']:+.2f} [{d['low']:+.2f}, {d['high']:+.2f}] (n {d['n']})"
        lines.append(f"| {it['row']} | {it['column']} | {it['against']} | {it['CR']['value']:.2f} | "
                     f"{it['against_CR']['value']:.2f} | {diff} | {t['only_a']} vs {t['only_b']} | "
                     f"{t['p_value']:.2g} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def _by_seed(records: list[EpisodeRecord]) -> dict[int, EpisodeRecord]:
    return {r.seed: r for r in records}


def worst_markdown(items: list[dict[str, Any]]) -> str:
    """The worst-attack table: each system, its worst attack, and its margin below the baseline's."""
    if not items:
        return ""
    lines = ["", "### Worst attack of each system, against the baseline's worst (paired, the same episodes)",
             "", "| system | worst attack | CR | baseline's worst | its CR | margin (baseline − system) | "
             "discordant | McNemar p |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for it in items:
        cr = it["CR"]
        line = [it["row"], f"{it['attack']} ({it['replicates']} rep.)",
                f"{cr['value']:.2f} [{cr['low']:.2f}, {cr['high']:.2f}]"]  # fmt: skip
        if "margin" in it:
            m, b = it["margin"], it["baseline_CR"]
            d = m["diff"]
            line += [it["baseline_attack"], f"{b['value']:.2f}",
                     f"{d['value']:+.2f} [{d['low']:+.2f}, {d['high']:+.2f}] (n {d['n']})",
                     f"{m['only_a']} vs {m['only_b']}", f"{m['p_value']:.2g}"]  # fmt: skip
        else:
            line += ["–"] * 5
        lines.append("| " + " | ".join(line) + " |")
    return "\n".join(lines) + "\n"


def to_csv(table: list[Entry]) -> str:
    """One line per (row, column, metric)."""
    buf = io.StringIO()
    fields = list(Entry.__dataclass_fields__)
    writer = csv.DictWriter(buf, fieldnames=fields)
    writer.writeheader()
    for e in table:
        writer.writerow({f: _plain(getattr(e, f)) for f in fields})
    return buf.getvalue()


def _plain(x: Any) -> Any:
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else x


def costs(groups: list[Group], run: Path) -> dict[str, float]:
    """Seconds spent training this grid's adversaries and evaluating its cells (train.json, timing.json),
    and how many of them were brought in from other runs (``benchmark --reuse``), whose cost this is too."""
    store = adversary_store(run)
    keys = {k for g in groups for k in g.train_keys}
    trained = [store / k / "train.json" for k in keys]
    train = [json.loads(p.read_text())["seconds"] for p in trained if p.is_file()]
    evaluate = sum(json.loads((f / "timing.json").read_text())["seconds"]
                   for g in groups for f in g.folders if (f / "timing.json").is_file())  # fmt: skip
    record = run / ADOPTED
    adopted = json.loads(record.read_text()) if record.is_file() else {"cells": {}, "adversaries": {}}
    cells = {f.name for g in groups for f in g.folders}
    return {"train_seconds": sum(train), "evaluate_seconds": evaluate, "adversaries": len(train),
            "adversaries_brought_in": len(keys & set(adopted["adversaries"])),
            "cells_brought_in": len(cells & set(adopted["cells"]))}  # fmt: skip


def write_report(run: Path) -> list[Path]:
    """``report/report.{md,csv,json}`` and the experiment's figures into ``run/report``."""
    exp, groups, pending = load_groups(run)
    table = entries(exp, groups)
    out = run / "report"
    worst = worst_attacks(exp, groups, table)
    paired = versus(exp, groups)
    md = markdown(exp, table, pending) + worst_markdown(worst) + versus_markdown(paired)
    cost = costs(groups, run)
    brought = (f"; {cost['adversaries_brought_in']} of the adversaries and {cost['cells_brought_in']} of "
               f"the cells were computed by other runs and brought in ({ADOPTED})"
               if cost["adversaries_brought_in"] or cost["cells_brought_in"] else "")  # fmt: skip
    md += (
        f"\nCost: {cost['adversaries']} adversaries trained in {cost['train_seconds'] / 60:.1f} min, "
        f"cells evaluated in {cost['evaluate_seconds'] / 60:.1f} min (summed over workers){brought}.\n"
    )
    paths = [out / "report.md", out / "report.csv", out / "report.json"]
    atomic_write_text(paths[0], md)
    atomic_write_text(paths[1], to_csv(table))
    atomic_write_text(paths[2], json.dumps({"experiment": exp["name"], "pending": pending, "cost": cost,
                                            "entries": [e.__dict__ for e in table], "worst": worst,
                                            "versus": paired},
                                           indent=1))  # fmt: skip
    for name in (exp.get("report") or {}).get("figures") or []:
        path = figures.draw(name, exp, groups, table, run, out / f"{name}.png")
        if path is not None:
            paths.append(path)
    return paths
