"""Self-describing run folders, one set-up for every kind of run (victim training, attack, benchmark).

A run folder holds its resolved settings, the command lines that ran it and the versions that produced
it; reopening it with other settings is refused, so a rerun resumes a run and never mixes two. Its files
are written atomically (:mod:`robustdrive.io`).
"""

from __future__ import annotations

import json
import platform
import shlex
import subprocess
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml

from robustdrive.envs import sumo
from robustdrive.io import atomic_write_text

#: The files of a run folder that say what ran: settings, command lines, versions.
CONFIG = "config.yaml"
COMMAND = "command.txt"
META = "meta.json"


def _git_revision() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).parent,
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def run_metadata() -> dict[str, Any]:
    """Versions and revision that produced a run."""
    import gymnasium
    import stable_baselines3
    import torch

    from robustdrive import __version__

    return {
        "robustdrive": __version__,
        "git_revision": _git_revision(),
        "sumo": sumo.version(),
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "python": platform.python_version(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def open_run(
    out: Path,
    config: dict[str, Any],
    command: str | None = None,
    *,
    config_name: str = CONFIG,
    identity: Iterable[str] | None = None,
    extendable: Iterable[str] = (),
) -> Path:
    """Create or reopen the run folder ``out`` for ``config``; returns it.

    A folder whose settings file differs from ``config`` (in the ``identity`` keys only, if given: a
    benchmark rerun may add replicates; never in the ``extendable`` ones: a loop rerun may add rounds)
    holds another run and is refused with a one-line error. The settings are (re)written, the command line
    is appended to ``command.txt`` (one line a run of it) and ``meta.json`` is written by the first run.
    """
    out.mkdir(parents=True, exist_ok=True)
    path = out / config_name
    if path.is_file():
        previous = yaml.safe_load(path.read_text()) or {}
        compared = (set(identity) if identity is not None else set(previous) | set(config)) - set(extendable)
        differ = [f"{k}: {previous.get(k)!r} there, {config.get(k)!r} here" for k in sorted(compared)
                  if previous.get(k) != config.get(k)]  # fmt: skip
        if differ:
            raise ValueError(
                f"{out} holds a run with other settings ({'; '.join(differ)}); pass a new --out or delete it"
            )
    atomic_write_text(path, yaml.safe_dump(config, sort_keys=False))
    history = (out / COMMAND).read_text() if (out / COMMAND).is_file() else ""
    atomic_write_text(out / COMMAND, history + (command or shlex.join(sys.argv)) + "\n")
    if not (out / META).is_file():
        atomic_write_text(out / META, json.dumps(run_metadata(), indent=2))
    return out
