"""Experiment grids (YAML) run resumably on a local pool or Ray, and reported in the paper's layout."""

from robustdrive.experiments.grid import Cell, Experiment, ReportSpec, cache_key, expand
from robustdrive.experiments.report import write_report
from robustdrive.experiments.runner import EXECUTORS, run_benchmark

__all__ = [
    "EXECUTORS",
    "Cell",
    "Experiment",
    "ReportSpec",
    "cache_key",
    "expand",
    "run_benchmark",
    "write_report",
]
