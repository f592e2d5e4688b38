"""Building the victim zoo: train each entry of ``configs/zoo.yaml`` and put its victim in the package.

The zoo ships slim checkpoints (:func:`robustdrive.victims.sb3.slim_sb3`: the actor a victim acts with);
the full training checkpoint (critics, optimisers, FNI's ensemble, and the replay buffer in
``checkpoints/``) stays in the run folder ``<runs_root>/NAME/<env>__<algo>__<seed>__<time>/``.
"""

from __future__ import annotations

import json
import logging
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from robustdrive.io import atomic_write_text
from robustdrive.runs import run_metadata
from robustdrive.victims.sb3 import slim_sb3
from robustdrive.victims.training import load_victim_config, train_victim
from robustdrive.zoo import entries, zoo_dir

log = logging.getLogger(__name__)


def build(names: list[str] | None, runs_root: Path, dest: Path | None = None) -> list[str]:
    """Train the named zoo victims (all by default); put each one's slim checkpoint and its metadata into
    the zoo (``dest``, default the package's), the full checkpoint staying in its run folder."""
    table = entries()
    todo = names or list(table)
    unknown = sorted(set(todo) - set(table))
    if unknown:
        raise ValueError(f"unknown zoo entries {unknown}; known: {sorted(table)}")
    dest = dest or zoo_dir()
    for name in todo:
        entry = table[name]
        if "harden" in entry:
            _build_hardened(name, entry, runs_root, dest)
            continue
        # A packaged victim config (configs/...), else the algorithm's default one.
        packaged = entry.get("config")
        path = Path(str(resources.files("robustdrive.configs").joinpath(packaged))) if packaged else None
        config = load_victim_config(
            entry["algo"], path, env=entry["env"], scenario=entry["scenario"], seed=entry["seed"]
        )
        run = train_victim(config, runs_root / name, command=f"robustdrive zoo build --only {name}")
        metrics = json.loads((run / "metrics.json").read_text())
        slim_sb3(run / "model.zip", dest / f"{name}.zip")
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
        atomic_write_text(dest / f"{name}.json", json.dumps(meta, indent=2) + "\n")
        log.info("zoo:%s built; its full training checkpoint stays in %s", name, run / "model.zip")
    return todo


def _build_hardened(name: str, entry: dict[str, Any], runs_root: Path, dest: Path) -> None:
    """A ``harden: BASE`` entry: ``robustdrive adversarial-train`` of ``zoo:BASE`` with the entry's config
    and seed; the last round's victim ships, with the last round's clean evaluation as its metadata."""
    from robustdrive import registry

    loop = registry.load(registry.PIPELINES, "adversarial-train")  # the module defenses.adversarial
    config = loop.load_loop_config(
        entry.get("config", "default"), seed=entry["seed"], rounds=entry.get("rounds")
    )
    run = runs_root / name
    summary = loop.adversarial_train(config, f"zoo:{entry['harden']}", run, say=log.info,
                                     command=f"robustdrive zoo build --only {name}")  # fmt: skip
    hardened = Path(summary["hardened"])
    last = json.loads((hardened.parent / "metrics.json").read_text())
    clean = json.loads((hardened.parent / "eval" / "none" / "metrics.json").read_text())
    slim_sb3(hardened, dest / f"{name}.zip")
    meta = {
        "name": name,
        "description": entry.get("description", ""),
        "config": {"algo": entry["algo"], "hardened_from": f"zoo:{entry['harden']}",
                   "adversarial_training": yaml.safe_load((run / "config.yaml").read_text())},
        "meta": run_metadata(),
        "clean": {k: clean[k] for k in ("episodes", "seeds", "scenario", "env", "metrics")},
        "hardening": {"rounds": summary["rounds"], "worst_attack": last["worst_attack"]},
    }  # fmt: skip
    atomic_write_text(dest / f"{name}.json", json.dumps(meta, indent=2) + "\n")
    log.info("zoo:%s built from zoo:%s; its rounds stay in %s", name, entry["harden"], run)
