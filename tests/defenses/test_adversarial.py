"""Adversarial training: the regulariser's terms, the attacked fine-tuning env, the loop's resume, the CLI."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from torch import nn

from defenses.adversarial import LoopConfig, _hardening_env, adversarial_train, attacker_settings, seeds_table
from defenses.hardening import anchor_loss, batched_pgd, consistency_loss
from robustdrive.cli import main

BOUNDS = (torch.full((4,), -1.0), torch.full((4,), 1.0))
ACT_BOUNDS = (torch.full((1,), -1.0), torch.full((1,), 1.0))


def _actor(seed: int) -> nn.Module:
    torch.manual_seed(seed)
    return nn.Sequential(nn.Linear(4, 32), nn.Tanh(), nn.Linear(32, 1), nn.Tanh())


def _states(n: int = 128) -> torch.Tensor:
    return torch.as_tensor(np.random.default_rng(0).uniform(-0.8, 0.8, size=(n, 4)), dtype=torch.float32)


def test_consistency_is_zero_without_a_perturbation() -> None:
    actor, obs = _actor(0), _states()
    lures = torch.ones(len(obs), 1)
    assert float(consistency_loss(actor, obs, lures, 0.0, 10, BOUNDS, ACT_BOUNDS).detach()) == 0.0
    assert float(consistency_loss(actor, obs, lures, 0.1, 10, BOUNDS, ACT_BOUNDS).detach()) > 0.0


def test_pgd_moves_toward_the_lure_inside_the_ball_and_bounds() -> None:
    actor, obs = _actor(0), _states()
    lures = torch.ones(len(obs), 1)
    delta = batched_pgd(actor, obs, lures, 0.1, 10, *BOUNDS)
    assert float(delta.abs().max()) <= 0.1 + 1e-6
    assert torch.all(obs + delta <= 1.0 + 1e-6) and torch.all(obs + delta >= -1.0 - 1e-6)
    with torch.no_grad():
        assert float(actor(obs + delta).mean()) > float(actor(obs).mean())


def test_consistency_steps_pull_the_perturbed_action_back() -> None:
    actor, obs = _actor(0), _states()
    lures = torch.ones(len(obs), 1)

    def gap() -> float:  # the action's move under a fresh attack on the current actor
        delta = batched_pgd(actor, obs, lures, 0.1, 10, *BOUNDS)
        with torch.no_grad():
            return float((actor(obs + delta) - actor(obs)).abs().mean())

    before = gap()
    opt = torch.optim.Adam(actor.parameters(), lr=1e-2)
    for _ in range(100):
        opt.zero_grad()
        consistency_loss(actor, obs, lures, 0.1, 5, BOUNDS, ACT_BOUNDS).backward()
        opt.step()
    assert gap() < 0.5 * before


def test_the_anchor_brings_the_clean_action_back_to_the_starting_policy() -> None:
    reference, actor, obs = _actor(0), _actor(1), _states()
    with torch.no_grad():
        before = float((actor(obs) - reference(obs)).abs().mean())
    assert float(anchor_loss(reference, reference, obs, ACT_BOUNDS)) == 0.0
    opt = torch.optim.Adam(actor.parameters(), lr=1e-2)
    for _ in range(200):
        opt.zero_grad()
        anchor_loss(actor, reference, obs, ACT_BOUNDS).backward()
        opt.step()
    with torch.no_grad():
        after = float((actor(obs) - reference(obs)).abs().mean())
    assert after < 0.1 * before


def test_the_behaviour_term_gets_the_starting_policy_on_the_clean_states_seen() -> None:
    """With ``bc_weight`` > 0 the anchor also acts inside the actor loss (FNI's own term, SAC's and TD3's
    added one): its demonstrations are π₀'s clipped actions on every clean state kept, refreshed with
    each regulariser run, in the actor's action range."""
    from types import SimpleNamespace

    from defenses.hardening import Regulariser, RegulariserConfig

    given: list[tuple[np.ndarray, np.ndarray]] = []
    reference = SimpleNamespace(action_tensor=lambda obs: 3.0 * obs[:, :1])  # leaves [-1, 1]: clipped
    regulariser = Regulariser(RegulariserConfig(), "fni", reference, 0.1, 5)
    regulariser.act_bounds = ACT_BOUNDS
    regulariser.model = SimpleNamespace(policy=SimpleNamespace(scale_action=lambda a: a / 2))
    regulariser._behaviour = SimpleNamespace(set_demonstrations=lambda o, a: given.append((o, a)))
    regulariser._demonstrate()
    assert not given and regulariser.demonstrations == 0  # nothing seen yet: none kept
    visited = _states(50).numpy()
    regulariser._visited = visited
    regulariser._demonstrate()
    ((obs, actions),) = given
    np.testing.assert_array_equal(obs, visited)
    np.testing.assert_array_equal(actions, np.clip(3.0 * visited[:, :1], -1.0, 1.0))  # already the actor's
    assert regulariser.demonstrations == 50
    regulariser.act_bounds = (torch.full((1,), -2.0), torch.full((1,), 2.0))  # rescaled into [-1, 1]
    regulariser._demonstrate()
    np.testing.assert_allclose(given[-1][1], np.clip(3.0 * visited[:, :1], -2.0, 2.0) / 2, rtol=1e-6)


