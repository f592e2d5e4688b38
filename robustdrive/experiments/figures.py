"""The paper's figures from a benchmark run (matplotlib, PNG), our values with 95% intervals.

- ``fig3``: CR and ANA of the sparse adversary per victim, FGSM vs PGD (columns named ``Ours ...``),
  the paper's values as black ticks;
- ``fig4``: the adversary's training reward (1 per collision) against steps, one curve per Γ, smoothed
  with a moving average as the paper's convolution;
- ``fig5``: CR (and ANA) against Γ_test, one line per training Γ;
- ``budget``: CR (and ANA) against Γ (rows ``Γ = K``), one line per attack (Table II against the
  competent zoo, where the trees recipe leaves no training reward curve for ``fig4``);
- ``density``: CR of every attack at each traffic density (columns ``VICTIM / FLOW``);
- ``frontier``: the robustness–performance frontier of defenses: per row (a defended system) its clean SR
  (column ``No Attack``) against its worst-attack CR (the largest CR over the other columns).
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from robustdrive.experiments.results import Entry, Group, adversary_store, worst_entries, worst_skip

if TYPE_CHECKING:
    from matplotlib.axes import Axes


#: Colour of the 95% intervals (grey, so that the paper's black ticks stand out).
CI_COLOR = "0.55"


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _errorbars(entries: list[Entry]) -> np.ndarray:
    return np.array([[e.mean - e.low for e in entries], [e.high - e.mean for e in entries]])


def _paper_ticks(ax: Axes, pos: np.ndarray, entries: list[Entry], size: float, first: bool) -> None:
    """The paper's values as black ticks over our bars."""
    have = [(float(p), e.paper) for p, e in zip(pos, entries, strict=True) if e.paper is not None]
    if have:
        ax.scatter([p for p, _ in have], [v for _, v in have], marker="_", s=size, color="black", zorder=3,
                   linewidths=2.5, label="paper" if first else None)  # fmt: skip


def _save(fig: Any, path: Path, layout: bool = True) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if layout:
        fig.tight_layout()
    fig.savefig(path, dpi=130)
    _plt().close(fig)
    return path


def _basis(entries: list[Entry], unit: str = "bar") -> str:
    reps = sorted({e.replicates for e in entries})
    eps = sorted({e.episodes for e in entries})
    return f"{'/'.join(map(str, reps))} replicate(s), {'/'.join(map(str, eps))} episodes a {unit}, 95% CI"


def fig3(exp: dict[str, Any], groups: list[Group], table: list[Entry], run: Path, path: Path) -> Path | None:
    """Fig. 3: CR and ANA of the sparse adversary per victim, FGSM vs PGD."""
    ours = sorted({e.column for e in table if e.column.startswith("Ours")})
    victims = list(dict.fromkeys(e.row for e in table if e.column in ours))
    if not ours or not victims:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    width = 0.8 / len(ours)
    x = np.arange(len(victims))
    for ax, metric in zip(axes, ("CR", "ANA"), strict=True):
        for i, column in enumerate(ours):
            es = [next(e for e in table if e.row == v and e.column == column and e.metric == metric)
                  for v in victims]  # fmt: skip
            pos = x + (i - (len(ours) - 1) / 2) * width
            ax.bar(pos, [e.mean for e in es], width, yerr=_errorbars(es), capsize=3, ecolor=CI_COLOR,
                   label=column.replace("Ours", "sparse"))  # fmt: skip
            _paper_ticks(ax, pos, es, 300, first=i == 0)
        ax.set_xticks(x, victims)
        ax.set_title({"CR": "collision rate", "ANA": "attacks an episode (ANA)"}[metric])
        ax.grid(axis="y", alpha=0.3)
    clean = {e.row: e.mean for e in table if e.column == "No Attack" and e.metric == "CR"}
    for i, v in enumerate(victims):
        if v in clean:
            axes[0].hlines(clean[v], i - 0.45, i + 0.45, colors="0.25", linestyles="--",
                           label="no attack" if i == 0 else None)  # fmt: skip
    axes[0].set_ylim(0, 1.05)
    fig.suptitle(f"Fig. 3: the sparse adversary against each victim ({_basis(table)})", fontsize=10)
    _legend_below(fig, axes[0])
    return _save(fig, path, layout=False)


