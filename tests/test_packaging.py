"""The distribution lists every package and ships the configs (a non-editable install must work)."""

from __future__ import annotations

from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_folder_is_listed_in_pyproject() -> None:
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for top in ("robustdrive", "attacks", "defenses")
        for p in (ROOT / top).rglob("__init__.py")
    }
    assert found - listed == set(), "add these packages to [tool.setuptools] packages"
    assert "robustdrive.configs" in listed


def test_packaged_configs_resolve() -> None:
    from importlib import resources

    configs = resources.files("robustdrive.configs")
    for name in ("scenario/default.yaml", "scenario/yield.yaml", "victims/ppo.yaml", "zoo.yaml"):
        assert configs.joinpath(name).is_file(), name
