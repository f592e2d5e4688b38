"""Every figure renders from report entries laid out as its experiment lays them out (no SUMO needed)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from robustdrive.experiments.figures import draw
from robustdrive.experiments.results import Entry, Group


def _entry(row: str, column: str, metric: str, mean: float, paper: float | None = None) -> Entry:
    return Entry(row, column, metric, mean, None, max(0.0, mean - 0.1), mean + 0.1, 1, 100, paper)


def _png(path: Path | None) -> bytes:
    assert path is not None and path.is_file()
    data = path.read_bytes()
    assert data.startswith(b"\x89PNG")
    return data


def test_fig3_fig5_and_density_render(tmp_path: Path) -> None:
    fig3 = [
        _entry(v, c, m, 0.5, 0.9)
        for v in ("PPO", "SAC")
        for c in ("Ours FGSM", "Ours PGD")
        for m in ("CR", "ANA")
    ]
    fig5 = [
        _entry(f"Γ = {g}", f"Γ_test = {t}", m, t / 10)
        for g in (5, 7)
        for t in (1, 2, 4)
        for m in ("CR", "ANA")
    ]
    flows = [f"{v} / {f}" for v in ("PPO", "TD3") for f in ("Flow-1", "Flow-2")]
    dens = [_entry(m, c, "CR", 0.4, 0.6) for m in ("No Attack", "Ours FGSM") for c in flows]
    _png(draw("fig3", {}, [], fig3, tmp_path, tmp_path / "fig3.png"))
    _png(draw("fig5", {}, [], fig5, tmp_path, tmp_path / "fig5.png"))
    _png(draw("density", {}, [], dens, tmp_path, tmp_path / "density.png"))
    assert draw("fig3", {}, [], fig5, tmp_path, tmp_path / "none.png") is None  # no "Ours" columns: no figure


def test_fig4_draws_one_curve_per_adversary_from_monitor_files(tmp_path: Path) -> None:
    (tmp_path / "grid.json").write_text(json.dumps({"adversaries": "store"}))
    rows = "\n".join(f"{i % 3 == 0:d},{10 + i % 5},{i}" for i in range(120))
    for key in ("a", "b"):
        (tmp_path / "store" / key).mkdir(parents=True)
        (tmp_path / "store" / key / "monitor.csv").write_text('#{"t_start": 0}\nr,l,t\n' + rows + "\n")
    groups = [Group({"budget": f"Γ = {g}"}, [0], [], [], [], [key]) for g, key in ((5, "a"), (6, "b"))]
    exp = {"report": {"rows": ["budget"]}}
    _png(draw("fig4", exp, groups, [], tmp_path, tmp_path / "fig4.png"))
    assert draw("fig4", exp, [Group({"budget": "x"}, [0], [], [], [], ["missing"])], [], tmp_path,
                tmp_path / "no.png") is None  # fmt: skip


def test_unknown_figure_names_the_known_ones(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"unknown figure 'fig9'.*density"):
        draw("fig9", {}, [], [], tmp_path, tmp_path / "x.png")
