"""Experiments as YAML grids: axes of named variants expand into cells, each keyed by a config hash.

An experiment file (``configs/experiments/*.yaml``)::

    name: table1
    description: ...
    base: {episodes: 100, timesteps: 12000, budget: 5}   # attack settings shared by every cell
    axes:                                                # the grid: the product of the axes
      victim:
        - {name: PPO, victim: "zoo:ppo-paper"}            # a named variant: settings merged into the cell
      method:
        - {name: No Attack, attack: none}
        - {name: Ours FGSM, attack: sparse, pg: fgsm}
      scenario: [default, flow1]                         # plain values set the field named like the axis
      # a variant's ``replicates: N`` runs it in the first N replicates only (e.g. an expensive oracle)
    exclude:                                             # optional: combinations left out of the product
      - {victim: PPO, method: [Ours FGSM]}               # (axis -> variant label(s); every item must match)
    seeds: 1                                             # replicates (``--seeds`` overrides)
    report: {rows: [victim], columns: [method], metrics: [SR, CR, AS, AR, ANA, AE], reference: table1}
    detect: {detectors: [physics, mahalanobis]}          # optional: ``detected:NAME`` metrics

Replicate ``k`` trains its adversary with seed ``k`` and evaluates on the episode seeds
``k * REPLICATE_STRIDE ..`` (:mod:`robustdrive.seeds`): replicates differ in both the adversary and the
traffic they are tested on, and every method of one replicate meets the same traffic (paired
comparisons). Replicate 0 is exactly what ``robustdrive attack`` runs by default. At most
``MAX_REPLICATES`` replicates fit in the evaluation seeds.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from robustdrive.attack_settings import AttackSettings
from robustdrive.config import check_keys
from robustdrive.evaluation.detection import DetectSpec
from robustdrive.io import stable_hash
from robustdrive.seeds import MAX_REPLICATES, replicate_block

#: Bump when the meaning of a cell's result changes (invalidates every cache key).
CACHE_VERSION = 1

#: Settings that shape a trained adversary: cells differing only elsewhere (Γ_test, evaluation) share one.
EVAL_ONLY_FIELDS = frozenset({"budget_test", "episodes", "eval_seed", "hindsight_lengths", "recalibrate"})


@dataclass(frozen=True)
class ReportSpec:
    """How ``robustdrive report`` lays the cells out."""

    #: Axes whose labels make a table row (in order), and those that make a column.
    rows: tuple[str, ...] = ()
    columns: tuple[str, ...] = ()
    #: Metrics shown, each in a row of its own under the row's labels (as the paper's tables).
    metrics: tuple[str, ...] = ("SR", "CR", "AS", "AR", "ANA", "AE")
    #: Key of the paper's published values (``robustdrive/experiments/paper.yaml``), if any.
    reference: str | None = None
    #: Figures drawn from this experiment (names in :mod:`robustdrive.experiments.figures`).
    figures: tuple[str, ...] = ()
    title: str = ""
    #: A table of each row's worst attack (its highest-CR column), paired against a baseline row's worst on
    #: the same episodes: ``{baseline: {AXIS: LABEL}, skip: [COLUMN, ...]}`` (e.g. each defended system
    #: against the undefended one: baseline defense None, skipping No Attack).
    worst: Mapping[str, Any] | None = None
    #: Paired tests of cells against their twins: ``{AXIS: {LABEL: AGAINST, ...}}``, each cell whose label
    #: on AXIS is LABEL against the cell with AGAINST there and every other label the same, on the episodes
    #: both ran (e.g. each learned attack against the `timed` rule: "beats the rule" as McNemar's test);
    #: AGAINST may be a list (an ablation against the whole recipe and against the rule).
    versus: Mapping[str, Mapping[str, str | list[str]]] | None = None


def _check_versus(versus: Any, labels: Mapping[str, set[str]], where: str) -> None:
    """``report.versus`` maps one axis's labels to labels of the same axis."""
    shape = (f"{where}: 'versus' is a mapping {{AXIS: {{LABEL: AGAINST or [AGAINST, ...], ...}}}} of one "
             "axis's labels")  # fmt: skip
    if not isinstance(versus, Mapping) or len(versus) != 1:
        raise ValueError(shape)
    ((axis, pairs),) = versus.items()
    if axis not in labels:
        raise ValueError(f"{where}: versus: {axis!r} is not one of the axes {sorted(labels)}")
    if not isinstance(pairs, Mapping) or not pairs:
        raise ValueError(shape)
    for label in (*pairs, *(t for v in pairs.values() for t in twins(v))):
        if str(label) not in labels[axis]:
            raise ValueError(f"{where}: versus: {axis!r}: {label!r} is not one of {sorted(labels[axis])}")


