"""Named plug-ins found through entry points, so a user's package can add its own.

The core never imports ``attacks`` or ``defenses``: the CLI and the experiment runner look plug-ins up
by name in entry-point groups (``[project.entry-points."robustdrive.attacks"]`` and friends), which our
own attacks fill exactly as a third-party package would.
"""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import Any

ATTACKS = "robustdrive.attacks"
PERTURBATIONS = "robustdrive.perturbations"
DETECTORS = "robustdrive.detectors"
#: Runtime defenses (:mod:`robustdrive.defense`): repair, smoothing, detect-and-fallback.
DEFENSES = "robustdrive.defenses"
#: The pipelines the core runs by name: ``attack`` (:mod:`attacks.runner`: train, evaluate, write a run
#: folder) and ``detect`` (:mod:`defenses.detect`: fit detectors, measure an attack's detection).
PIPELINES = "robustdrive.pipelines"


def names(group: str) -> list[str]:
    """The registered names of a group, sorted."""
    return sorted({ep.name for ep in entry_points(group=group)})


def load(group: str, name: str) -> Any:
    """The object registered as ``name`` in ``group``; a one-line error lists the known names."""
    for ep in entry_points(group=group):
        if ep.name == name:
            return ep.load()
    known = ", ".join(names(group)) or "none (is robustdrive installed with `pip install -e .`?)"
    kind = group.rsplit(".", 1)[-1].rstrip("s")
    raise ValueError(f"unknown {kind} {name!r}; registered: {known}")
