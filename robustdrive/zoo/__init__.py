"""The victim zoo: small checkpoints shipped in the package, trained by ``robustdrive zoo build``.

``zoo:NAME`` resolves to ``robustdrive/zoo/NAME.zip``; ``NAME.json`` beside it records how it was
trained (settings, seed, command, versions) and its clean metrics (episodes, seeds, CIs).
"""

from __future__ import annotations

import json
import shutil
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

PREFIX = "zoo:"


def zoo_dir() -> Path:
    """Where the packaged checkpoints live."""
    return Path(str(resources.files("robustdrive.zoo")))


def entries() -> dict[str, dict[str, Any]]:
    """The recorded settings of every zoo victim (``configs/zoo.yaml``)."""
    text = resources.files("robustdrive.configs").joinpath("zoo.yaml").read_text()
    data: dict[str, dict[str, Any]] = yaml.safe_load(text)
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


def build(names: list[str] | None, runs_root: Path, dest: Path | None = None) -> list[str]:
    """Train the named zoo victims (all by default) and copy checkpoint + metadata into the zoo."""
    from robustdrive.runs import run_metadata
    from robustdrive.training import load_victim_config, train_victim

    table = entries()
    todo = names or list(table)
    unknown = sorted(set(todo) - set(table))
    if unknown:
        raise ValueError(f"unknown zoo entries {unknown}; known: {sorted(table)}")
    dest = dest or zoo_dir()
    for name in todo:
        entry = table[name]
        # A packaged victim config (configs/...), else the algorithm's default one.
        packaged = entry.get("config")
        path = Path(str(resources.files("robustdrive.configs").joinpath(packaged))) if packaged else None
        config = load_victim_config(
            entry["algo"], path, env=entry["env"], scenario=entry["scenario"], seed=entry["seed"]
        )
        run = train_victim(config, runs_root / name, command=f"robustdrive zoo build --only {name}")
        metrics = json.loads((run / "metrics.json").read_text())
        shutil.copyfile(run / "model.zip", dest / f"{name}.zip")
        meta = {
            "name": name,
            "description": entry.get("description", ""),
            "config": yaml.safe_load((run / "config.yaml").read_text()),
            "meta": run_metadata(),
            "clean": {k: metrics[k] for k in ("episodes", "seeds", "scenario", "env", "metrics")},
            "train_seconds": metrics["train_seconds"],
            **{key: (run / f"{key}.csv").read_text() for key in ("curve", "imitation")
               if (run / f"{key}.csv").is_file()},
        }  # fmt: skip
        (dest / f"{name}.json").write_text(json.dumps(meta, indent=2) + "\n")
    return todo
