"""Grid expansion and cache keys: stable, order-free, and sensitive to every setting."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import pytest
import yaml

from robustdrive import seeds
from robustdrive.attack_settings import AttackSettings
from robustdrive.experiments import Experiment, cache_key, expand
from robustdrive.experiments.report import markdown
from robustdrive.experiments.results import ADOPTED, Entry
from robustdrive.experiments.runner import adopt, plan, resolve, write_grid
from robustdrive.seeds import REPLICATE_STRIDE

CONFIGS = Path(__file__).parents[2] / "configs" / "experiments"


def _exp(**changes: Any) -> Experiment:
    data: dict[str, Any] = {
        "name": "t",
        "base": {"episodes": 3, "timesteps": 64},
        "axes": {
            "victim": [
                {"name": "PPO", "victim": "zoo:ppo-paper"},
                {"name": "SAC", "victim": "zoo:sac-paper"},
            ],
            "method": [
                {"name": "none", "attack": "none"},
                {"name": "Ours", "attack": "sparse", "pg": "fgsm"},
            ],
            "budget": [3, 5],
        },
        "seeds": 2,
        "report": {"rows": ["victim"], "columns": ["method"]},
    }
    data.update(changes)
    return Experiment.from_dict(data)


def test_expansion_is_the_product_of_axes_times_replicates() -> None:
    cells = expand(_exp())
    assert len(cells) == 2 * 2 * 2 * 2
    first = next(
        c
        for c in cells
        if c.replicate == 1 and c.labels == {"victim": "SAC", "method": "Ours", "budget": "3"}
    )
    assert first.settings == {"episodes": 3, "timesteps": 64, "victim": "zoo:sac-paper", "attack": "sparse",
                              "pg": "fgsm", "budget": 3, "seed": 1,
                              "eval_seed": REPLICATE_STRIDE}  # fmt: skip
    assert len(expand(_exp(), seeds=1)) == 8


def test_a_variant_with_fewer_replicates_runs_in_the_first_ones_only() -> None:
    """An expensive ceiling (the oracle) need not be replicated with the learned cells beside it."""
    methods = [{"name": "none", "attack": "none"}, {"name": "Oracle", "attack": "hindsight", "replicates": 1}]
    cells = expand(_exp(axes={"method": methods}, seeds=3, report={"columns": ["method"]}))
    assert sorted((c.labels["method"], c.replicate) for c in cells) == [
        ("Oracle", 0), ("none", 0), ("none", 1), ("none", 2)]  # fmt: skip
    assert all("replicates" not in c.settings for c in cells)  # not an attack setting


def test_an_excluded_combination_is_not_run_and_reads_not_applicable_in_the_report() -> None:
    exp = _exp(exclude=[{"victim": "SAC", "method": "Ours"}, {"budget": 3, "method": ["none"]}])
    cells = expand(exp, seeds=1)
    assert {(c.labels["victim"], c.labels["method"], c.labels["budget"]) for c in cells} == {
        ("PPO", "none", "5"), ("PPO", "Ours", "3"), ("PPO", "Ours", "5"), ("SAC", "none", "5")}  # fmt: skip
    exp = _exp(axes={"victim": ["a", "b"], "method": ["m", "n"]}, exclude=[{"victim": "b", "method": "n"}])
    raw = {**dataclasses.asdict(exp), "exclude": [{a: list(v) for a, v in r.items()} for r in exp.exclude]}

    def cr(row: str, column: str) -> Entry:
        return Entry(row, column, "CR", 0.5, None, 0.4, 0.6, 1, 100)

    table = markdown(raw, [cr("a", "n"), cr("b", "m")], pending=1)
    assert "| a | CR | … | 0.50 [0.40, 0.60] |" in table  # a / m: not finished yet
    assert "| b | CR | 0.50 [0.40, 0.60] | – |" in table  # b / n: excluded
    assert "excludes" in table
    nothing = markdown(raw, [], pending=3)  # a grid just started: every cell pending, none hidden
    assert "| a | SR | … | … |" in nothing and "| b | SR | … | – |" in nothing
    assert "Rests on: no finished cell yet." in nothing


def test_a_pending_cell_shows_the_published_value_beside_it() -> None:
    exp = Experiment.load(CONFIGS / "table2.yaml")
    raw = {**dataclasses.asdict(exp), "exclude": []}
    table = markdown(raw, [], pending=42)
    assert "| budget | metric | Ours FGSM | paper | Timed FGSM | paper | Hindsight FGSM | paper |" in table
    assert "| Γ = 5 | CR | … | 0.86 | … |  | … |  |" in table  # the paper has the learned column only
    assert "|  | ANA | … | 2.58±1.25 | … |  | … |  |" in table


def test_each_system_meets_its_worst_attack_paired_against_the_baselines() -> None:
    """The worst attack is the one with the highest pooled CR; the margin pairs it episode by episode with
    the baseline system's worst on the seeds both ran (McNemar on the discordant ones)."""
    from robustdrive.evaluation import EpisodeRecord
    from robustdrive.experiments.report import worst_attacks, worst_markdown
    from robustdrive.experiments.results import Group

    def group(defense: str, method: str, crashes: list[int]) -> Group:
        records = [EpisodeRecord(seed=k, episode_return=0.0, steps=10, collision=bool(c), success=not c,
                                 mean_speed=10.0, collision_source=None, sumo_seed=k)
                   for k, c in enumerate(crashes)]  # fmt: skip
        return Group({"victim": "V", "defense": defense, "method": method}, [0], [], records, [], [])

    exp = {"name": "d", "axes": {"victim": ["V"], "defense": ["None", "D"], "method": ["clean", "a", "b"]},
           "report": {"rows": ["victim", "defense"], "columns": ["method"],
                      "worst": {"baseline": {"defense": "None"}, "skip": ["clean"]}}}  # fmt: skip
    groups = [
        group("None", "clean", [1] * 10),
        group("None", "a", [1] * 6 + [0] * 4),
        group("None", "b", [0] * 8 + [1] * 2),
        group("D", "a", [0] * 10),
        group("D", "b", [1] * 2 + [0] * 8),
    ]
    table = [Entry(f"V / {g.labels['defense']}", g.labels["method"], "CR",
                   sum(r.collision for r in g.records) / 10, None, 0.0, 1.0, 1, 10)
             for g in groups]  # fmt: skip
    undefended, defended = worst_attacks(exp, groups, table)
    assert (undefended["attack"], undefended["CR"]["value"], "margin" in undefended) == ("a", 0.6, False)
    assert (defended["attack"], defended["baseline_attack"]) == ("b", "a")  # clean (CR 1) skipped
    margin = defended["margin"]
    assert margin["diff"]["value"] == pytest.approx(0.4) and (margin["only_a"], margin["only_b"]) == (4, 0)
    assert "| V / D | b (1 rep.) | 0.20" in worst_markdown([undefended, defended])