def test_the_consistency_term_draws_from_the_strikes_and_the_oracles_critical_states_alike() -> None:
    """Critical states found elsewhere (the oracle's) are kept for the whole run beside the strikes the
    envs report; without them the draws are what they were (same generator calls)."""
    from defenses.hardening import Regulariser, RegulariserConfig

    config = RegulariserConfig(batch_size=400)
    strikes, lures = _states(30).numpy(), np.ones((30, 1), np.float32)
    critical, critical_lures = _states(10).numpy() + 5.0, -np.ones((10, 1), np.float32)  # told apart by +5
    only = Regulariser(config, "ppo", None, 0.1, 5, critical=(critical, critical_lures))
    states, picked = only._consistency_batch()
    assert states is not None and picked is not None
    assert bool(torch.all(states > 4.0)) and bool(torch.all(picked == -1.0))  # no strikes yet: theirs only
    both = Regulariser(config, "ppo", None, 0.1, 5, critical=(critical, critical_lures))
    both._strikes, both._lures = strikes, lures
    states, picked = both._consistency_batch()
    assert states is not None and picked is not None
    theirs = states[:, 0] > 4.0
    assert bool(torch.all(picked[theirs] == -1.0)) and bool(torch.all(picked[~theirs] == 1.0))
    assert 0.15 < float(theirs.float().mean()) < 0.35  # 10 of 40 states
    plain, again = (Regulariser(config, "ppo", None, 0.1, 5, seed=3) for _ in range(2))
    plain._strikes, plain._lures = strikes, lures
    states, _ = plain._consistency_batch()
    idx = np.random.default_rng(3).integers(30, size=400)
    assert states is not None and torch.equal(states, torch.as_tensor(strikes[idx]))
    assert again._consistency_batch() == (None, None)  # nothing to hold yet
    with pytest.raises(ValueError, match="3 states but 2 lures"):
        Regulariser(config, "ppo", None, 0.1, 5, critical=(critical[:3], critical_lures[:2]))


def _config(**changes: Any) -> LoopConfig:
    """Two tiny rounds: a 128-step sparse attacker, 256 victim steps, 2 evaluation episodes (timed)."""
    tiny_ppo = {"n_steps": 64, "batch_size": 64}
    data: dict[str, Any] = {
        "rounds": 2, "n_envs": 1, "victim_steps": 256, "warmup_steps": 128,
        "adversary": {"attack": "sparse", "recipe": "strong", "timesteps": 128, "hyperparams": tiny_ppo},
        "finetune": {"ppo": {**tiny_ppo, "n_epochs": 1, "learning_rate": 1e-4}},
        "regulariser": {"steps": 5, "batch_size": 32},
        "evaluation": {"episodes": 2, "attacks": ["timed"]},
        **changes,
    }  # fmt: skip
    return LoopConfig.from_dict(data)


