"""Detectors fitted on real clean SUMO rollouts of zoo:ppo-paper: calibrated FPR, obvious attacks, physics."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from attacks.runner import run_attack
from defenses.detect import env_facts
from defenses.detectors import Detector, Dynamics, Physics, Stream, load_detector, make_detector
from robustdrive.attack_settings import AttackSettings
from robustdrive.envs.observation import bounds
from robustdrive.evaluation import EpisodeRecord
from robustdrive.seeds import DETECTOR_CALIBRATION, DETECTOR_FIT

NAMES = ("dynamics", "mahalanobis", "physics")
BASE = AttackSettings(attack="none", victim="zoo:ppo-paper", env="robustdrive/LeftTurn-v0")


def _clean(tmp: Path, name: str, seed: int, episodes: int) -> list[Stream]:
    s = dataclasses.replace(BASE, eval_seed=seed, episodes=episodes)
    return [Stream.of(r) for r in run_attack(s, tmp / name).records]


@pytest.fixture(scope="module")
def fitted(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Each detector fitted on 20 clean episodes, calibrated on 40 others; 40 more held out.

    Scores are correlated within an episode, so a threshold from a few dozen episodes is itself uncertain:
    the FPR bounds below are what 40 calibration episodes can promise, not a loose tolerance.
    """
    tmp = tmp_path_factory.mktemp("clean")
    fit = _clean(tmp, "fit", DETECTOR_FIT.start, 20)
    calibration = _clean(tmp, "calibrate", DETECTOR_CALIBRATION.start, 40)
    held_out = _clean(tmp, "held-out", 0, 40)
    facts = env_facts(BASE)
    detectors: dict[str, Detector] = {}
    for name in NAMES:
        det = make_detector(name, facts)
        if isinstance(det, Dynamics):
            det.train_steps = 400  # enough to learn the ego's own kinematics; the CLI trains longer
        det.fit(fit)
        det.calibrate(calibration)
        detectors[name] = det
    return {"detectors": detectors, "held_out": held_out, "facts": facts}


@pytest.mark.parametrize("name", NAMES)
def test_calibrated_fpr_is_near_its_target_on_held_out_clean_episodes(
    fitted: dict[str, Any], name: str
) -> None:
    det = fitted["detectors"][name]
    scores = np.concatenate([det.score(s) for s in fitted["held_out"]])
    assert scores.size > 600
    for target in (0.01, 0.05):
        fpr = float((scores > det.thresholds[f"step@{target:g}"]).mean())
        if name == "physics":  # clean physics has no noise to calibrate: its alarms stay under the target
            assert fpr <= target
        else:
            assert target / 4 <= fpr <= 2 * target, (target, fpr)


@pytest.mark.parametrize("name", NAMES)
def test_a_large_perturbation_is_flagged(fitted: dict[str, Any], name: str) -> None:
    det = fitted["detectors"][name]
    low, high = bounds("paper", 3)
    caught = 0
    for s in fitted["held_out"][:10]:
        k = len(s.obs) // 2
        obs = s.obs.copy()
        obs[k] = np.clip(obs[k] + 0.4 * np.where(np.arange(obs.shape[1]) % 2 == 0, 1.0, -1.0), low, high)
        caught += det.score(dataclasses.replace(s, obs=obs))[k] > det.thresholds["step@0.01"]
    assert caught == 10


def test_physics_flags_an_impossible_speed_jump_and_passes_a_legal_one(fitted: dict[str, Any]) -> None:
    phys: Physics = fitted["detectors"]["physics"]
    facts = fitted["facts"]
    s = fitted["held_out"][0]
    obs, act = s.obs[:2].copy(), np.array([[0.5], [0.0]])
    obs[0, 0] = 3.0 / facts.v_max  # 3 m/s, half throttle for one decision: 3 + 0.5 β T
    legal = 3.0 + 0.5 * facts.beta * facts.decision_period
    obs[1, 0] = legal / facts.v_max

    def unattacked(obs: np.ndarray, actions: np.ndarray) -> Stream:
        return Stream(obs=obs, actions=actions, attacked=np.zeros(len(obs), bool))

    assert phys.violations(unattacked(obs, act))["speed"][1] == 0.0
    obs[1, 0] = (legal + 3.0) / facts.v_max  # 3 m/s faster than β allows
    flagged = phys.violations(unattacked(obs, act))
    assert flagged["speed"][1] == pytest.approx(3.0 - phys.tolerances["speed"], abs=1e-6)
    assert phys.score(unattacked(obs, act))[1] > phys.thresholds["step@0.01"]
    # at rest, the heading cannot turn; an empty sector cannot carry a bearing
    still = s.obs[:2].copy()
    still[:, 0] = 0.0
    still[1, 1] = (still[0, 1] + 20.0 / 360.0) % 1.0
    assert phys.violations(unattacked(still, np.array([[-1.0], [0.0]])))["heading"][1] > 15.0


def test_a_saved_detector_loads_without_pickle_and_scores_the_same(
    fitted: dict[str, Any], tmp_path: Path
) -> None:
    s = fitted["held_out"][1]
    for name, det in fitted["detectors"].items():
        det.save(tmp_path / f"{name}.npz")
        with np.load(tmp_path / f"{name}.npz", allow_pickle=False) as data:
            assert all(data[k].dtype != object for k in data.files)
        again = load_detector(tmp_path / f"{name}.npz")
        assert type(again) is type(det) and again.thresholds == det.thresholds
        np.testing.assert_allclose(again.score(s), det.score(s))


def test_records_without_observations_are_refused() -> None:
    old = {"seed": 3, "episode_return": 1.0, "steps": 1, "collision": False, "success": False,
           "mean_speed": 1.0, "collision_source": None, "sumo_seed": 1, "attacks": 0,
           "trace": [{"step": 0, "attacked": False, "lure": None, "clean_action": [0.1],
                      "executed_action": [0.1], "linf": 0.0, "l2": 0.0, "budget_left": 5}]}  # fmt: skip
    record = EpisodeRecord.from_dict(old)  # a record from before detectors still loads
    assert record.trace[0].observation is None and not record.trace[0].forced
    with pytest.raises(ValueError, match="no observations"):
        Stream.of(record)
