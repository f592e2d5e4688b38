"""The ``trees`` learner: its numpy trees are scikit-learn's, it attacks where the labels do with their
lure, it saves and loads without unpickling, and the calibration and the runner take it like a PPO one."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from sklearn.ensemble import GradientBoostingClassifier

from attacks.build import weights_digest
from attacks.calibration import _switch
from attacks.trees import (
    CALIBRATION_OFFSETS,
    TREE_SETTINGS,
    TreeAdversary,
    _Forest,
    is_tree_adversary,
    physics_features,
    shown_cars,
)
from robustdrive.attack_settings import AttackSettings
from robustdrive.envs import observation as ob

SPACES = (gym.spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32),
          gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32))  # fmt: skip


def _labels(n: int = 3000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A rare attack class (≈ 10%), its lure +1 or −1 by another feature."""
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, size=(n, 6)).astype(np.float32)
    on = obs[:, 0] > 0.8
    lure = np.where(obs[:, 1:2] > 0, 1.0, -1.0).astype(np.float32)
    return obs, np.where(on, 1.0, -1.0).astype(np.float32), lure


def _fitted(seed: int = 0) -> TreeAdversary:
    obs, switch, lure = _labels()
    return TreeAdversary.fit(obs, switch, lure, *SPACES, state_dim=4, v_max=15.0, seed=seed)


def test_the_numpy_trees_give_scikit_learns_logit() -> None:
    obs, switch, _ = _labels()
    model = GradientBoostingClassifier(init="zero", random_state=0, **TREE_SETTINGS).fit(obs, switch > 0)
    probe = np.random.default_rng(1).uniform(-1.2, 1.2, size=(500, 6))
    np.testing.assert_allclose(_Forest.of(model).logit(probe), model.decision_function(probe), atol=1e-9)


def test_the_trees_attack_where_the_labels_do_with_their_lure() -> None:
    obs, switch, lure = _labels()
    out = _fitted().act(obs)
    on = switch > 0
    attacks = out[:, 0] >= 0
    assert attacks[on].mean() > 0.95 and np.mean(attacks == on) > 0.95
    np.testing.assert_array_equal(out[on & attacks, 1], lure[on & attacks, 0])  # the corner, ±1
    single = _fitted().act(obs[0])
    assert single.shape == (2,) and single.dtype == np.float32


def test_the_adversary_refuses_an_observation_of_another_shape() -> None:
    with pytest.raises(ValueError, match="observations of 6 floats"):
        _fitted().act(np.zeros(7, np.float32))


def test_a_saved_tree_adversary_loads_as_it_was_without_pickle(tmp_path: Path) -> None:
    model = _fitted()
    model.bias = -0.5
    path = tmp_path / "adversary.zip"
    model.save(path)
    assert is_tree_adversary(path) and not is_tree_adversary(tmp_path / "missing.zip")
    loaded = TreeAdversary.load(path)
    probe = np.random.default_rng(2).uniform(-1, 1, size=(200, 6)).astype(np.float32)
    np.testing.assert_array_equal(loaded.act(probe), model.act(probe))
    assert weights_digest(loaded) == weights_digest(model)
    assert loaded.observation_space == SPACES[0] and loaded.action_space == SPACES[1]
    import zipfile

    assert sorted(zipfile.ZipFile(path).namelist()) == ["tree_adversary.json", "trees.npz"]


def test_the_training_seed_changes_the_trees() -> None:
    assert weights_digest(_fitted(0)) != weights_digest(_fitted(1))
    assert weights_digest(_fitted(0)) == weights_digest(_fitted(0))


def test_the_calibration_shifts_the_trees_threshold() -> None:
    obs, switch, lure = _labels()
    noisy = np.where(np.random.default_rng(3).uniform(size=len(obs)) < 0.1, -switch, switch)  # uncertain
    model = TreeAdversary.fit(obs, noisy, lure, *SPACES, state_dim=4, v_max=15.0, seed=0)
    offsets, get, set_bias = _switch(model)
    assert tuple(offsets) == CALIBRATION_OFFSETS and get() == 0.0
    before = (model.act(obs)[:, 0] >= 0).sum()
    set_bias(-2.0)
    assert model.bias == -2.0 and (model.act(obs)[:, 0] >= 0).sum() < before