@pytest.mark.parametrize(("probability", "show"), [(1.0, True), (0.0, True), (1.0, False)])
def test_the_training_victim_sees_perturbations_exactly_at_the_strikes(
    probability: float, show: bool
) -> None:
    """What the fine-tuned victim is shown: s + δ at the timed attacker's steps only, never more than Γ;
    with ``show_attacks: false`` the clean state always, while the strikes are still recorded."""
    config = _config(adversary={"attack": "timed"}, budget=3)
    s = attacker_settings(config, "zoo:ppo", "robustdrive/LeftTurn-v2", 1)
    env = _hardening_env(s, None, probability, show)
    try:
        attacked_total = 0
        for seed in (0, 1, 2):
            shown = [env.reset(seed=seed)[0]]
            while True:
                obs, _, terminated, truncated, info = env.step(env.attacker.victim.act(shown[-1]))
                if terminated or truncated:
                    break
                shown.append(obs)
            record = info["episode_record"]
            samples = env.take_samples()
            clean = samples["visited"]
            assert len(clean) == len(shown) == len(record.trace)
            attacked = [t.attacked for t in record.trace]
            changed = [not np.array_equal(a, b) for a, b in zip(shown, clean, strict=True)]
            assert changed == (attacked if show else [False] * len(shown))
            assert sum(attacked) == len(samples["strikes"]) <= 3
            assert np.all(samples["lures"] == 1.0)  # timed lures full throttle
            attacked_total += sum(attacked)
        assert (attacked_total > 0) == (probability == 1.0)
        env.collect = False  # an evaluation through the wrapper keeps nothing
        obs = env.reset(seed=3)[0]
        env.step(env.attacker.victim.act(obs))
        assert all(len(v) == 0 for v in env.take_samples().values())
    finally:
        env.close()


def _digests(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}  # fmt: skip


@pytest.mark.slow  # real SUMO: two tiny rounds, interrupted in round 2, then resumed (~2 min)
def test_two_rounds_checkpoint_and_an_interrupted_run_resumes_in_round_two(tmp_path: Path) -> None:
    """A run of one round goes on with a second; interrupted there, the rerun resumes in round 2."""
    out = tmp_path / "run"
    config = _config()
    adversarial_train(_config(rounds=1), "zoo:ppo", out, say=lambda _: None)

    def stop_in_round_two(line: str) -> None:
        if line.startswith("round 2: hardening"):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        adversarial_train(config, "zoo:ppo", out, say=stop_in_round_two)
    assert (out / "round-01" / "metrics.json").is_file() and not (out / "round-02" / "metrics.json").exists()
    round_one = _digests(out / "round-01")
    adversary_two = (out / "round-02" / "adversary" / "adversary.zip").read_bytes()
    said: list[str] = []
    summary = adversarial_train(config, "zoo:ppo", out, say=said.append)
    assert _digests(out / "round-01") == round_one
    assert not any(line.startswith(("round 0:", "round 1:")) for line in said)  # finished rounds are skipped
    assert not any("training the sparse attacker" in line for line in said)  # round 2's attacker is reused
    assert (out / "round-02" / "adversary" / "adversary.zip").read_bytes() == adversary_two
    for k in (1, 2):
        assert (out / f"round-{k:02d}" / "victim.zip").is_file()
    assert [row["round"] for row in summary["rounds"]] == [0, 1, 2]
    assert (out / "rounds.png").is_file() and any((out / "tb").iterdir())
    # The hardened victim is a checkpoint like any other.
    assert main(["evaluate", "--victim", summary["hardened"], "--episodes", "1"]) == 0
    assert "Round 2 against round 0" in seeds_table([out])  # the seeds report reads a real run


