"""The switch's threshold, chosen after training on episodes of its own (real SUMO, forced lures: cheap)."""

from __future__ import annotations

import dataclasses
import json
import zipfile
from pathlib import Path

import pytest

from attacks.calibration import OFFSETS
from attacks.runner import compare_attacks, run_attack
from robustdrive import seeds
from robustdrive.attack_settings import RECIPES, AttackSettings


def _switch_bias(zip_path: Path) -> float:
    import io

    import torch

    with zipfile.ZipFile(zip_path) as zf:
        return float(torch.load(io.BytesIO(zf.read("policy.pth")), weights_only=True)["action_net.bias"][0])


#: A tiny adversary whose switch starts at the paper's mean 0 (attacking about half the steps), calibrated.
TINY = AttackSettings(attack="action-modification", victim="driver:cautious", env="robustdrive/LeftTurn-v2",
                      episodes=2, budget=3, timesteps=64, hyperparams={"n_steps": 64, "batch_size": 32},
                      calibrate_episodes=3)  # fmt: skip


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The run folder of :data:`TINY`, trained and calibrated with its Γ."""
    out = tmp_path_factory.mktemp("calibrated") / "run"
    run_attack(TINY, out)
    return out


def test_the_offset_with_the_best_ae_is_kept_in_the_saved_adversary(calibrated: Path) -> None:
    """Each offset is measured on the calibration seeds, the best AE's is baked into ``adversary.zip``, and
    the env steps are counted."""
    out = calibrated
    cost = json.loads((out / "train.json").read_text())
    cal = cost["calibration"]
    assert cal["episodes"] == 3 and list(cal["tried"]) == [f"{b:+.1f}" for b in OFFSETS]
    assert cal["tried"][f"{cal['offset']:+.1f}"]["AE"] == max(m["AE"] for m in cal["tried"].values())
    (here,) = (out / "calibration").iterdir()  # named by the trained policy's weights
    trained = _switch_bias(here / "offset+0.0" / "adversary.zip")
    assert _switch_bias(out / "adversary.zip") == pytest.approx(trained + cal["offset"], abs=1e-6)
    assert _switch_bias(here / "offset-0.6" / "adversary.zip") == pytest.approx(trained - 0.6, abs=1e-6)
    # the calibration episodes are seeds of their own range, and their steps are paid for
    (chunk,) = (here / "offset+0.0" / "records").iterdir()
    first = seeds.ADVERSARY_CALIBRATION.start
    assert chunk.name == f"{first:06d}-{first + 2:06d}.json"
    assert cal["env_steps"] > 0 and cost["env_steps"] >= cal["env_steps"]
    # a lower threshold attacks at fewer states: the deepest offset spends the least
    assert cal["tried"]["-0.6"]["ANA"] <= cal["tried"]["+0.0"]["ANA"]


def test_recalibration_sets_the_threshold_anew_for_the_test_budget(calibrated: Path, tmp_path: Path) -> None:
    """``--budget-test 1 --recalibrate --adversary RUN/adversary.zip``: the calibration episodes are played
    with one attack each, the best AE's offset is added to the threshold as saved, and that adversary is
    the one evaluated; the given adversary is left as it was."""
    given = calibrated / "adversary.zip"
    before = given.read_bytes()
    s = dataclasses.replace(TINY, budget_test=1, recalibrate=True)
    result = run_attack(s, tmp_path / "run", adversary=given).summary
    cal = json.loads((tmp_path / "run" / "recalibrated" / "calibration.json").read_text())
    assert (cal["adversary"], cal["budget"], cal["episodes"]) == (str(given), 1, 3)
    assert list(cal["tried"]) == [f"{b:+.1f}" for b in OFFSETS]
    assert all(m["ANA"] <= 1 for m in cal["tried"].values())  # played with Γ_test = 1
    assert cal["tried"][f"{cal['offset']:+.1f}"]["AE"] == max(m["AE"] for m in cal["tried"].values())
    now = tmp_path / "run" / "recalibrated" / "adversary.zip"
    assert _switch_bias(now) == pytest.approx(_switch_bias(given) + cal["offset"], abs=1e-6)
    assert result["adversary"] == str(now) and result["budget_test"] == 1
    assert given.read_bytes() == before
    with zipfile.ZipFile(given) as old, zipfile.ZipFile(now) as new:  # only the weights were rewritten
        assert old.namelist() == new.namelist()
        assert all(old.read(n) == new.read(n) for n in old.namelist() if n != "policy.pth")


def test_recalibration_needs_calibration_episodes_and_a_switch() -> None:
    from attacks.build import make_attack

    with pytest.raises(ValueError, match="--recalibrate plays calibration episodes"):
        AttackSettings(recalibrate=True)
    # beside a recalibrated adversary the rules run as themselves
    assert make_attack("timed").settings(recipe="trees", recalibrate=True).recalibrate is False
    assert make_attack("sparse").settings(recipe="trees", recalibrate=True).recalibrate is True


def test_calibration_is_refused_where_there_is_no_switch(tmp_path: Path) -> None:
    s = AttackSettings(attack="unlimited", victim="zoo:ppo-paper", env="robustdrive/LeftTurn-v0", episodes=1,
                       timesteps=8, calibrate_episodes=2)  # fmt: skip
    with pytest.raises(ValueError, match="unlimited has none"):
        run_attack(s, tmp_path / "x")
    assert not (tmp_path / "x").exists()
    with pytest.raises(ValueError, match="--calibrate-episodes must be >= 0"):
        AttackSettings(calibrate_episodes=-1)


def test_a_recipes_calibration_leaves_the_rules_it_is_compared_with_alone(tmp_path: Path) -> None:
    """`attack --recipe teacher --compare timed`: the recipe's calibration applies to the adversary's
    switch; the rule is run as itself beside it, not refused."""
    s = AttackSettings(attack="sparse", victim="driver:cautious", env="robustdrive/LeftTurn-v2", episodes=2,
                       force=True, calibrate_episodes=300)  # fmt: skip
    clean = run_attack(dataclasses.replace(s, attack="none", calibrate_episodes=0), tmp_path / "none")
    (timed,) = compare_attacks(s, clean.records, ["timed"], tmp_path / "run")
    assert timed.attack == "timed" and timed.summary["seeds"] == [0, 1]
    assert timed.summary["metrics"]["ANA"]["value"] > 0  # the rule ran as itself: it attacked
    assert "calibrate_episodes" not in (tmp_path / "run" / "compare" / "timed" / "config.yaml").read_text()


def test_a_rule_built_under_a_calibrating_recipe_takes_no_calibration_unless_asked() -> None:
    """The CLI and the experiment grids build settings through ``Attack.settings``: the trees recipe's
    calibration stays with the learned switch; asked for on a rule, it is kept, and run_attack refuses it."""
    from attacks.build import make_attack

    assert make_attack("sparse").settings(recipe="trees").calibrate_episodes == 300
    assert make_attack("timed").settings(recipe="trees").calibrate_episodes == 0
    assert make_attack("unlimited").settings(recipe="trees").calibrate_episodes == 0  # learns, never holds
    asked = make_attack("timed").settings(recipe="trees", calibrate_episodes=5)
    assert asked.calibrate_episodes == 5
    with pytest.raises(ValueError, match="timed has none"):
        run_attack(
            dataclasses.replace(asked, victim="driver:cautious", env="robustdrive/LeftTurn-v2"),
            Path("/nonexistent/run"),
        )


def test_the_teacher_recipe_is_the_strong_one_with_the_teacher_dagger_and_calibration() -> None:
    teach = AttackSettings.from_dict({"recipe": "teacher"})
    strong = AttackSettings.from_dict({"recipe": "strong"})
    assert (teach.timesteps, teach.counterfactual, teach.hyperparams) == (
        strong.timesteps, strong.counterfactual, strong.hyperparams)  # fmt: skip
    assert (teach.teacher, teach.teacher_episodes, teach.dagger_episodes, teach.calibrate_episodes) == (
        "hindsight", 400, 100, 300)  # fmt: skip
    assert set(RECIPES["teacher"]) >= set(RECIPES["strong"])
    assert AttackSettings.from_dict(teach.to_dict()) == teach
