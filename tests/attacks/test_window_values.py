"""bench/window_values.py: its window map is what a replay of each option gives, and its first-window
rule reads the outcome of the option it opens, so the figures in docs/attacks.md rest on exact labels."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from attacks.adversary_env import AdversaryConfig, AdversaryEnv
from attacks.policies import Schedule, run_attacked_episode
from robustdrive.envs.drivers import GapAcceptingDriver
from robustdrive.envs.left_turn import LeftTurnEnv


def test_first_window_opens_the_first_option_over_tau_and_reads_its_outcome(
    bench_module: Callable[[str], Any],
) -> None:
    wv = bench_module("window_values")
    # two episodes of three decisions, options (lure +1, lure -1) x (w = 1, 2)
    y = np.array([[0, 0, 0, 0], [1, 1, 0, 0], [0, 0, 0, 0],  # episode 0: only +1 at t = 1 breaks it
                  [0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0]], dtype=np.int8)  # fmt: skip
    episode, step = np.array([0, 0, 0, 1, 1, 1]), np.array([0, 1, 2, 0, 1, 2])
    p = np.zeros_like(y, dtype=np.float32)
    p[1, 0] = 0.9  # episode 0: opens (+1, w 1) at t = 1 -> crash, 1 attack
    p[4, 1] = 0.8  # episode 1: opens (+1, w 2) at t = 1 -> the map says no crash, 2 attacks
    assert wv.first_window(p, y, episode, step, tau=0.5) == (0.5, 1.5, 1.0)
    # above every value: never fires
    assert wv.first_window(p, y, episode, step, tau=0.95) == (0.0, 0.0, 0.0)
    # an episode that collides unattacked (no option played) counts as a crash without firing
    y[3:] = -1
    assert wv.first_window(p, y, episode, step, tau=0.5) == (1.0, 0.5, 0.5)


def test_neighbour_agreement_pairs_each_decision_with_the_nearest_of_another_episode(
    bench_module: Callable[[str], Any],
) -> None:
    wv = bench_module("window_values")
    # episodes 0 and 1 hold the same two observations; episode 2 is far from both
    x = np.array([[0.0, 0.0], [0.5, 0.5], [0.0, 0.01], [0.5, 0.5], [0.8, 0.2]])
    episode = np.array([0, 0, 1, 1, 2])
    y = np.array([[1, 0], [1, 1], [1, 1], [0, 1], [1, 0]])
    near, mid, far = wv.neighbour_agreement(x, y, episode, edges=(0.0, 0.05, 0.5, 1.0))
    # (0,0) <-> (0,0.01) and (0.5,0.5) <-> (0.5,0.5): 4 decisions, 6 crashing options, 4 crash at the other
    assert (near["decisions"], near["crashing_options"]) == (4, 6) and near["agree"] == 4 / 6
    # (0.8,0.2) -> (0.5,0.5) of episode 0, at L-inf 0.3: its one crashing option crashes there too
    assert (mid["decisions"], mid["crashing_options"], mid["agree"]) == (1, 1, 1.0)
    assert far["decisions"] == 0 and far["agree"] is None


def test_the_window_map_is_what_replaying_each_option_gives(bench_module: Callable[[str], Any]) -> None:
    """The cautious gap driver, forced lures (no gradient), Γ = 2, one seeded episode in real SUMO."""
    wv = bench_module("window_values")
    settings = {"attack": "hindsight", "victim": "driver:cautious", "env": "robustdrive/LeftTurn-v2",
                "force": True, "budget": 2}  # fmt: skip
    maps = wv.label(settings, range(3, 4))
    steps = len(maps["t"])
    assert maps["obs"].shape[0] == steps and maps["y"].shape == (steps, 2 * 2)
    assert set(np.unique(maps["y"])) <= {0, 1}
    critical = np.flatnonzero((maps["y"] == 1).any(axis=1))
    assert len(critical) >= 1  # this episode has critical moments (t = 11 .. 14)
    env = AdversaryEnv(LeftTurnEnv(observation="extended2"), victim=GapAcceptingDriver(), generator=None,
                       config=AdversaryConfig(budget=2, mode="force", clip=False))  # fmt: skip
    try:
        others = np.random.default_rng(0).choice(np.setdiff1d(np.arange(steps), critical), 2, replace=False)
        for t in (critical[0], critical[-1], *others):
            for option in range(4):
                lure, w = [np.array([1.0]), np.array([-1.0])][option // 2], option % 2 + 1
                crashed = run_attacked_episode(env, Schedule(int(t), w, lure), 3).collision
                assert maps["y"][t, option] == int(crashed), (t, option)
    finally:
        env.close()
