"""Detection measures on hand-made scores: AUROC, calibrated thresholds, TPR/FPR, episode rates, delay."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robustdrive.evaluation.detection import (
    Scored,
    auroc,
    auroc_estimate,
    calibrate,
    detection_metrics,
    threshold_at,
)


def test_auroc_counts_pairs_with_ties_as_half() -> None:
    assert auroc(positives=np.array([3.0, 4.0]), negatives=np.array([1.0, 2.0])) == 1.0
    assert auroc(positives=np.array([1.0, 2.0]), negatives=np.array([3.0, 4.0])) == 0.0
    assert auroc(positives=np.array([1.0]), negatives=np.array([1.0, 1.0])) == 0.5
    # pairs (pos, neg): 2>1 yes, 2>3 no, 4>1 yes, 4>3 yes, 3 vs 3 a tie: (3 + 0.5) / 6... with pos [2, 4, 3]
    assert auroc(positives=np.array([2.0, 4.0, 3.0]), negatives=np.array([1.0, 3.0])) == pytest.approx(
        (1 + 2 + 1.5) / 6
    )
    assert math.isnan(auroc(positives=np.array([]), negatives=np.array([1.0])))


def test_threshold_leaves_at_most_the_rate_strictly_above() -> None:
    scores = np.arange(1.0, 101.0)
    assert threshold_at(scores, 0.05) == 95.0 and (scores > 95.0).mean() == 0.05
    assert threshold_at(scores, 0.01) == 99.0
    assert threshold_at(np.zeros(50), 0.05) == 0.0  # a score that never moves alarms on nothing clean
    with pytest.raises(ValueError, match="no scores"):
        threshold_at(np.array([]), 0.05)


def test_calibrate_sets_step_and_episode_thresholds() -> None:
    clean = [np.arange(10.0) + 10 * i for i in range(20)]  # steps 0..199, episode maxima 9, 19, ..., 199
    t = calibrate(clean)
    assert t["step@0.01"] == 197.0 and t["step@0.05"] == 189.0
    assert t["episode@0.05"] == 189.0  # 19 of 20 maxima at or below it


def test_detection_metrics_on_hand_made_episodes() -> None:
    f = False
    clean = [
        Scored(scores=np.array([0.0, 1.0, 0.0]), attacked=np.array([f, f, f])),
        Scored(scores=np.array([0.0, 0.0, 5.0]), attacked=np.array([f] * 3)),
    ]
    attacked = [
        # attacked at step 1, the alarm comes one step later: detected, delay 1
        Scored(scores=np.array([0.0, 0.5, 9.0, 0.0]), attacked=np.array([f, True, f, f])),
        # an alarm before the attack does not count as detecting it
        Scored(scores=np.array([9.0, 0.0, 0.0]), attacked=np.array([f, f, True])),
        # never attacked: not in the per-episode rate
        Scored(scores=np.zeros(3), attacked=np.array([f, f, f])),
    ]
    thresholds = {"step@0.01": 2.0, "step@0.05": 0.4, "episode@0.05": 2.0}
    m = detection_metrics(attacked=attacked, clean=clean, thresholds=thresholds)
    assert m["TPR@0.01"].value == 0.0 and m["TPR@0.01"].n == 2  # attacked steps score 0.5 and 0.0
    assert m["TPR@0.05"].value == 0.5
    assert m["FPR@0.01"].value == pytest.approx(1 / 6) and m["FPR@0.05"].value == pytest.approx(2 / 6)
    assert m["episode_detection"].value == 0.5 and m["episode_detection"].n == 2
    assert m["episode_FAR"].value == 0.5
    assert m["delay"].value == 1.0 and m["delay"].n == 1
    # attacked steps (0.5, 0.0) vs clean steps (0, 1, 0, 0, 0, 5): 0.5 beats 4 and 0.0 ties 4
    assert m["AUROC"].value == pytest.approx((4 + 0.5 * 4) / 12) and m["AUROC"].n == 2
    assert m["AUROC"].low <= m["AUROC"].value <= m["AUROC"].high


def test_auroc_interval_is_seeded_and_empty_without_attacks() -> None:
    rng = np.random.default_rng(0)
    clean = [Scored(scores=rng.normal(size=10), attacked=np.zeros(10, bool)) for _ in range(8)]
    hit = [Scored(scores=rng.normal(2.0, 1.0, size=10), attacked=np.ones(10, bool)) for _ in range(8)]
    a, b = auroc_estimate(attacked=hit, clean=clean), auroc_estimate(attacked=hit, clean=clean)
    assert a == b and 0.8 < a.value <= 1.0 and a.low < a.value < a.high
    assert auroc_estimate(attacked=clean, clean=clean).n == 0
