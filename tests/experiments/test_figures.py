"""Every figure renders from report entries laid out as its experiment lays them out (no SUMO needed), and
draws those entries: the bars, points and curves carry the values given, and the PNG shows them."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.collections import PathCollection
from matplotlib.container import ErrorbarContainer

from robustdrive.experiments.figures import draw
from robustdrive.experiments.results import Entry, Group

#: Pixels of a data colour that a drawn series leaves in the PNG at the figures' 130 dpi (a bar leaves
#: thousands, a line a few hundred; a blank or empty-axes figure none).
MIN_SERIES_PIXELS = 100


def _entry(row: str, column: str, metric: str, mean: float, paper: float | None = None) -> Entry:
    return Entry(row=row, column=column, metric=metric, mean=mean, sd_seeds=None, low=max(0.0, mean - 0.1),
                 high=mean + 0.1, replicates=1, episodes=100, paper=paper)  # fmt: skip


def _draw(
    name: str, table: list[Entry], run: Path, path: Path, exp: dict[str, Any] | None = None,
    groups: list[Group] | None = None,
) -> Path | None:  # fmt: skip
    return draw(name, exp=exp or {}, groups=groups or [], table=table, run=run, path=path)


def _shows_series(drawn: Any, series: int) -> None:
    """The PNG is not blank, and each of the first ``series`` default colours (one a series) is in it."""
    assert drawn.ink > 0.02, drawn
    assert all(n >= MIN_SERIES_PIXELS for n in drawn.cycle_pixels[:series]), drawn


def _floats(data: Any) -> np.ndarray:
    """A line's data as floats (matplotlib keeps what it was given, an object array of numbers here)."""
    return np.asarray(data, dtype=np.float64)


def _bars(ax: Any) -> list[tuple[float, float]]:
    """(centre, height) of every bar of an axes, left to right."""
    return sorted((p.get_x() + p.get_width() / 2, p.get_height()) for p in ax.patches)


def _ticks(ax: Any) -> list[tuple[float, float]]:
    """The paper's ticks (scatter points) of an axes, left to right."""
    points = [tuple(xy) for c in ax.collections if isinstance(c, PathCollection) for xy in c.get_offsets()]
    return sorted((float(x), float(y)) for x, y in points)


def _has_lines(fig: Any, want: dict[str, dict[int, tuple[float, float]]]) -> None:
    """The CR and ANA panels draw one line per label of ``want``, in its order, through the points
    ``{x: (CR, ANA)}`` in increasing x."""
    for ax, k in zip(fig.axes, (0, 1), strict=True):
        series = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
        assert [c.get_label() for c in series] == list(want)
        for (line, *_), points in zip(series, want.values(), strict=True):  # (data line, caps, bars)
            assert line.get_marker() == "o"
            np.testing.assert_allclose(_floats(line.get_xdata()), sorted(points))
            np.testing.assert_allclose(_floats(line.get_ydata()), [points[x][k] for x in sorted(points)])


VICTIM_CR = {"PPO": 0.2, "SAC": 0.6}
PGD_EXTRA = {"Ours FGSM": 0.0, "Ours PGD": 0.1}


def test_fig3_draws_a_bar_per_victim_and_column_with_the_paper_ticks(
    tmp_path: Path, saved_figures: list[Any], drawn_png: Callable[[Any], Any]
) -> None:
    def mean(v: str, c: str, m: str) -> float:
        return VICTIM_CR[v] + PGD_EXTRA[c] + (2.0 if m == "ANA" else 0.0)

    fig3 = [
        _entry(v, c, m, mean(v, c, m), paper=0.9)
        for v in ("PPO", "SAC")
        for c in ("Ours FGSM", "Ours PGD")
        for m in ("CR", "ANA")
    ]
    fig3.append(_entry("PPO", "No Attack", "CR", 0.05))
    _shows_series(drawn_png(_draw("fig3", fig3, tmp_path, tmp_path / "fig3.png")), series=2)
    (fig,) = saved_figures
    cr, ana = fig.axes
    for ax, metric in ((cr, "CR"), (ana, "ANA")):
        bars = _bars(ax)  # left to right: PPO's FGSM and PGD bars around x = 0, then SAC's around x = 1
        assert [h for _, h in bars] == pytest.approx(
            [mean(v, c, metric) for v in VICTIM_CR for c in PGD_EXTRA]
        )
        assert [round(x) for x, _ in bars] == [0, 0, 1, 1]
        np.testing.assert_allclose(_ticks(ax), [(x, 0.9) for x, _ in bars])  # one tick over each bar
    assert [t.get_text() for t in cr.get_xticklabels()] == ["PPO", "SAC"]
    (clean,) = [c for c in cr.collections if c.get_label() == "no attack"]  # the unattacked CR, PPO only
    np.testing.assert_allclose(clean.get_segments()[0], [[-0.45, 0.05], [0.45, 0.05]])
    assert {t.get_text() for t in fig.legends[0].get_texts()} == {"sparse FGSM", "sparse PGD", "paper",
                                                                  "no attack"}  # fmt: skip