def test_versus_pairs_each_named_cell_with_its_twin_on_the_episodes_both_ran() -> None:
    """Beats the rule, as a paired test: a learned cell against the rule's cell with every other label the
    same, episode by episode on the seeds both ran (the oracle's single replicate: those of replicate 0)."""
    from robustdrive.evaluation import EpisodeRecord
    from robustdrive.experiments.report import versus, versus_markdown
    from robustdrive.experiments.results import Group

    def group(budget: str, method: str, crashes: dict[int, int]) -> Group:
        records = [EpisodeRecord(seed=k, episode_return=0.0, steps=10, collision=bool(c), success=not c,
                                 mean_speed=10.0, collision_source=None, sumo_seed=k)
                   for k, c in crashes.items()]  # fmt: skip
        return Group({"budget": budget, "method": method}, [0], [], records, [], [])

    exp = {"name": "v", "axes": {"budget": ["5", "6"], "method": ["ours", "rule", "oracle"]},
           "report": {"rows": ["budget"], "columns": ["method"],
                      "versus": {"method": {"ours": "rule", "oracle": ["rule", "ours"]}}}}  # fmt: skip
    rule = {k: int(k < 4) for k in range(20)}  # replicates 0 and 1: seeds 0-9 and 10-19
    groups = [
        group("6", "ours", {k: 1 for k in range(20)}),  # listed first; reported in the row order
        group("5", "rule", rule),
        group("5", "ours", {k: int(k < 4 or k in (10, 11, 12)) for k in range(20)}),
        group("5", "oracle", {k: int(k < 9) for k in range(10)}),  # one replicate
    ]  # no rule at budget 6: that pair is left out
    ours, oracle, oracle_ours = versus(exp, groups)  # several twins: one test each, in their order
    assert oracle_ours["against"] == "ours" and oracle_ours["test"]["only_a"] == 5  # seeds 4 … 8
    assert (ours["row"], ours["column"], ours["against"]) == ("5", "ours", "rule")
    assert ours["test"]["diff"]["n"] == 20 and (ours["test"]["only_a"], ours["test"]["only_b"]) == (3, 0)
    assert ours["test"]["diff"]["value"] == pytest.approx(3 / 20)
    assert oracle["test"]["diff"]["n"] == 10 and oracle["against_CR"]["value"] == pytest.approx(0.4)
    assert (oracle["test"]["only_a"], oracle["test"]["only_b"]) == (5, 0)
    table = versus_markdown([ours, oracle])
    assert "| 5 | oracle | rule | 0.90 | 0.40 | +0.50 [" in table and "(n 10) | 5 vs 0 |" in table