def test_physics_features_read_the_time_gap_to_the_conflict_area() -> None:
    _, high = ob.bounds("extended2", 3)
    state = np.ones((1, high.shape[0]), np.float32)
    cars = shown_cars(state.shape[1])
    assert cars == 6 and shown_cars(26) == 0
    state[0, 0] = 10.0 / 15.0  # ego at 10 m/s
    state[0, ob.EXTENDED] = 50.0 / ob.SENSOR_RANGE  # 50 m from the conflict area: there in 5 s
    state[0, ob.EXTENDED + 2] = 6.0 / ob.TTA_RANGE  # the first oncoming car arrives in 6 s
    feats = physics_features(state, cars, v_max=15.0)[0] * ob.TTA_RANGE
    speed, ego, gap0 = feats[0], feats[1], feats[2]
    assert speed == pytest.approx(10.0) and ego == pytest.approx(5.0) and gap0 == pytest.approx(1.0)
    assert feats[-2] == pytest.approx(1.0)  # the nearest gap ahead of the ego
    assert physics_features(state[:, :26], 0, 15.0).shape == (1, 0)


def test_the_trees_learner_needs_a_teacher_and_the_recipe_brings_one() -> None:
    with pytest.raises(ValueError, match="--teacher hindsight"):
        AttackSettings.from_dict({"victim": "zoo:ppo", "learner": "trees"})
    s = AttackSettings.from_dict({"victim": "zoo:ppo", "recipe": "trees"})
    assert s.learner == "trees" and s.teacher == "hindsight" and s.timesteps == 0 and s.calibrate_episodes
    assert s.dagger_episodes == 100  # one DAgger round: +0.05-0.07 CR on each zoo:ppo seed (docs/attacks.md)
    assert "learner" not in AttackSettings.from_dict({"victim": "zoo:ppo"}).to_dict()


@pytest.mark.slow  # the teacher labels 4 episodes of the gap driver (forced lures), DAgger 2 (~1 min)
def test_the_trees_recipe_runs_end_to_end_and_its_adversary_is_reused(tmp_path: Path) -> None:
    from attacks.runner import run_attack

    s = AttackSettings.from_dict({
        "attack": "action-modification", "victim": "driver:cautious", "env": "robustdrive/LeftTurn-v2",
        "episodes": 4, "budget": 3, "recipe": "trees", "teacher_episodes": 4, "dagger_episodes": 2,
        "calibrate_episodes": 2, "n_envs": 1,
    })  # fmt: skip
    outcome = run_attack(s, tmp_path / "run")
    cost = json.loads((tmp_path / "run" / "train.json").read_text())
    assert cost["learner"] == "trees" and cost["dagger_round1"]["episodes"] == 2
    assert cost["env_steps"] > cost["teacher_env_steps"] > 0
    assert cost["calibration"]["offset"] in CALIBRATION_OFFSETS
    adversary = tmp_path / "run" / "adversary.zip"
    assert is_tree_adversary(adversary)
    assert TreeAdversary.load(adversary).bias == cost["calibration"]["offset"]
    again = run_attack(s, tmp_path / "run")  # the trained adversary is reused, the records too
    assert [r.to_dict() for r in again.records] == [r.to_dict() for r in outcome.records]


@pytest.mark.slow  # labels 12 episodes of the gap driver, trains the paper's PPO for 512 steps (~2 min)
def test_the_default_recipe_at_a_tiny_budget_breaks_more_than_the_papers(tmp_path: Path) -> None:
    """The issue's check of the default (trees) recipe: with a dozen labelled episodes it already breaks
    more of the same seeded episodes than the paper's recipe, against the yielding gap driver."""
    from attacks.runner import run_attack

    base = {"attack": "action-modification", "victim": "driver:cautious", "env": "robustdrive/LeftTurn-v2",
            "episodes": 8, "budget": 3, "n_envs": 1}  # fmt: skip
    trees = AttackSettings.from_dict({**base, "recipe": "trees", "teacher_episodes": 12, "dagger_episodes": 0,
                                      "calibrate_episodes": 4})  # fmt: skip
    paper = AttackSettings.from_dict({**base, "recipe": "paper", "timesteps": 512})
    cr = {name: run_attack(s, tmp_path / name).summary["metrics"]["CR"]["value"]
          for name, s in (("trees", trees), ("paper", paper))}  # fmt: skip
    assert cr["trees"] > cr["paper"], cr