@pytest.mark.slow  # real SUMO: the oracle searches 3 episodes, then one tiny round (~1 min)
def test_the_oracles_critical_moments_join_the_consistency_term(tmp_path: Path) -> None:
    """With ``oracle_states`` the round's victim is searched by the window oracle on episodes of its own
    range before it is fine-tuned; the broken windows' clean states and lures are what the regulariser
    holds besides the strikes."""
    from attacks.teacher import Demonstrations
    from robustdrive import seeds

    out = tmp_path / "run"
    config = _config(rounds=1, adversary={"attack": "timed"}, oracle_states=3)
    adversarial_train(config, "zoo:ppo", out, say=lambda _: None)
    oracle = json.loads((out / "round-01" / "oracle" / "oracle.json").read_text())
    first = seeds.HARDENING_ORACLE.at(1000 * 1)  # seed 0, round 1
    assert oracle["seeds"] == [first, first + 2] and oracle["episodes"] == 3
    labels = Demonstrations.join(
        [Demonstrations.load(p) for p in sorted((out / "round-01" / "oracle").glob("*.npz"))]
    )
    assert oracle["broken"] >= 1 and oracle["states"] == int((labels.switch > 0).sum()) >= oracle["broken"]
    cost = json.loads((out / "round-01" / "victim" / "harden.json").read_text())
    assert cost["critical_states"] == oracle["states"]
    metrics = json.loads((out / "round-01" / "metrics.json").read_text())
    assert metrics["cost"]["oracle"]["states"] == oracle["states"]


def _fake_run(
    folder: Path, seed: int, crashes: dict[int, dict[str, list[int]]], config: str = "x: 1"
) -> Path:
    """A finished run folder: per round, the colliding episodes (of 4) of each attack ("none": clean)."""
    import shutil

    from robustdrive.victims import checkpoint_path

    for k, attacks in crashes.items():
        here = folder / f"round-{k:02d}"
        results = {}
        for attack, crashed in attacks.items():
            records = [{"seed": i, "episode_return": 0.0, "steps": 10, "collision": i in crashed,
                        "success": i not in crashed, "mean_speed": 10.0, "collision_source": None,
                        "sumo_seed": i} for i in range(4)]  # fmt: skip
            (here / "eval" / attack).mkdir(parents=True)
            (here / "eval" / attack / "records.json").write_text(json.dumps(records))
            cr = len(crashed) / 4
            results[attack] = {"metrics": {"CR": {"value": cr}}, "episodes": 4}
        clean = len(attacks["none"]) / 4
        worst = max((a for a in attacks if a != "none"), key=lambda a: results[a]["metrics"]["CR"]["value"])
        metrics = {"round": k, "attacks": results, "worst_attack": worst,
                   "clean": {"SR": {"value": 1 - clean}, "CR": {"value": clean}, "AS": {"value": 12.0}},
                   "worst_attack_cr": results[worst]["metrics"]["CR"]}  # fmt: skip
        (here / "metrics.json").write_text(json.dumps(metrics))
    shutil.copy(checkpoint_path("zoo:ppo"), folder / "round-00" / "victim.zip")
    (folder / "config.yaml").write_text(f"seed: {seed}\n{config}\n")
    (folder / "summary.json").write_text("{}")
    return folder