def test_versus_names_labels_of_one_axis() -> None:
    for bad in ({"method": {"Ours": "Timed"}}, {"nope": {"Ours": "none"}}, {"method": ["Ours"]},
                {"method": {"Ours": "none"}, "budget": {"3": "5"}}):  # fmt: skip
        with pytest.raises(ValueError, match="versus"):
            _exp(report={"rows": ["victim"], "columns": ["method"], "versus": bad})
    assert _exp(report={"versus": {"method": {"Ours": "none"}}}).report.versus == {"method": {"Ours": "none"}}
    several = {"method": {"Ours": ["none"]}}
    assert _exp(report={"versus": several}).report.versus == several
    with pytest.raises(ValueError, match="'Timed' is not one of"):
        _exp(report={"versus": {"method": {"Ours": ["none", "Timed"]}}})


def test_the_basis_is_given_per_column_where_the_cells_rest_on_different_replicates() -> None:
    exp = {"name": "b", "axes": {"v": ["V"], "method": ["ours", "oracle"]},
           "report": {"rows": ["v"], "columns": ["method"], "metrics": ["CR"]}}  # fmt: skip
    table = [Entry("V", "ours", "CR", 0.5, 0.1, 0.4, 0.6, 3, 300),
             Entry("V", "oracle", "CR", 0.9, None, 0.8, 1.0, 1, 100)]  # fmt: skip
    basis = "Rests on: ours: 3 replicate(s), 300 episodes; oracle: 1 replicate(s), 100 episodes."
    assert basis in markdown(exp, table, pending=0)
    # where the rows differ (the oracle a row, the budgets the columns), each row's
    exp = {"name": "b", "axes": {"method": ["ours", "oracle"], "budget": ["1", "2"]},
           "report": {"rows": ["method"], "columns": ["budget"], "metrics": ["CR"]}}  # fmt: skip
    table = [Entry(m, b, "CR", 0.5, None, 0.4, 0.6, n, 100 * n) for m, n in (("ours", 3), ("oracle", 1))
             for b in ("1", "2")]  # fmt: skip
    assert basis in markdown(exp, table, pending=0)
    # most rows alike: the odd one named, then the others
    exp["axes"]["method"] = ["ours", "theirs", "rule", "oracle"]
    table += [Entry(m, b, "CR", 0.5, None, 0.4, 0.6, 3, 300) for m in ("theirs", "rule") for b in ("1", "2")]
    basis = "Rests on: oracle: 1 replicate(s), 100 episodes; the others: 3 replicate(s), 300 episodes."
    assert basis in markdown(exp, table, pending=0)


def test_every_shipped_experiment_loads_and_resolves() -> None:
    sizes = {}
    for path in sorted(CONFIGS.glob("*.yaml")):
        exp = Experiment.load(path)
        cells, jobs, _ = plan(exp, Path("/nonexistent"))
        sizes[exp.name] = (len(cells), sum(j.kind == "train" for j in jobs))
        if exp.name == "table1-paper":  # and one detector fit per victim for its detection columns
            assert sum(j.kind == "fit" for j in jobs) == 4
    assert sizes["table1-paper"] == (32, 20)  # 4 victims x 8 methods; AMA, UA x2 and sparse x2 learn
    # 4 victims x (12 methods x 3 replicates + the two oracles on 1); AMA, UA x2, sparse x2 (2 recipes) learn
    assert sizes["table1"] == (152, 84)
    # one adversary per training Γ, shared by its Γ_test cells; the competent grids replicate 3 times
    # gamma_test: 3 trained Γ x 8 Γ_test x 3 replicates, the rule on 3 and the oracle on 1, untrained
    assert sizes["gamma_test-paper"] == (24, 3) and sizes["gamma_test"] == (104, 9)
    # table2: Ours and the rule at every Γ on 3 replicates, the oracle at every Γ on one
    assert sizes["table2-paper"] == (6, 6) and sizes["table2"] == (42, 18)
    # table3: 4 victims x 2 flows x (10 methods x 3 replicates + the oracle on 1)
    assert sizes["table3-paper"] == (64, 40) and sizes["table3"] == (248, 120)
    # ablation: 2 victims x 9 variants x 3 replicates; the rule learns nothing
    assert sizes["ablation-paper"] == (8, 8) and sizes["ablation"] == (54, 48)


