"""Packaged YAML configs (installed as ``robustdrive.configs``): scenarios, victims, attacks, experiments."""

from __future__ import annotations

from importlib import resources


def packaged(kind: str) -> list[str]:
    """The names of the packaged ``<kind>/<name>.yaml`` configs, sorted, so messages and ``--help`` list
    what ships rather than a copy that goes stale."""
    folder = resources.files(__name__).joinpath(kind)
    return sorted(p.name.removesuffix(".yaml") for p in folder.iterdir() if p.name.endswith(".yaml"))
