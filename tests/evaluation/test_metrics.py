"""The paper's metrics with their intervals, on hand-made episode records."""

from __future__ import annotations

import math

import pytest

from robustdrive.evaluation import (
    EpisodeRecord,
    Estimate,
    episode_metrics,
    paired_test,
    proportion,
    sample_mean,
)


def record(seed: int, *, ret: float, collision: bool = False, success: bool = False, speed: float = 10.0):
    return EpisodeRecord(
        seed=seed, episode_return=ret, steps=30, collision=collision, success=success,
        mean_speed=speed, collision_source="sumo" if collision else None, sumo_seed=seed,
    )  # fmt: skip


# ------------------------------------------------------------------------------------------ proportion
def test_wilson_interval_of_zero_successes() -> None:
    e = proportion([False] * 10)
    assert (e.value, e.std, e.low, e.n) == (0.0, 0.0, 0.0, 10)
    assert e.high == pytest.approx(0.2775, abs=1e-4)


def test_wilson_interval_of_all_successes_mirrors_zero() -> None:
    e = proportion([True] * 10)
    assert e.value == 1.0
    assert e.high == pytest.approx(1.0, abs=1e-12)
    assert e.low == pytest.approx(1 - 0.2775, abs=1e-4)


def test_wilson_interval_of_half() -> None:
    e = proportion([True] * 5 + [False] * 5)
    assert e.value == 0.5
    assert e.std == pytest.approx(0.5)
    assert (e.low, e.high) == pytest.approx((0.2366, 0.7634), abs=1e-4)


def test_wilson_interval_known_values() -> None:
    # 1 of 20 and 81 of 263 (textbook values)
    assert (proportion([True] + [False] * 19).low, proportion([True] + [False] * 19).high) == pytest.approx(
        (0.00889, 0.2361), abs=1e-4
    )
    e = proportion([True] * 81 + [False] * 182)
    assert (e.low, e.high) == pytest.approx((0.2553, 0.3662), abs=1e-4)


def test_wilson_interval_narrows_with_more_episodes() -> None:
    small, large = proportion([True, False] * 5), proportion([True, False] * 500)
    assert small.value == large.value == 0.5
    assert large.high - large.low < small.high - small.low
    assert large.low < 0.5 < large.high


def test_proportion_of_nothing_is_nan() -> None:
    e = proportion([])
    assert e.n == 0
    assert all(math.isnan(x) for x in (e.value, e.std, e.low, e.high))


# ----------------------------------------------------------------------------------------- sample_mean
def test_t_interval_of_a_small_sample() -> None:
    e = sample_mean([1.0, 2.0, 3.0, 4.0, 5.0])
    assert e.value == 3.0
    assert e.std == pytest.approx(math.sqrt(2.5))  # ddof = 1
    half = 2.7764451 * math.sqrt(2.5) / math.sqrt(5)  # t(0.975, 4)
    assert (e.low, e.high) == pytest.approx((3.0 - half, 3.0 + half), abs=1e-6)
    assert e.n == 5


def test_t_interval_of_constant_values_is_a_point() -> None:
    e = sample_mean([2.5] * 4)
    assert (e.value, e.std, e.low, e.high) == (2.5, 0.0, 2.5, 2.5)


def test_t_interval_of_one_value_is_unbounded() -> None:
    e = sample_mean([7.0])
    assert (e.value, e.std, e.n) == (7.0, 0.0, 1)
    assert e.low == -math.inf and e.high == math.inf


def test_sample_mean_of_nothing_is_nan() -> None:
    e = sample_mean([])
    assert e.n == 0 and math.isnan(e.value)


def test_estimate_serialises_and_prints() -> None:
    e = Estimate(value=0.5, std=0.1, low=0.25, high=0.75, n=8)
    assert e.to_dict() == {"value": 0.5, "std": 0.1, "low": 0.25, "high": 0.75, "n": 8}
    assert str(e) == "0.500 [0.250, 0.750]"


