"""Figures (matplotlib, PNG): learning curves of the victim zoo."""

from __future__ import annotations

import csv
import io
from pathlib import Path


def _sr_cr_figure(
    out: Path, series: dict[str, list[dict[str, str]]], x: str, xlabel: str, what: str, episodes: object
) -> Path:
    """SR and CR against ``x`` for each named series of CSV rows, side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharex=True)
    for name, rows in series.items():
        for ax, key in zip(axes, ("SR", "CR"), strict=True):
            ax.plot([int(r[x]) for r in rows], [float(r[key]) for r in rows], marker="o", label=f"zoo:{name}")
    axes[0].set_title(f"{what} success rate ({episodes} seeded episodes a point)")
    axes[1].set_title(f"{what} collision rate")
    for ax in axes:
        ax.set_xlabel(xlabel)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def _recorded(names: list[str] | None, key: str) -> dict[str, list[dict[str, str]]]:
    """The CSV rows recorded under ``key`` in each zoo victim's metadata (victims without any skipped)."""
    from robustdrive import zoo

    series = {}
    for name in names or zoo.available():
        rows = list(csv.DictReader(io.StringIO(zoo.metadata(name).get(key, ""))))
        if rows:
            series[name] = rows
    return series


def zoo_learning_curves(out: Path, names: list[str] | None = None) -> Path:
    """Clean SR (and CR) against RL training steps for zoo victims, from their recorded curves."""
    series = _recorded(names, "curve")
    episodes = next(iter(series.values()))[0]["episodes"] if series else "?"
    return _sr_cr_figure(out, series, "timesteps", "training steps", "clean", episodes)


def zoo_imitation_curves(out: Path, names: list[str] | None = None) -> Path:
    """Check SR (and CR) of the DAgger clone after each round, for zoo victims that began by imitation."""
    from robustdrive import zoo

    series = _recorded(names, "imitation")
    configs = [zoo.metadata(n)["config"]["imitation"] for n in series]
    episodes = configs[0].get("check_episodes", "?") if configs else "?"
    return _sr_cr_figure(out, series, "round", "DAgger round", "DAgger clone: check", episodes)