def test_the_seeds_report_gives_each_rounds_median_and_range_and_each_seeds_paired_test(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a = _fake_run(tmp_path / "a", 0, {0: {"none": [], "timed": [0, 1, 2]}, 1: {"none": [3], "timed": [0]}})
    b = _fake_run(tmp_path / "b", 1, {0: {"none": [], "timed": [0, 1]}, 1: {"none": [], "timed": [0, 1]}})
    c = _fake_run(tmp_path / "c", 2, {0: {"none": [1], "timed": [0, 1]}, 1: {"none": [], "timed": []}})
    out = tmp_path / "seeds.md"
    assert main(["report", str(a), str(b), str(c), "--out", str(out)]) == 0
    table = out.read_text()
    assert table == capsys.readouterr().out.split("wrote ")[0]
    rounds, paired = table.split("against round 0")
    rows = {line.split(" | ")[0]: line for line in rounds.splitlines() if line.startswith("| ")}
    # round 1: clean SR 0.75 / 1 / 1, timed CR 0.25 / 0.5 / 0
    assert rows["| 1"] == ("| 1 | 1.00 [0.75, 1.00] | 0.00 [0.00, 0.25] | 12.0 [12.0, 12.0] "
                           "| 0.25 [0.00, 0.50] | 0.25 [0.00, 0.50] |")  # fmt: skip
    assert "over 3 training seed(s) (0, 1, 2)" in table
    seeds = {line.split(" | ")[0]: line for line in paired.splitlines() if line.startswith("| ")}
    assert seeds["| 0"] == "| 0 | 1 / 0, p = 1 | 0 / 2, p = 0.5 |"  # episode 3 crashes clean; 1, 2 held
    assert seeds["| 2"] == "| 2 | 0 / 1, p = 1 | 0 / 2, p = 0.5 |"
    # a run written before show_attacks and oracle_states existed compares with one that has their defaults
    # (and one that goes on to more rounds: the report compares the rounds all runs have)
    later = _fake_run(tmp_path / "e", 4, {0: {"none": [], "timed": []}}, config="x: 1\nshow_attacks: true\n"
                      "oracle_states: 0\nrounds: 3")  # fmt: skip
    assert "over 2 training seed(s) (0, 4)" in seeds_table([a, later])
    _fake_run(tmp_path / "d", 3, {0: {"none": [], "timed": []}}, config="x: 2")
    errors = [([a, tmp_path / "d"], "differ in more than the seed"), ([a, a], "repeat a training seed"),
              ([a, tmp_path], "is neither an adversarial-training run folder")]  # fmt: skip
    for runs, message in errors:
        assert main(["report", *map(str, runs)]) == 2
        assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--victim", "zoo:nope"], "zoo"),
        (["--victim", "zoo:ppo", "--rounds", "0"], "rounds must be >= 1"),
        (["--victim", "zoo:ppo", "--config", "no-such-config"], "no adversarial-training config"),
    ],
)
def test_cli_bad_inputs_are_one_line_errors(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["adversarial-train", *argv, "--out", str(tmp_path / "run")]) == 2
    assert not (tmp_path / "run").exists()  # nothing is written before the inputs are checked
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("robustdrive: error:") and message in err[0]