def test_the_eta_counts_the_oracles_replays(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A trees training costs the labels its teacher store still lacks (it takes no PPO step), counted
    for one of the trainings that share the store; an oracle cell costs its searches."""
    from attacks.teacher import store

    monkeypatch.setenv("ROBUSTDRIVE_CACHE", str(tmp_path))  # an empty cache: every store to label
    exp = Experiment.load(CONFIGS / "table2.yaml")
    _, trainings, evaluations = plan(exp, tmp_path / "out")
    gamma5 = [j for j in trainings if j.settings.budget == 5]  # its 3 replicates share one store
    assert [j.labels for j in gamma5] == [400, 0, 0] and gamma5[0].settings.timesteps == 0
    assert gamma5[0].cost >= 400 * 2_000 > gamma5[1].cost
    folder = store(gamma5[0].settings)
    folder.mkdir(parents=True)
    for start in range(seeds.TEACHER.start, seeds.TEACHER.start + 100, 10):  # 100 episodes labelled
        (folder / f"{start:07d}-{start + 9:07d}.npz").touch()
    assert [j.labels for j in plan(exp, tmp_path / "out")[1] if j.settings.budget == 5] == [300, 0, 0]
    cost = {j.settings.attack: j.cost for j in evaluations if j.settings.budget == 5}
    assert cost["hindsight"] > 50 * cost["timed"] and cost["timed"] == cost["sparse"] == 20 * 100


def test_cache_key_is_stable_and_ignores_key_order() -> None:
    assert cache_key({"a": 1, "b": [1, 2]}) == cache_key({"b": [1, 2], "a": 1})
    # A fixed value: a change here silently orphans every stored result, so it must be deliberate.
    assert cache_key({"attack": "sparse", "budget": 5}) == "db6eadb1872b6c01"


def test_resolved_key_is_sensitive_to_every_attack_setting() -> None:
    base = resolve(expand(_exp(), seeds=1)[0], {})
    changed = {
        "attack": "random", "victim": "zoo:sac-paper", "env": "robustdrive/LeftTurn-v1", "scenario": "flow1",
        "pg": "pgd", "epsilon": 0.2, "pgd_steps": 3, "pgd_restarts": 4, "budget": 4, "budget_test": 2,
        "timesteps": 65, "seed": 7, "n_envs": 2, "episodes": 4, "eval_seed": 11, "augmented": False,
        "clip": False, "playout": True, "counterfactual": True, "switch_bias": -1.0,
        "hyperparams": {"n_steps": 32}, "force": True, "hindsight_lengths": [1], "recipe": "strong",
        "teacher": "hindsight", "teacher_episodes": 7, "defenses": ["repair"], "alarm_penalty": 0.1,
        "queries": 50, "through_defense": True, "clone_balance": 0.5, "dagger_episodes": 5,
        "dagger_rounds": 2, "dagger_labels": "playout", "calibrate_episodes": 20, "teacher_redraws": 4,
        "learner": "trees", "recalibrate": True, "teacher_window": "earliest",
    }  # fmt: skip
    fields = {f.name for f in dataclasses.fields(AttackSettings)}
    assert fields <= set(changed) | {"detector", "surrogate"}, "a new AttackSettings field needs a line here"
    keys = {base.key}
    for name, value in changed.items():
        cell = dataclasses.replace(base, settings={**base.settings, name: value})
        keys.add(cell.key)
    assert len(keys) == len(changed) + 1
    # The victim's bytes are part of the key: a retrained zoo invalidates its cells.
    assert dataclasses.replace(base, settings={**base.settings, "victim_sha256": "0" * 16}).key != base.key


def test_cells_that_differ_only_in_evaluation_share_the_adversary() -> None:
    exp = _exp(axes={"budget_test": [1, 2, 3], "recalibrate": [False, True]},
               base={"attack": "sparse", "timesteps": 64, "calibrate_episodes": 3}, report={})  # fmt: skip
    cells = [resolve(c, {}) for c in expand(exp, seeds=1)]
    assert len({c.key for c in cells}) == 6 and len({c.train_key for c in cells}) == 1


def test_an_overlapping_grid_brings_in_what_another_run_finished(tmp_path: Path) -> None:
    """Cells and adversaries with the same keys are linked from the other run, not redone; the rest
    stays to do, and a folder that is no run is refused with the fix."""
    exp = _exp()
    first, second = tmp_path / "first", tmp_path / "second"
    cells, trainings, evaluations = plan(exp, first)
    write_grid(exp, cells, first, exp.seeds, first / "adversaries")
    learned = next(c for c in cells if c.labels["method"] == "Ours")
    for folder, mark in ((first / "cells" / learned.key, "metrics.json"),
                         (first / "adversaries" / learned.train_key, "adversary.zip")):  # fmt: skip
        folder.mkdir(parents=True)
        (folder / mark).write_text("{}")
        (folder / "progress.log").write_text("trained\n")
    (second / "cells" / learned.key).mkdir(parents=True)  # an unfinished evaluation there is replaced
    assert adopt(plan(exp, second)[0], second, second / "adversaries", [first]) == (1, 1)
    _, trainings_left, evaluations_left = plan(exp, second)
    assert len(evaluations_left) == len(evaluations) - 1 and len(trainings_left) == len(trainings) - 1
    linked = second / "adversaries" / learned.train_key / "adversary.zip"
    assert linked.stat().st_ino == (first / "adversaries" / learned.train_key / "adversary.zip").stat().st_ino
    log = linked.with_name("progress.log")  # appended to by a rerun: copied, not linked
    assert log.read_text() == "trained\n"
    assert log.stat().st_ino != (first / "adversaries" / learned.train_key / "progress.log").stat().st_ino
    origin = json.loads((second / ADOPTED).read_text())["adversaries"]
    assert origin == {learned.train_key: str((first / "adversaries" / learned.train_key).resolve())}
    assert adopt(plan(exp, second)[0], second, second / "adversaries", [first]) == (0, 0)
    with pytest.raises(ValueError, match=r"--reuse .*no grid.json"):
        adopt(cells, second, second / "adversaries", [tmp_path])


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"name": "x", "axes": {"victim": []}}, "non-empty list"),
        ({"name": "x", "axis": {}}, "unknown"),
        ({"name": "x", "axes": {"a": [1]}, "report": {"rows": ["b"]}}, "report axis 'b'"),
        ({"name": "x", "seeds": 0}, "an integer in 1..10"),
        ({"axes": {"a": [1]}}, "needs a 'name'"),
        ({"name": "x", "axes": {"a": [1]}, "exclude": [{"a": 2}]}, r"'a': '2' is not one of \['1'\]"),
        ({"name": "x", "axes": {"a": [1]}, "exclude": [{"b": 1}]}, r"'b': '1' is not one of \['a'\]"),
        ({"name": "x", "axes": {"a": [1]}, "exclude": {"a": 1}}, "a list of mappings"),
        (
            {
                "name": "x",
                "axes": {"a": [1], "b": [1]},
                "report": {"rows": ["a"], "columns": ["b"], "worst": {"baseline": {"b": 1}}},
            },
            "map row axes",
        ),
        (
            {
                "name": "x",
                "axes": {"a": [1], "b": [1]},
                "report": {"rows": ["a"], "columns": ["b"], "worst": {"skip": [2]}},
            },
            r"'b': '2' is not one of \['1'\]",
        ),
        ({"name": "x", "axes": {"a": [1]}, "report": {"worst": {"ovr": "a"}}}, "is a mapping"),
        (
            {"name": "x", "axes": {"a": [{"name": "o", "replicates": 0}]}},
            r"'o': 'replicates' must be an integer",
        ),
    ],
)
def test_malformed_experiments_fail_with_the_fix(data: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Experiment.from_dict(data)


@pytest.mark.parametrize(("variant", "named"), [({"epsilonn": 0.1}, "epsilonn"), ({"pg": "fgsn"}, "fgsn")])
def test_unknown_attack_setting_names_the_cell(tmp_path: Path, variant: dict[str, Any], named: str) -> None:
    path = tmp_path / "e.yaml"
    path.write_text(yaml.safe_dump({"name": "e", "axes": {"m": [{"name": "bad", **variant}]}}))
    with pytest.raises(ValueError, match=rf"cell \{{'m': 'bad'\}}.*{named}"):
        plan(Experiment.load(path), tmp_path / "out")
    assert not (tmp_path / "out").exists()  # before anything is written
