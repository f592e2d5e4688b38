"""Black-box generators: the query search uses act() alone and keeps its budget; the surrogate learns the
victim from queries and its error falls with more of them; both run through ``robustdrive attack``."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import robustdrive  # noqa: F401  (registers the env ids)
from attacks.blackbox import (
    QueryBudget,
    QueryBudgetExceeded,
    QueryPerturbation,
    SurrogateFit,
    SurrogatePolicy,
    action_error,
    fit_surrogate,
    surrogate,
)
from robustdrive import registry
from robustdrive.cli import main
from robustdrive.victims import load_victim


class ActOnly:
    """A victim seen through act() alone: touching anything a gradient attack needs fails the test."""

    def __init__(self, victim: Any) -> None:
        self._victim = victim
        self.observation_space, self.action_space = victim.observation_space, victim.action_space
        self.calls = 0
        self.queried = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs)
        self.calls += 1
        self.queried += 1 if x.shape == self.observation_space.shape else len(x)
        return np.asarray(self._victim.act(obs))

    def __getattr__(self, name: str) -> Any:
        raise AssertionError(f"a black-box generator touched the victim's {name}")


@pytest.fixture(scope="module")
def ppo() -> Any:
    return load_victim("zoo:ppo")


@pytest.fixture(scope="module")
def visited(ppo: Any, play_episode: Callable[..., Any]) -> np.ndarray:
    """Observations of real SUMO episodes of zoo:ppo (evaluation seeds, never the surrogate's)."""
    env = gym.make("robustdrive/LeftTurn-v2")
    try:
        return np.concatenate([play_episode(env, seed, ppo.act).acted_on for seed in range(3)]).astype(
            np.float32
        )
    finally:
        env.close()


def test_the_budget_counts_every_observation_and_refuses_one_more(ppo: Any, visited: np.ndarray) -> None:
    budget = QueryBudget(ppo, 5)
    budget.act(visited[0])
    budget.act(visited[1:4], batch=True)
    assert (budget.used, budget.left) == (4, 1)
    with pytest.raises(QueryBudgetExceeded):
        budget.act(visited[:2], batch=True)
    assert budget.used == 4  # a refused batch is not asked


def test_the_query_search_moves_the_victim_toward_the_lure_with_act_alone(
    ppo: Any, visited: np.ndarray
) -> None:
    space = ppo.observation_space
    low, high = space.low, space.high
    gen = QueryPerturbation(epsilon=0.1, queries=100)
    gen.seed(0)
    gaps = []
    for s in visited[::3]:
        clean = float(ppo.act(s)[0])
        for lure in (-1.0, 1.0):
            victim = ActOnly(ppo)
            d = gen(victim, s, np.array([lure], dtype=np.float32), low, high)
            assert (
                np.abs(d).max() <= 0.1 + 1e-6 and np.all(s + d >= low - 1e-6) and np.all(s + d <= high + 1e-6)
            )
            assert victim.queried == gen.last_queries <= 100
            if abs(clean - lure) >= 0.05:  # (about half the time the victim already commands the lure)
                gaps.append(abs(float(ppo.act(s + d)[0]) - lure) / abs(clean - lure))
    # White-box PGD-10 leaves 0.73 of the distance on these victims' states, this search ≈ 0.65.
    assert len(gaps) >= 20 and float(np.mean(gaps)) <= 0.85, np.mean(gaps)


def test_query_settings_are_checked_and_registered() -> None:
    with pytest.raises(ValueError, match="at least 1 \\+ 2·samples = 11"):
        QueryPerturbation(queries=10, samples=5)
    assert registry.load(registry.PERTURBATIONS, "query")(epsilon=0.1, queries=40).queries == 40
    with pytest.raises(ValueError, match="needs a fitted surrogate"):
        surrogate(epsilon=0.1)


def test_the_surrogate_error_falls_with_more_queries_and_keeps_its_budget(
    ppo: Any, visited: np.ndarray, tmp_path: Path
) -> None:
    env = gym.make("robustdrive/LeftTurn-v2")
    errors = {}
    try:
        for queries in (150, 1500):
            victim = ActOnly(ppo)
            model = fit_surrogate(victim, env, SurrogateFit(queries=queries, rounds=2, epochs=30))
            assert victim.queried == model.meta["queries"] <= queries
            errors[queries] = action_error(model, visited, ppo.act(visited).reshape(len(visited), -1))
    finally:
        env.close()
    assert errors[1500] < 0.8 * errors[150], errors
    model.save(tmp_path / "s.pt")
    again = SurrogatePolicy.load(tmp_path / "s.pt")
    np.testing.assert_allclose(again.act(visited[:5]), model.act(visited[:5]), atol=1e-6)
    assert again.meta["queries"] == model.meta["queries"]
    (tmp_path / "bad.pt").write_bytes(b"not a surrogate")
    with pytest.raises(ValueError, match="not a robustdrive surrogate"):
        SurrogatePolicy.load(tmp_path / "bad.pt")


def test_a_scripted_victim_without_gradients_is_attacked_black_box(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    common = ["attack", "--victim", "driver:cautious", "--env", "robustdrive/LeftTurn-v2", "--attack",
              "timed", "--episodes", "2", "--workers", "1", "--compare"]  # fmt: skip
    assert main([*common, "--pg", "pgd", "--out", str(tmp_path / "w")]) == 2
    assert "black-box (--pg query or surrogate)" in capsys.readouterr().err
    assert main([*common, "--pg", "query", "--queries", "30", "--out", str(tmp_path / "q")]) == 0
    assert "victim queries (black-box)" in capsys.readouterr().out
    summary = json.loads((tmp_path / "q" / "metrics.json").read_text())
    records = json.loads((tmp_path / "q" / "records.json").read_text())
    steps = [t for r in records for t in r["trace"] if t["attacked"]]
    assert steps and all(0 < t["queries"] <= 30 for t in steps)
    assert summary["victim_queries"]["attack_total"] == sum(t["queries"] for t in steps)


def test_a_driver_with_settings_is_a_victim(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    common = ["attack", "--env", "robustdrive/LeftTurn-v2", "--attack", "timed", "--pg", "query",
              "--queries", "20", "--episodes", "1", "--workers", "1", "--compare"]  # fmt: skip
    out = tmp_path / "p"
    assert main([*common, "--victim", "driver:expert:pessimism=0.1", "--out", str(out)]) == 0
    assert json.loads((out / "metrics.json").read_text())["episodes"] == 1
    assert main([*common, "--victim", "driver:expert:speed=1", "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "bad driver setting 'speed=1'" in err and "Traceback" not in err