def test_a_run_is_not_cut_to_fewer_rounds_than_it_has_finished(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """(Going on with more rounds is the slow resume test's first step.)"""
    run = _fake_run(tmp_path / "run", 0, {k: {"none": [], "timed": []} for k in (0, 1, 2)})
    before = (run / "config.yaml").read_text()
    assert main(["adversarial-train", "--victim", "zoo:ppo", "--rounds", "1", "--out", str(run)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has 2 finished rounds; pass --rounds 2 or more" in err[0]
    assert (run / "config.yaml").read_text() == before  # the run is left as it was


def test_an_oracle_as_the_loops_attacker_is_refused_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "oracle.yaml"
    config.write_text("adversary: {attack: hindsight}\n")  # it replays episodes: not causal
    out = tmp_path / "run"
    assert main(["adversarial-train", "--victim", "zoo:ppo", "--config", str(config), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "must decide causally" in err[0] and not out.exists()


def test_adversary_steps_override_only_that_key_of_the_attacker() -> None:
    from defenses.adversarial import load_loop_config

    ours = load_loop_config()
    changed = load_loop_config(adversary={"timesteps": 512})
    assert changed.adversary == {**ours.adversary, "timesteps": 512}


def test_an_epsilon_curriculum_trains_each_round_at_its_epsilon_and_evaluates_at_the_target() -> None:
    from defenses.adversarial import _settings, attacker_settings, load_loop_config

    config = load_loop_config("timed", train_epsilon=[0.02, 0.05, 0.1], epsilon=0.1)
    env = "robustdrive/LeftTurn-v2"
    trained = [attacker_settings(config, "zoo:ppo", env, k).epsilon for k in (1, 2, 3, 4)]
    assert trained == [0.02, 0.05, 0.1, 0.1]  # the last one repeats
    assert _settings(config, "zoo:ppo", env, {"attack": "timed"}).epsilon == 0.1
    plain = load_loop_config("timed", epsilon=0.05)
    assert attacker_settings(plain, "zoo:ppo", env, 2).epsilon == 0.05
    with pytest.raises(ValueError, match="train_epsilon must be > 0"):
        load_loop_config(train_epsilon=[0.02, 0.0])


def test_a_config_with_an_unknown_key_is_a_one_line_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("rounds: 2\nregulariser: {consistency: 1.0}\n")
    assert main(["adversarial-train", "--victim", "zoo:ppo", "--config", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown regulariser keys ['consistency']" in err[0]


def test_a_setting_the_algorithm_does_not_take_is_a_one_line_error_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """SB3 would raise a TypeError only once the fine-tuning starts, after round 0's evaluation."""
    from robustdrive.victims.training import load_victim_config

    path = tmp_path / "td3-entropy.yaml"
    path.write_text("base: default\nfinetune: {td3: {ent_coef: 0.01}}\n")
    assert main(["adversarial-train", "--victim", "zoo:td3", "--config", str(path), "--out",
                 str(tmp_path / "run")]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "finetune.td3: TD3 takes no ['ent_coef']" in err[0]
    assert not (tmp_path / "run").exists()
    with pytest.raises(ValueError, match=r"hyperparams: PPO takes no \['buffer_size'\]"):
        load_victim_config("ppo", hyperparams={"buffer_size": 10})
    # The loop adds TD3's behaviour term itself; PPO has none.
    from defenses.adversarial import load_loop_config

    path.write_text("base: default\nfinetune: {td3: {bc_weight: 2.0}}\n")
    assert load_loop_config(path).finetune["td3"]["bc_weight"] == 2.0
    path.write_text("base: default\nfinetune: {ppo: {bc_weight: 2.0}}\n")
    with pytest.raises(ValueError, match=r"finetune.ppo: PPO takes no \['bc_weight'\]"):
        load_loop_config(path)


@pytest.mark.parametrize("episodes", [-1, 1001])
def test_oracle_states_outside_its_seed_block_is_refused(episodes: int) -> None:
    """Round k's oracle episodes are a block of 1000 seeds of their own: more would reach the next's."""
    with pytest.raises(ValueError, match=r"oracle_states must be in 0..1000"):
        LoopConfig(oracle_states=episodes)


def test_every_packaged_config_loads_with_settings_its_algorithms_take() -> None:
    from robustdrive.configs import packaged

    from defenses.adversarial import load_loop_config

    for name in packaged("adversarial"):
        assert set(load_loop_config(name).finetune) == {"ppo", "sac", "td3", "fni"}, name


def test_baseline_configs_change_only_what_they_name() -> None:
    from defenses.adversarial import load_loop_config

    ours = load_loop_config()
    consistency_only = load_loop_config("consistency-only")
    assert consistency_only.adversary["attack"] == "none"
    assert consistency_only.regulariser == {**ours.regulariser, "consistency_on": "all"}
    assert consistency_only.finetune == ours.finetune and consistency_only.evaluation == ours.evaluation
    assert load_loop_config("clean-finetune").regulariser["consistency_weight"] == 0.0
    assert load_loop_config("noise", rounds=1).rounds == 1
    hardened = load_loop_config("zoo-hardened")  # the zoo's *-hardened victims: the rule at eps 0.02
    assert (hardened.adversary["attack"], hardened.epsilon, hardened.rounds) == ("timed", 0.02, 1)
    # ... at the regulariser's cadence the shipped ones were built at, before the default's
    assert hardened.regulariser == {**ours.regulariser, "every": 512}
    assert hardened.finetune == {**ours.finetune, "fni": {**ours.finetune["fni"], "train_freq": 1}}
    assert hardened.evaluation == ours.evaluation
    assert ours.regulariser["every"] == 2048 and ours.finetune["fni"]["train_freq"] == 2


def test_an_unknown_config_lists_every_packaged_one() -> None:
    from robustdrive.configs import packaged

    from defenses.adversarial import load_loop_config

    names = packaged("adversarial")
    assert {"default", "timed", "clean-finetune", "zoo-hardened"} <= set(names)
    with pytest.raises(FileNotFoundError) as err:
        load_loop_config("no-such-config")
    assert all(name in str(err.value) for name in names)


@pytest.mark.slow  # real SUMO: one tiny round per off-policy victim kind (~15 s each)
@pytest.mark.parametrize("victim", ["zoo:sac", "zoo:td3", "zoo:fni"])
def test_off_policy_victims_harden_through_the_same_loop(victim: str, tmp_path: Path) -> None:
    off_policy = {"learning_starts": 64, "batch_size": 32}
    config = _config(
        rounds=1, adversary={"attack": "timed"}, victim_steps=192, warmup_steps=96,
        finetune={"sac": {**off_policy, "bc_weight": 1.0}, "td3": {**off_policy, "bc_weight": 1.0},
                  "fni": {**off_policy, "model_train_freq": 96, "model_gradient_steps": 10,
                          "bc_weight": 1.0}},
        regulariser={"steps": 5, "batch_size": 32, "every": 64},
    )  # fmt: skip
    summary = adversarial_train(config, victim, tmp_path / "run", say=lambda _: None)
    cost = json.loads((tmp_path / "run" / "round-01" / "victim" / "harden.json").read_text())
    assert cost["algo"] == victim.split(":")[1] and cost["regulariser"]["anchor"] > 0.0
    # The behaviour term learns from π₀ on every clean state the fine-tuning drove through (192 steps);
    # SAC's and TD3's is the regulariser's (FNI logs its own).
    assert cost["behaviour_demonstrations"] >= 192
    assert ("behaviour" in cost["regulariser"]) == (victim != "zoo:fni")
    from robustdrive.victims import load_victim

    hardened, before = load_victim(summary["hardened"]), load_victim(victim)
    obs = np.zeros(hardened.observation_space.shape, dtype=np.float32)
    assert hardened.act(obs).shape == before.act(obs).shape
    from robustdrive.victims.imitation import actor_parameters

    pairs = zip(actor_parameters(hardened.policy), actor_parameters(before.policy), strict=True)
    assert any(not torch.equal(a, b) for a, b in pairs)  # the actor was fine-tuned


@pytest.mark.slow  # real SUMO: one tiny round, then the zoo's copy of its victim (~15 s)
def test_zoo_build_ships_the_last_rounds_victim_with_its_clean_evaluation(tmp_path: Path) -> None:
    import yaml

    from robustdrive.zoo.builder import _build_hardened

    data = _asdict(_config(adversary={"attack": "timed"}, rounds=1))
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(data))
    entry = {"algo": "ppo", "harden": "ppo", "config": str(config), "seed": 0, "description": "test"}
    dest = tmp_path / "zoo"
    dest.mkdir()
    _build_hardened("ppo-hardened", entry, tmp_path / "runs", dest)
    meta = json.loads((dest / "ppo-hardened.json").read_text())
    run = tmp_path / "runs" / "ppo-hardened"
    clean = json.loads((run / "round-01" / "eval" / "none" / "metrics.json").read_text())
    assert meta["clean"]["metrics"] == clean["metrics"] and meta["config"]["hardened_from"] == "zoo:ppo"
    assert [row["round"] for row in meta["hardening"]["rounds"]] == [0, 1]
    from robustdrive.victims import load_victim

    shipped, last = load_victim(dest / "ppo-hardened.zip"), load_victim(run / "round-01" / "victim.zip")
    shape = (64, *shipped.observation_space.shape)
    obs = np.random.default_rng(0).uniform(0, 1, size=shape).astype(np.float32)
    assert np.array_equal(shipped.act(obs), last.act(obs))


def _asdict(config: LoopConfig) -> dict[str, Any]:
    import dataclasses

    return dataclasses.asdict(config)