def test_fig3_without_ours_columns_draws_nothing(tmp_path: Path, saved_figures: list[Any]) -> None:
    table = [_entry("Γ = 5", "Γ_test = 1", "CR", 0.1), _entry("Γ = 5", "Γ_test = 1", "ANA", 0.1)]
    assert _draw("fig3", table, tmp_path, tmp_path / "none.png") is None
    assert saved_figures == [] and not (tmp_path / "none.png").exists()


def test_fig5_draws_one_line_per_training_budget_over_the_test_budgets(
    tmp_path: Path, saved_figures: list[Any], drawn_png: Callable[[Any], Any]
) -> None:
    def mean(g: int, t: int, m: str) -> float:
        return t / 10 + (0.3 if g == 7 else 0.0) + (1.0 if m == "ANA" else 0.0)

    fig5 = [  # the columns out of order: the lines run along Γ_test
        _entry(f"Γ = {g}", f"Γ_test = {t}", m, mean(g, t, m))
        for g in (5, 7)
        for t in (4, 1, 2)
        for m in ("CR", "ANA")
    ]
    _shows_series(drawn_png(_draw("fig5", fig5, tmp_path, tmp_path / "fig5.png")), series=2)
    (fig,) = saved_figures
    lines = {f"Γ = {g}": {t: (mean(g, t, "CR"), mean(g, t, "ANA")) for t in (1, 2, 4)} for g in (5, 7)}
    _has_lines(fig, lines)


def test_budget_draws_one_line_per_attack_over_the_budgets_with_the_paper_ticks(
    tmp_path: Path, saved_figures: list[Any], drawn_png: Callable[[Any], Any]
) -> None:
    def mean(g: int, attack: str, m: str) -> float:
        return g / 20 + (0.2 if attack == "Timed FGSM" else 0.0) + (1.0 if m == "ANA" else 0.0)

    table = [  # Table II's layout: rows are the budgets (out of order), columns the attacks
        _entry(f"Γ = {g}", a, m, mean(g, a, m), paper=0.86 if a == "Ours FGSM" and m == "CR" else None)
        for g in (10, 5, 6)
        for a in ("Ours FGSM", "Timed FGSM")
        for m in ("CR", "ANA")
    ]
    _shows_series(drawn_png(_draw("budget", table, tmp_path, tmp_path / "budget.png")), series=2)
    (fig,) = saved_figures
    attacks = ("Ours FGSM", "Timed FGSM")
    _has_lines(fig, {a: {g: (mean(g, a, "CR"), mean(g, a, "ANA")) for g in (5, 6, 10)} for a in attacks})
    cr, ana = fig.axes
    np.testing.assert_allclose(_ticks(cr), [(5, 0.86), (6, 0.86), (10, 0.86)])  # the paper's, Ours only
    assert _ticks(ana) == []


def test_density_draws_a_bar_per_attack_and_flow_in_a_panel_per_victim(
    tmp_path: Path, saved_figures: list[Any], drawn_png: Callable[[Any], Any]
) -> None:
    victims, flows, methods = ("PPO", "TD3"), ("Flow-1", "Flow-2"), ("No Attack", "Ours FGSM")

    def mean(v: str, f: str, m: str) -> float:
        return 0.1 + 0.4 * (m != "No Attack") + 0.2 * (f == "Flow-2") + 0.05 * (v == "TD3")

    dens = [_entry(m, f"{v} / {f}", "CR", mean(v, f, m), paper=0.6) for m in methods for v in victims
            for f in flows]  # fmt: skip
    _shows_series(drawn_png(_draw("density", dens, tmp_path, tmp_path / "density.png")), series=2)
    (fig,) = saved_figures
    assert [ax.get_title() for ax in fig.axes] == list(victims)
    for ax, v in zip(fig.axes, victims, strict=True):
        bars = _bars(ax)  # left to right: a bar per flow around x = 0 for the first attack, then the next
        assert [h for _, h in bars] == pytest.approx([mean(v, f, m) for m in methods for f in flows])
        assert [round(x) for x, _ in bars] == [0, 0, 1, 1]
        np.testing.assert_allclose(_ticks(ax), [(x, 0.6) for x, _ in bars])