def _legend_below(fig: Any, ax: Any, title: str | None = None) -> None:
    """``ax``'s legend in one row under the panels, clear of every point (inside a panel it hides those of
    a line near its top), and the panels laid out above it."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False, title=title,
               title_fontsize=8)  # fmt: skip
    fig.tight_layout(rect=(0, 0.07 if title is None else 0.1, 1, 1))


def _monitor_curve(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(cumulative steps, episode rewards) of an SB3 Monitor file."""
    with path.open() as fh:
        next(fh)  # the JSON header line
        rows = list(csv.DictReader(fh))
    steps = np.cumsum([int(r["l"]) for r in rows])
    return steps, np.array([float(r["r"]) for r in rows])


#: Fig. 4's smoothing window (episodes), the paper's "convolutional smoothing".
SMOOTH_EPISODES = 50


def _smooth(values: np.ndarray, window: int) -> np.ndarray:
    window = max(1, min(window, len(values)))
    return np.convolve(values, np.ones(window) / window, mode="valid")


def fig4(exp: dict[str, Any], groups: list[Group], table: list[Entry], run: Path, path: Path) -> Path | None:
    """Fig. 4: smoothed adversary training reward (a collision proxy) against steps, per Γ."""
    rows = list((exp.get("report") or {}).get("rows") or [])
    store = adversary_store(run)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    drawn: set[str] = set()
    for g in groups:
        label = " / ".join(g.labels[a] for a in rows) if rows else "adversary"
        for key in g.train_keys:
            monitor = store / key / "monitor.csv"
            if key in drawn or not monitor.is_file():
                continue
            steps, rewards = _monitor_curve(monitor)
            if len(rewards) == 0:
                continue
            smooth = _smooth(rewards, SMOOTH_EPISODES)
            ax.plot(steps[len(steps) - len(smooth) :], smooth, lw=1.4, label=label)
            drawn.add(key)
    if not drawn:
        plt.close(fig)
        return None
    ax.set_xlabel("adversary training steps")
    ax.set_ylabel(f"reward (collisions), mean of {SMOOTH_EPISODES} episodes")
    top = max(np.max(line.get_ydata()) for line in ax.get_lines())
    ax.set_ylim(-0.01, min(1.02, float(top) * 1.25 + 0.02))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Fig. 4: adversary training reward under different Γ", fontsize=10)
    return _save(fig, path)


def _against(
    exp: dict[str, Any], groups: list[Group], table: list[Entry], run: Path, path: Path, *, along: str,
    xlabel: str, legend: str, title: str,
) -> Path | None:  # fmt: skip
    """CR and ANA against the number that ends each ``along`` label (``row`` or ``column``: ``Γ = 5``,
    ``Γ_test = 2``), one line per label of the other, the paper's values as black ticks where it has them
    (``fig5``: a line per training Γ over Γ_test; ``budget``: a line per attack over Γ)."""
    other = "row" if along == "column" else "column"
    lines = list(dict.fromkeys(getattr(e, other) for e in table))
    if not lines:
        return None

    def x(e: Entry) -> float:
        return float(getattr(e, along).split()[-1])

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, metric in zip(axes, ("CR", "ANA"), strict=True):
        for i, line in enumerate(lines):
            es = sorted((e for e in table if getattr(e, other) == line and e.metric == metric), key=x)
            if not es:
                continue
            xs = np.array([x(e) for e in es])
            ax.errorbar(xs, [e.mean for e in es], yerr=_errorbars(es), marker="o", capsize=3, label=line)
            _paper_ticks(ax, xs, es, 200, first=i == 0)
        ax.set_xticks(sorted({x(e) for e in table}))  # the budgets, whole numbers
        ax.set_xlabel(xlabel)
        ax.set_title({"CR": "collision rate", "ANA": "attacks an episode (ANA)"}[metric])
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    axes[0].set_ylim(0, 1.05)
    fig.suptitle(f"{title} ({_basis(table, 'point')})", fontsize=10)
    _legend_below(fig, axes[0], legend)
    return _save(fig, path, layout=False)


def density(
    exp: dict[str, Any], groups: list[Group], table: list[Entry], run: Path, path: Path
) -> Path | None:
    """CR of each attack (rows) per victim and traffic density (columns ``VICTIM / FLOW``)."""
    cr = [e for e in table if e.metric == "CR"]
    victims = list(dict.fromkeys(e.column.split(" / ")[0] for e in cr))
    flows = list(dict.fromkeys(e.column.split(" / ")[-1] for e in cr))
    methods = list(dict.fromkeys(e.row for e in cr))
    if not cr:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(victims), figsize=(4.2 * len(victims), 3.8), squeeze=False, sharey=True)
    width = 0.8 / max(1, len(flows))
    x = np.arange(len(methods))
    for ax, victim in zip(axes[0], victims, strict=True):
        _density_panel(ax, cr, victim, flows, methods, x, width)
    axes[0][0].set_ylabel("collision rate")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"Collision rate by traffic density ({_basis(cr)})", fontsize=10)
    return _save(fig, path)