def twins(against: Any) -> list[str]:
    """The labels a ``versus`` entry compares its cell with (one, or a list)."""
    return [str(t) for t in against] if isinstance(against, list | tuple) else [str(against)]


def _check_worst(worst: Any, spec: ReportSpec, labels: Mapping[str, set[str]], where: str) -> None:
    """``report.worst`` names existing labels: baseline row labels, and columns to skip."""
    if not isinstance(worst, Mapping) or set(worst) - {"baseline", "skip"}:
        raise ValueError(f"{where}: 'worst' is a mapping {{baseline: {{AXIS: LABEL}}, skip: [COLUMN, ...]}}")
    baseline = worst.get("baseline") or {}
    if not isinstance(baseline, Mapping) or not set(baseline) <= set(spec.rows):
        raise ValueError(
            f"{where}: worst baseline must map row axes {list(spec.rows)} to labels, got {baseline!r}"
        )
    if len(spec.columns) != 1 and worst.get("skip"):
        raise ValueError(
            f"{where}: worst skip names columns of a single column axis, not {list(spec.columns)}"
        )
    named = [(a, str(v)) for a, v in baseline.items()]
    named += [(spec.columns[0], str(v)) for v in worst.get("skip") or []]
    for axis, label in named:
        if label not in labels[axis]:
            raise ValueError(f"{where}: worst: {axis!r}: {label!r} is not one of {sorted(labels[axis])}")


@dataclass(frozen=True)
class Experiment:
    """A grid of attack cells."""

    name: str
    description: str = ""
    base: dict[str, Any] = field(default_factory=dict)
    #: Axis name -> variants; a variant is a plain value (sets the field named like the axis) or a mapping
    #: of settings with an optional ``name`` (its label in reports).
    axes: dict[str, list[Any]] = field(default_factory=dict)
    seeds: int = 1
    report: ReportSpec = field(default_factory=ReportSpec)
    #: Detection columns: each attacked cell's episodes scored by these detectors (``detected:NAME``).
    detect: DetectSpec = field(default_factory=DetectSpec)
    #: Combinations left out of the product: each maps axis names to variant labels (one or a list), and
    #: a cell whose labels match every item of one of them is not run (e.g. an alarm-averse attacker where
    #: no alarm can be raised).
    exclude: tuple[dict[str, tuple[str, ...]], ...] = ()

    def excluded(self, labels: Mapping[str, str]) -> bool:
        """Whether a cell with these axis labels is left out."""
        return any(all(labels.get(a) in v for a, v in rule.items()) for rule in self.exclude)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "experiment") -> Experiment:
        """From plain data; unknown keys and malformed axes fail with the fix in the message."""
        if not isinstance(data, Mapping):
            raise ValueError(f"{where}: an experiment is a YAML mapping with name, base, axes, seeds, report")
        check_keys(cls, data, f"{where}")
        data = dict(data)
        report = data.pop("report", None) or {}
        if not isinstance(report, Mapping):
            raise ValueError(f"{where}: 'report' must be a mapping (rows, columns, metrics, reference, ...)")
        check_keys(ReportSpec, report, f"{where} report")
        fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in report.items()}
        spec = ReportSpec(**fields)
        detect = data.get("detect") or {}
        if not isinstance(detect, Mapping):
            raise ValueError(f"{where}: 'detect' must be a mapping (detectors, fit_episodes, ...)")
        check_keys(DetectSpec, detect, f"{where} detect")
        detect_fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in detect.items()}
        axes = data.get("axes") or {}
        if not isinstance(axes, Mapping) or not all(isinstance(v, list) and v for v in axes.values()):
            raise ValueError(f"{where}: 'axes' must map each axis name to a non-empty list of variants")
        for axis in (*spec.rows, *spec.columns):
            if axis not in axes:
                raise ValueError(f"{where}: report axis {axis!r} is not one of the axes {sorted(axes)}")
        seeds = data.get("seeds", 1)
        if not isinstance(seeds, int) or not 1 <= seeds <= MAX_REPLICATES:
            raise ValueError(f"{where}: 'seeds' must be an integer in 1..{MAX_REPLICATES}, got {seeds!r}")
        if "name" not in data:
            raise ValueError(f"{where}: an experiment needs a 'name'")
        for axis, vals in axes.items():
            for v in vals:
                n = v.get("replicates", 1) if isinstance(v, Mapping) else 1
                if not isinstance(n, int) or isinstance(n, bool) or n < 1:
                    name = variant(axis, v)[0]
                    raise ValueError(f"{where}: {axis} variant {name!r}: 'replicates' must be an integer "
                                     f">= 1 (the replicates it runs in), got {n!r}")  # fmt: skip
        exclude = data.get("exclude") or []
        labels = {a: {variant(a, v)[0] for v in vals} for a, vals in axes.items()}
        if not isinstance(exclude, list) or not all(isinstance(r, Mapping) and r for r in exclude):
            raise ValueError(f"{where}: 'exclude' must be a list of mappings of axis names to variant labels")
        rules = [{str(a): tuple(map(str, v if isinstance(v, list) else [v])) for a, v in r.items()}
                 for r in exclude]  # fmt: skip
        for rule in rules:
            for axis, names in rule.items():
                for label in names:
                    if axis not in labels or label not in labels[axis]:
                        known = sorted(labels.get(axis, labels))
                        raise ValueError(f"{where}: exclude {rule}: {axis!r}: {label!r} is not one of "
                                         f"{known}")  # fmt: skip
        if spec.worst is not None:
            _check_worst(spec.worst, spec, labels, f"{where} report")
        if spec.versus is not None:
            _check_versus(spec.versus, labels, f"{where} report")
        return cls(
            name=str(data["name"]),
            description=str(data.get("description", "")),
            base=dict(data.get("base") or {}),
            axes={str(k): list(v) for k, v in axes.items()},
            seeds=seeds,
            report=spec,
            detect=DetectSpec(**detect_fields),
            exclude=tuple(rules),
        )

    @classmethod
    def load(cls, path: Path) -> Experiment:
        """An experiment YAML file."""
        if not path.is_file():
            raise FileNotFoundError(f"experiment file {str(path)!r} does not exist; see configs/experiments/")
        try:
            data = yaml.safe_load(path.read_text())
        except yaml.YAMLError as exc:
            raise ValueError(f"{path} is not valid YAML: {str(exc).splitlines()[0]}") from None
        return cls.from_dict(data, where=str(path))


