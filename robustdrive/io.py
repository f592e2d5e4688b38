"""Where results reach the disk: atomic writes and self-describing run folders, for every writer.

A write goes to a temporary file beside its target, is flushed to disk and renamed over it, so a reader
(or a run killed at any moment, ``kill -9`` included) sees the old file or the whole new one, never a
part. A run folder (a victim's training, an attack, a benchmark) holds its resolved settings, the
command lines that ran it and the versions that produced it; reopening it with other settings is
refused, so a rerun resumes a run and never mixes two.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import yaml

#: The files of a run folder that say what ran: settings, command lines, versions.
CONFIG = "config.yaml"
COMMAND = "command.txt"
META = "meta.json"


def fsync_file(path: Path) -> None:
    """Flush a written file to disk (before it is renamed into place)."""
    with path.open("rb") as fh:
        os.fsync(fh.fileno())


def atomic_write(path: Path, write: Callable[[Path], object]) -> None:
    """Produce ``path`` by ``write(tmp)`` on a temporary file beside it, flushed, then renamed over it.

    The temporary file keeps ``path``'s suffix, so writers that add a missing one (SB3's ``save``) write
    where they are told.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        fsync_file(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes files private; results are meant to be shared
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`atomic_write`)."""
    atomic_write(path, lambda tmp: tmp.write_text(text))


def stable_hash(data: Any) -> str:
    """A short hash of plain data, independent of key order: the name of a cached result."""
    payload = json.dumps(data, sort_keys=True, default=str)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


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
    from robustdrive.envs import sumo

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
) -> Path:
    """Create or reopen the run folder ``out`` for ``config``; returns it.

    A folder whose settings file differs from ``config`` (in the ``identity`` keys only, if given: a
    benchmark rerun may add replicates) holds another run and is refused with a one-line error. The
    settings are (re)written, the command line is appended to ``command.txt`` (one line a run of it) and
    ``meta.json`` is written by the first run.
    """
    out.mkdir(parents=True, exist_ok=True)
    path = out / config_name
    if path.is_file():
        previous = yaml.safe_load(path.read_text()) or {}
        keys = list(identity) if identity is not None else sorted(set(previous) | set(config))
        differ = [k for k in keys if previous.get(k) != config.get(k)]
        if differ:
            raise ValueError(
                f"{out} holds a run with other settings ({', '.join(differ)} differ); "
                "pass a new --out or delete it"
            )
    atomic_write_text(path, yaml.safe_dump(config, sort_keys=False))
    history = (out / COMMAND).read_text() if (out / COMMAND).is_file() else ""
    atomic_write_text(out / COMMAND, history + (command or shlex.join(sys.argv)) + "\n")
    if not (out / META).is_file():
        atomic_write_text(out / META, json.dumps(run_metadata(), indent=2))
    return out
