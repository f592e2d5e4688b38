"""Figures (matplotlib, PNG): learning curves of the victim zoo."""

from __future__ import annotations

import csv
import io
from pathlib import Path


def zoo_learning_curves(out: Path, names: list[str] | None = None) -> Path:
    """Clean SR (and CR) against training steps for zoo victims, from their recorded curves."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from robustdrive import zoo

    names = names or zoo.available()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharex=True)
    for name in names:
        meta = zoo.metadata(name)
        rows = list(csv.DictReader(io.StringIO(meta["curve"])))
        steps = [int(r["timesteps"]) for r in rows]
        episodes = rows[0]["episodes"] if rows else "?"
        for ax, key in zip(axes, ("SR", "CR"), strict=True):
            ax.plot(steps, [float(r[key]) for r in rows], marker="o", label=f"zoo:{name}")
        axes[0].set_title(f"clean success rate ({episodes} seeded episodes a point)")
    axes[1].set_title("clean collision rate")
    for ax in axes:
        ax.set_xlabel("training steps")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