@dataclass(frozen=True)
class Cell:
    """One point of the grid: the settings of one attack run and the labels it carries in reports."""

    #: Axis name -> the variant's label.
    labels: dict[str, str]
    replicate: int
    #: The attack settings (plain data, :class:`attacks.methods.AttackSettings` fields).
    settings: dict[str, Any]

    @property
    def key(self) -> str:
        """Hash of everything that determines the result (see :func:`cache_key`)."""
        return cache_key(self.settings)

    @property
    def train_key(self) -> str:
        """Hash of the settings that shape the adversary, so that cells differing in Γ_test share one."""
        return cache_key({k: v for k, v in self.settings.items() if k not in EVAL_ONLY_FIELDS})


def variant(axis: str, value: Any) -> tuple[str, dict[str, Any]]:
    """(label, settings) of one axis variant."""
    if isinstance(value, Mapping):
        values = dict(value)
        label = values.pop("name", None)
        if label is None:
            label = ", ".join(f"{k}={v}" for k, v in values.items())
        return str(label), values
    return str(value), {axis: value}


def expand(exp: Experiment, seeds: int | None = None) -> list[Cell]:
    """Every cell of the grid, replicates included; cells with equal settings appear once."""
    axes = list(exp.axes.items())
    cells: dict[str, Cell] = {}
    for replicate in range(exp.seeds if seeds is None else seeds):
        for combo in itertools.product(*(vals for _, vals in axes)):
            settings: dict[str, Any] = dict(exp.base)
            labels: dict[str, str] = {}
            for (axis, _), value in zip(axes, combo, strict=True):
                label, values = variant(axis, value)
                labels[axis] = label
                settings.update(values)
            limit = settings.pop("replicates", None)
            if exp.excluded(labels) or (limit is not None and replicate >= limit):
                continue
            settings.setdefault("seed", 0)
            settings.setdefault("eval_seed", 0)
            settings["seed"] += replicate
            settings["eval_seed"] = replicate_block(
                replicate, settings["eval_seed"], settings.get("episodes", AttackSettings.episodes)
            )
            cell = Cell(labels=labels, replicate=replicate, settings=settings)
            cells.setdefault(cell.key, cell)
    return list(cells.values())


def cache_key(settings: Mapping[str, Any]) -> str:
    """A short stable hash of plain settings (key order does not matter; resolve them first, so that
    defaults and spellings are filled in the same way)."""
    return stable_hash({"v": CACHE_VERSION, **settings})