# -------------------------------------------------------------------------------------- episode_metrics
def test_episode_metrics_on_hand_made_records() -> None:
    records = [
        record(0, ret=25.0, success=True, speed=12.0),
        record(1, ret=27.0, success=True, speed=14.0),
        record(2, ret=9.0, collision=True, speed=11.0),
        record(3, ret=3.0, speed=1.0),  # timed out before the turn
    ]
    m = episode_metrics(records)
    assert set(m) == {"SR", "CR", "timeout", "AS", "AR"}
    assert all(e.n == 4 for e in m.values())
    assert m["SR"].value == 0.5
    assert m["CR"].value == 0.25
    assert m["timeout"].value == 0.25
    assert m["SR"].value + m["CR"].value + m["timeout"].value == 1.0
    assert m["AS"].value == pytest.approx(9.5)
    assert m["AR"].value == pytest.approx(16.0)
    assert m["AR"].std == pytest.approx(sample_mean([25.0, 27.0, 9.0, 3.0]).std)
    assert (m["CR"].low, m["CR"].high) == (proportion([0, 0, 1, 0]).low, proportion([0, 0, 1, 0]).high)


def test_bootstrap_mean_is_seeded_and_brackets_the_mean() -> None:
    from robustdrive.evaluation import bootstrap_mean

    values = [0.0] * 10 + [10.0] * 30  # bimodal, like returns with collisions
    a, b = bootstrap_mean(values), bootstrap_mean(values)
    assert a == b and a.value == pytest.approx(7.5) and a.n == 40
    assert a.low < 7.5 < a.high and a.high - a.low < 3.0
    assert bootstrap_mean([4.0] * 5).low == bootstrap_mean([4.0] * 5).high == 4.0
    assert bootstrap_mean([]).n == 0


def test_episode_metrics_use_the_bootstrap_for_means() -> None:
    from robustdrive.evaluation import bootstrap_mean

    records = [record(i, ret=float(i), speed=float(i)) for i in range(10)]
    m = episode_metrics(records)
    assert (m["AR"].low, m["AR"].high) == (bootstrap_mean(range(10)).low, bootstrap_mean(range(10)).high)


def test_record_to_dict() -> None:
    r = record(4, ret=1.5, collision=True)
    assert r.to_dict()["collision_source"] == "sumo"
    assert EpisodeRecord(**r.to_dict()) == r


# ------------------------------------------------------------------------------------------ ANA and AE
def test_attack_efficiency_is_eq_11() -> None:
    from robustdrive.evaluation import attack_efficiency

    assert attack_efficiency(collisions=[True, True, False, True], attacks=[2, 4, 0, 2]) == pytest.approx(
        0.75 * math.exp(-0.1)
    )
    assert attack_efficiency(collisions=[True], attacks=[0]) == 1.0
    assert math.isnan(attack_efficiency(collisions=[], attacks=[]))


def test_attack_metrics_carry_ana_and_ae_with_intervals() -> None:
    import dataclasses

    from robustdrive.evaluation import attack_metrics

    records = [
        dataclasses.replace(record(i, ret=5.0, collision=i % 2 == 0), attacks=1 + i % 3) for i in range(40)
    ]
    m = attack_metrics(records)
    ana = sum(r.attacks for r in records) / 40
    assert m["ANA"].value == pytest.approx(ana) and m["ANA"].n == 40
    assert m["AE"].value == pytest.approx(0.5 * math.exp(-0.05 * ana))
    assert m["AE"].low < m["AE"].value < m["AE"].high
    assert attack_metrics(records) == m  # the bootstrap is seeded


# ------------------------------------------------------------------------------------------ paired test
def test_paired_test_counts_discordant_episodes_and_gives_mcnemars_exact_p() -> None:
    a = [record(i, ret=0.0, collision=i < 12) for i in range(40)]  # collides on seeds 0-11
    b = [record(i, ret=0.0, collision=i in (0, 1, 30)) for i in range(40)]  # on 0, 1 and 30
    t = paired_test(a, b)
    assert (t.only_a, t.only_b) == (10, 1)
    assert t.diff.value == pytest.approx((12 - 3) / 40)
    assert t.diff.low < t.diff.value < t.diff.high and t.diff.n == 40
    assert t.p_value == pytest.approx(2 * 12 / 2**11)  # 2 · P(X ≤ 1), X ~ Bin(11, 1/2)
    assert paired_test(a, a).p_value == 1.0 and paired_test(a, a).diff.value == 0.0
    assert paired_test(a, b).to_dict() == t.to_dict()  # seeded
    with pytest.raises(ValueError, match="same episode seeds"):
        paired_test(a, b[::-1])
