"""Atomic writes, for every writer of results (the run folders of :mod:`robustdrive.runs`, caches).

A write goes to a temporary file beside its target, is flushed to disk and renamed over it, so a reader
(or a run killed at any moment, ``kill -9`` included) sees the old file or the whole new one, never a
part.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any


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