def test_frontier_draws_a_panel_per_victim_with_each_defense_in_one_colour_and_its_worst_attack(
    tmp_path: Path, saved_figures: list[Any], drawn_png: Callable[[Any], Any]
) -> None:
    """Rows "VICTIM / DEFENSE": a panel per victim; each point at (worst CR over the attacks, clean SR)."""
    sr = {("PPO", "None"): 0.94, ("PPO", "Repair"): 0.93, ("SAC", "None"): 0.95, ("SAC", "Repair"): 0.6}
    cr = {"None": {"Timed": 0.4, "UA": 0.3}, "Repair": {"Timed": 0.2, "UA": 0.5}}
    table = [_entry(f"{v} / {d}", "No Attack", "SR", x) for (v, d), x in sr.items()]
    table += [_entry(f"{v} / {d}", a, "CR", x + (0.05 if v == "SAC" else 0.0))
              for v in ("PPO", "SAC") for d, attacks in cr.items() for a, x in attacks.items()]  # fmt: skip
    _shows_series(drawn_png(_draw("frontier", table, tmp_path, tmp_path / "frontier.png")), series=2)
    (fig,) = saved_figures
    assert [ax.get_legend().get_title().get_text() for ax in fig.axes] == ["PPO", "SAC"]
    colours = {}
    for ax, v in zip(fig.axes, ("PPO", "SAC"), strict=True):
        series = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
        assert [c.get_label() for c in series] == ["None (worst: Timed)", "Repair (worst: UA)"]
        for (line, *_), d in zip(series, cr, strict=True):
            worst = max(cr[d].values()) + (0.05 if v == "SAC" else 0.0)
            np.testing.assert_allclose(
                [*_floats(line.get_xdata()), *_floats(line.get_ydata())], [worst, sr[v, d]]
            )
            assert colours.setdefault(d, line.get_color()) == line.get_color()  # the same defense, one colour
    assert colours["None"] != colours["Repair"]


def test_frontier_takes_no_worst_attack_from_the_columns_the_report_skips(
    tmp_path: Path, saved_figures: list[Any]
) -> None:
    """An oracle column (a ceiling, not an attacker) named in ``report.worst.skip`` is no row's worst."""
    sr, timed = {"None": 0.94, "Repair": 0.8}, {"None": 0.4, "Repair": 0.2}
    table = [_entry(f"PPO / {d}", "No Attack", "SR", x) for d, x in sr.items()]
    table += [_entry(f"PPO / {d}", a, "CR", x) for d in sr
              for a, x in (("Timed", timed[d]), ("Oracle", 0.9))]  # fmt: skip
    exp = {"report": {"worst": {"baseline": {"defense": "None"}, "skip": ["Oracle"]}}}
    assert _draw("frontier", table, tmp_path, tmp_path / "f.png", exp=exp) is not None
    (ax,) = saved_figures[0].axes
    series = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    assert [c.get_label() for c in series] == ["PPO / None (worst: Timed)", "PPO / Repair (worst: Timed)"]
    for (line, *_), d in zip(series, sr, strict=True):
        np.testing.assert_allclose(
            [*_floats(line.get_xdata()), *_floats(line.get_ydata())], [timed[d], sr[d]]
        )


def test_fig4_draws_one_curve_per_adversary_from_monitor_files(
    tmp_path: Path, saved_figures: list[Any], drawn_png: Callable[[Any], Any]
) -> None:
    (tmp_path / "grid.json").write_text(json.dumps({"adversaries": "store"}))
    lengths = [10 + i % 5 for i in range(120)]
    rewards = {"a": [float(i % 3 == 0) for i in range(120)], "b": [float(i % 2 == 0) for i in range(120)]}
    for key, rs in rewards.items():
        rows = "\n".join(f"{r:g},{n},{i}" for i, (r, n) in enumerate(zip(rs, lengths, strict=True)))
        (tmp_path / "store" / key).mkdir(parents=True)
        (tmp_path / "store" / key / "monitor.csv").write_text('#{"t_start": 0}\nr,l,t\n' + rows + "\n")

    def group(label: str, key: str) -> Group:
        return Group(labels={"budget": label}, replicates=[0], metrics=[], records=[], folders=[],
                     train_keys=[key])  # fmt: skip

    groups = [group("Γ = 5", "a"), group("Γ = 6", "b")]
    exp = {"report": {"rows": ["budget"]}}
    _shows_series(drawn_png(_draw("fig4", [], tmp_path, tmp_path / "fig4.png", exp=exp, groups=groups)), 2)
    (fig,) = saved_figures
    (ax,) = fig.axes
    lines = ax.get_lines()
    assert [line.get_label() for line in lines] == ["Γ = 5", "Γ = 6"]
    steps = np.cumsum(lengths)
    for line, rs in zip(lines, rewards.values(), strict=True):
        x, y = _floats(line.get_xdata()), _floats(line.get_ydata())
        window = 120 - len(y) + 1
        assert window == 50 and x[0] == steps[window - 1] and x[-1] == steps[-1]  # one point an episode
        assert y[0] == pytest.approx(np.mean(rs[:window])) and y[-1] == pytest.approx(np.mean(rs[-window:]))
    assert ax.get_ylim()[1] > max(max(line.get_ydata()) for line in lines)
    missing = [group("x", "missing")]
    assert _draw("fig4", [], tmp_path, tmp_path / "no.png", exp=exp, groups=missing) is None
    assert len(saved_figures) == 1 and not (tmp_path / "no.png").exists()


def test_unknown_figure_names_the_known_ones(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"unknown figure 'fig9'.*density"):
        _draw("fig9", [], tmp_path, tmp_path / "x.png")
