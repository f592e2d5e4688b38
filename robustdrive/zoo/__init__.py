"""The victim zoo: small checkpoints shipped in the package, trained by ``robustdrive zoo build``.

``zoo:NAME`` resolves to ``robustdrive/zoo/NAME.zip``; ``NAME.json`` beside it records how it was
trained (settings, seed, command, versions) and its clean metrics (episodes, seeds, CIs). This module
only finds what is shipped (victims load through it); :mod:`robustdrive.zoo.builder` trains new entries.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

PREFIX = "zoo:"


def zoo_dir() -> Path:
    """Where the packaged checkpoints live."""
    return Path(str(resources.files("robustdrive.zoo")))


def entries() -> dict[str, dict[str, Any]]:
    """The recorded settings of every zoo victim (``configs/zoo.yaml``). A hardened entry (``harden:
    BASE``) drives in its base victim's env and scenario, which it takes from there."""
    text = resources.files("robustdrive.configs").joinpath("zoo.yaml").read_text()
    data: dict[str, dict[str, Any]] = yaml.safe_load(text)
    for entry in data.values():
        if "harden" in entry:
            base = data[entry["harden"]]
            entry.setdefault("env", base["env"])
            entry.setdefault("scenario", base["scenario"])
    return data


def available() -> list[str]:
    """Names of the zoo victims whose checkpoints ship with this install."""
    return sorted(p.stem for p in zoo_dir().glob("*.zip"))


def resolve(spec: str) -> Path:
    """The checkpoint path of ``zoo:NAME``, or a clear error listing what exists."""
    name = spec[len(PREFIX) :]
    path = zoo_dir() / f"{name}.zip"
    if not path.is_file():
        raise ValueError(f"no zoo victim {name!r}; available: {', '.join(available()) or 'none'}")
    return path


def metadata(name: str) -> dict[str, Any]:
    """The metadata recorded with a zoo victim."""
    path = zoo_dir() / f"{name}.json"
    if not path.is_file():
        raise ValueError(f"no metadata for zoo victim {name!r}")
    result: dict[str, Any] = json.loads(path.read_text())
    return result