def _density_panel(
    ax: Axes, cr: list[Entry], victim: str, flows: list[str], methods: list[str], x: np.ndarray, width: float
) -> None:
    for i, flow in enumerate(flows):
        es = [next((e for e in cr if e.row == m and e.column == f"{victim} / {flow}"), None) for m in methods]
        have = [(j, e) for j, e in enumerate(es) if e is not None]
        if not have:
            continue
        pos = x[[j for j, _ in have]] + (i - (len(flows) - 1) / 2) * width
        found = [e for _, e in have]
        ax.bar(pos, [e.mean for e in found], width, yerr=_errorbars(found), capsize=2, ecolor=CI_COLOR,
               label=flow)  # fmt: skip
        _paper_ticks(ax, pos, found, 120, first=i == 0)
    ax.set_xticks(x, methods, rotation=45, ha="right", fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_title(victim)
    ax.grid(axis="y", alpha=0.3)


def frontier(
    exp: dict[str, Any], groups: list[Group], table: list[Entry], run: Path, path: Path
) -> Path | None:
    """Clean SR against worst-attack CR, one point per defended system, with both intervals.

    Rows named ``"VICTIM / DEFENSE"`` (a grid over victims and defenses) get one panel per victim, each
    defense the same colour and marker in every panel; the legends sit beside the panels, clear of the
    points (costly defenses lie low and left, where a legend inside would hide them).
    """
    clean = {e.row: e for e in table if e.column == "No Attack" and e.metric == "SR"}
    worst = worst_entries(table, worst_skip(exp))
    rows = [r for r in clean if r in worst]
    if not rows:
        return None
    split = {r: (r.split(" / ", 1) if " / " in r else ["", r]) for r in rows}
    panels = list(dict.fromkeys(split[r][0] for r in rows))
    if len(panels) == 1:  # one victim: a single panel, every row named in full
        split = {r: ["", r] for r in rows}
        panels = [""]
    systems = list(dict.fromkeys(split[r][1] for r in rows))
    plt = _plt()
    fig, axes = plt.subplots(len(panels), 1, figsize=(9.0, 3.6 * len(panels)), squeeze=False, sharex=True)
    markers = "osD^vP*Xh<>p"
    low = max(0.0, min(clean[r].low for r in rows) - 0.1)
    for ax, panel in zip(axes[:, 0], panels, strict=True):
        for row in (r for r in rows if split[r][0] == panel):
            c, w = clean[row], worst[row]
            k = systems.index(split[row][1])
            xerr, yerr = [[w.mean - w.low], [w.high - w.mean]], [[c.mean - c.low], [c.high - c.mean]]
            ax.errorbar(w.mean, c.mean, xerr=xerr, yerr=yerr, fmt=markers[k % len(markers)],
                        color=f"C{k % 10}", capsize=3, ecolor=CI_COLOR, markersize=7, alpha=0.9,
                        label=f"{split[row][1]} (worst: {w.column})")  # fmt: skip
        ax.set_ylabel("clean success rate\n(higher costs less)")
        ax.set_xlim(0, 1.05)
        ax.set_ylim(low, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5), title=panel or None,
                  title_fontsize=8)  # fmt: skip
    axes[-1, 0].set_xlabel("worst-attack collision rate (lower is more robust)")
    used = [*(clean[r] for r in rows), *(worst[r] for r in rows)]
    axes[0, 0].set_title(f"Defenses: performance against robustness ({_basis(used, 'point')})", fontsize=9)
    return _save(fig, path)


FIGURES: dict[str, Callable[..., Path | None]] = {
    "fig3": fig3,
    "frontier": frontier,
    "fig4": fig4,
    "fig5": partial(
        _against,
        along="column",
        xlabel="Γ_test (attacks allowed an episode in testing)",
        legend="trained with",
        title="Fig. 5: performance under different Γ_test",
    ),
    "budget": partial(
        _against,
        along="row",
        xlabel="Γ (attacks allowed an episode, in training and testing)",
        legend="attack",
        title="Table II: performance under different budgets Γ",
    ),
    "density": density,
}


def draw(
    name: str, exp: dict[str, Any], groups: list[Group], table: list[Entry], run: Path, path: Path
) -> Path | None:
    """Draw figure ``name`` (``None`` if the run has no data for it yet)."""
    if name not in FIGURES:
        raise ValueError(f"unknown figure {name!r} in the experiment's report; known: {sorted(FIGURES)}")
    return FIGURES[name](exp, groups, table, run, path)
