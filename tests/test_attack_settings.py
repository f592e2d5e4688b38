"""AttackSettings as plain data: what a run folder's config.yaml and a cell's key are made of."""

from __future__ import annotations

import dataclasses

import pytest
import yaml

from robustdrive.attack_settings import RECIPES, AttackSettings

#: A value other than the default for every field.
OTHER = {
    "attack": "timed", "victim": "zoo:sac", "recipe": "strong", "env": "robustdrive/LeftTurn-v1",
    "scenario": "flow2", "pg": "pgd", "epsilon": 0.05, "pgd_steps": 3, "pgd_restarts": 4, "budget": 2,
    "budget_test": 1, "timesteps": 64, "seed": 3,
    "n_envs": 2, "episodes": 9, "eval_seed": 12, "augmented": False, "clip": False, "playout": True,
    "counterfactual": True, "switch_bias": -0.5, "hyperparams": {"n_steps": 32}, "force": True,
    "hindsight_lengths": (1, 3), "detector": "d.npz", "teacher": "hindsight", "teacher_episodes": 7,
    "defenses": ("repair", "smooth:k=2"), "alarm_penalty": 0.5, "surrogate": "s.pt", "queries": 50,
    "through_defense": True, "dagger_episodes": 5, "dagger_rounds": 2, "dagger_labels": "playout",
    "clone_balance": 0.5, "calibrate_episodes": 20, "teacher_redraws": 4, "learner": "trees",
    "recalibrate": True, "teacher_window": "earliest",
}  # fmt: skip
#: Fields that need another to mean anything (DAgger relabels the teacher's clone).
NEEDS = {
    "dagger_episodes": {"teacher": "hindsight"},
    "teacher_redraws": {"teacher": "hindsight", "pg": "pgd"},
    "teacher_window": {"teacher": "hindsight"},
    "learner": {"teacher": "hindsight"},
    "recalibrate": {"calibrate_episodes": 20},
}


def test_every_field_survives_the_round_trip_through_yaml() -> None:
    fields = {f.name for f in dataclasses.fields(AttackSettings)}
    assert set(OTHER) == fields, "a new field needs a value here"
    for s in (AttackSettings(), AttackSettings(**OTHER)):
        assert AttackSettings.from_dict(yaml.safe_load(yaml.safe_dump(s.to_dict()))) == s
    for name, value in OTHER.items():  # each field alone, so no other one can mask it
        s = dataclasses.replace(AttackSettings(), **{name: value, **NEEDS.get(name, {})})
        assert AttackSettings.from_dict(s.to_dict()) == s, name


def test_fields_added_later_are_left_out_at_the_value_earlier_runs_had() -> None:
    """A run folder written before ``detector`` and ``n_envs`` existed still matches its settings."""
    plain = AttackSettings().to_dict()
    assert not {
        "detector",
        "n_envs",
        "defenses",
        "alarm_penalty",
        "surrogate",
        "queries",
        "through_defense",
        "pgd_restarts",
        "dagger_episodes",
        "dagger_rounds",
        "dagger_labels",
        "clone_balance",
        "calibrate_episodes",
        "teacher_redraws",
        "learner",
        "teacher_window",
    } & set(plain)
    assert AttackSettings(n_envs=2).to_dict()["n_envs"] == 2


def test_a_recipe_fills_the_fields_not_given_and_yields_to_those_given() -> None:
    strong = AttackSettings.from_dict({"recipe": "strong"})
    assert (strong.timesteps, strong.counterfactual, strong.switch_bias) == (24_000, True, -1.0)
    assert strong.hyperparams == RECIPES["strong"]["hyperparams"]
    assert AttackSettings.from_dict({"recipe": "paper"}) == AttackSettings()
    mine = AttackSettings.from_dict({"recipe": "strong", "timesteps": 500, "counterfactual": None,
                                     "hyperparams": {"batch_size": 32}})  # fmt: skip
    assert (mine.timesteps, mine.counterfactual, mine.hyperparams) == (500, True, {"batch_size": 32})
    assert AttackSettings.from_dict(mine.to_dict()) == mine
    assert "recipe" not in AttackSettings().to_dict()  # runs before recipes existed keep their keys


def test_a_recipe_field_given_the_dataclass_default_survives_the_round_trip() -> None:
    """The ablation's "trees, no DAgger" (dagger_episodes 0, left out as the default) must not read back
    with the recipe's 100: a grid resolves its cells' settings through to_dict."""
    defaults = AttackSettings()
    for recipe, values in RECIPES.items():
        for name in values:
            default = getattr(defaults, name)
            try:
                s = AttackSettings.from_dict({"recipe": recipe, name: "none" if default is None else default})
            except ValueError:  # a combination refused (the recipe's DAgger without its teacher)
                continue
            assert AttackSettings.from_dict(s.to_dict()) == s, (recipe, name)
    trees = AttackSettings.from_dict({"recipe": "trees", "dagger_episodes": 0, "calibrate_episodes": 0})
    assert AttackSettings.from_dict(trees.to_dict()) == trees and trees.dagger_episodes == 0
    # the fields a recipe leaves at their defaults stay out, so the keys of earlier runs still match
    kept = AttackSettings.from_dict({"recipe": "trees"}).to_dict()
    assert not {"dagger_rounds", "clone_balance", "teacher_window"} & set(kept)


def test_redraws_need_a_teacher_with_pgds_random_start() -> None:
    for bad in ({}, {"teacher": "hindsight"}, {"pg": "pgd"}):
        with pytest.raises(ValueError, match="--teacher-redraws"):
            AttackSettings(teacher_redraws=4, **bad)
    with pytest.raises(ValueError, match=">= 0"):
        AttackSettings(teacher="hindsight", pg="pgd", teacher_redraws=-1)


def test_the_teacher_window_order_needs_a_teacher_and_a_known_name() -> None:
    with pytest.raises(ValueError, match="--teacher-window chooses"):
        AttackSettings(teacher_window="earliest")
    with pytest.raises(ValueError, match="--teacher-window takes one of"):
        AttackSettings(teacher="hindsight", teacher_window="latest")
    trees = AttackSettings.from_dict({"recipe": "trees", "teacher_window": "earliest"})
    assert trees.teacher == "hindsight" and trees.to_dict()["teacher_window"] == "earliest"


def test_dagger_without_a_teacher_or_with_no_rounds_is_refused() -> None:
    with pytest.raises(ValueError, match="add --teacher hindsight"):
        AttackSettings(dagger_episodes=10)
    with pytest.raises(ValueError, match="--dagger-rounds >= 1"):
        AttackSettings(teacher="hindsight", dagger_episodes=10, dagger_rounds=0)
