"""Runtime defenses: the repair QP, detect-and-fallback, smoothing, the chain and its place in the
attacked step, the settings and the benchmark plan, and one-line errors for bad defense configs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import robustdrive  # noqa: F401  (registers the env ids)
from defenses.detectors import EnvFacts, Physics, Stream
from defenses.runtime import Fallback, Repair, Smooth
from robustdrive import defense
from robustdrive.attack_settings import AttackSettings
from robustdrive.cli import main
from robustdrive.envs.observation import EXTENDED, SECTORS, SENSOR_RANGE, TTA_RANGE


@pytest.fixture
def v2() -> Any:
    """LeftTurn-v2, built but never reset (no SUMO runs)."""
    env = gym.make("robustdrive/LeftTurn-v2", scenario="default")
    yield env
    env.close()


def _obs(speed: float, arc: float, cars: dict[int, tuple[float, float]], heading: float = 0.9) -> np.ndarray:
    """An extended2 observation: ego speed (m/s) and distance to the conflict area (m), every sector empty,
    ``cars``: slot -> (distance to the crossing point m, speed m/s); other slots empty."""
    o = np.ones(39, dtype=np.float32)
    o[0], o[1] = speed / 15.0, heading
    for k in range(len(SECTORS)):
        o[2 + 4 * k : 6 + 4 * k] = (1.0, 0.0, 0.0, 0.0)
    o[EXTENDED] = arc / SENSOR_RANGE
    for slot, (d, v) in cars.items():
        o[EXTENDED + 1 + 2 * slot] = d / SENSOR_RANGE
        o[EXTENDED + 2 + 2 * slot] = d / v / TTA_RANGE
    return o


def test_repair_leaves_a_consistent_observation_unchanged_and_repairs_an_inconsistent_one(v2: Any) -> None:
    rep = Repair(v2)
    first = _obs(7.5, 100.0, {0: (60.0, 10.0)})
    assert np.array_equal(rep.transform(first), first)
    rep.commit(first, np.zeros(1, dtype=np.float32))  # hold the speed: 7.5 m/s, 7.5 m driven
    follows = _obs(7.5, 92.5, {0: (50.0, 10.0)})  # the car drove 10 m at 10 m/s
    assert np.array_equal(rep.transform(follows), follows)

    attacked = follows.copy()
    attacked[0] += 0.08  # the ego's own speed, which the command fixes
    attacked[EXTENDED + 1] += 0.1  # the car shown 20 m farther away than it can be
    attacked[EXTENDED + 2] += 0.1
    repaired = rep.transform(attacked)
    _, bounds = rep.constrain(attacked)
    assert rep.qp.satisfied(repaired.astype(np.float64), bounds, tol=1e-4)
    assert abs(repaired[0] - follows[0]) < 0.01
    # Within what braking (½·decel·Δt²) and the slack allow of where the car must be.
    assert abs(repaired[EXTENDED + 1] - follows[EXTENDED + 1]) * SENSOR_RANGE <= 1.0 + 0.5 * rep.decel + 0.02
    # The closest consistent point: nearer to what was received than the true observation is.
    assert np.linalg.norm(repaired - attacked) <= np.linalg.norm(follows - attacked) + 1e-6


def test_repair_lets_a_car_cross_and_a_new_one_appear(v2: Any) -> None:
    rep = Repair(v2)
    first = _obs(0.0, 10.0, {0: (3.0, 10.0), 1: (80.0, 10.0)})
    rep.commit(first, np.full(1, -1.0, dtype=np.float32))  # standing
    crossed = _obs(0.0, 10.0, {0: (70.0, 10.0), 1: (150.0, 12.0)})  # car 0 crossed, a new car behind
    assert np.array_equal(rep.transform(crossed), crossed)
    rep.reset()
    rep.commit(_obs(0.0, 10.0, {0: (60.0, 10.0)}), np.full(1, -1.0, dtype=np.float32))
    vanished = _obs(0.0, 10.0, {})  # a car 60 m away cannot have crossed within a second
    kept = rep.transform(vanished)[EXTENDED + 1] * SENSOR_RANGE
    assert kept == pytest.approx(51.3, abs=1.4)  # kept where it drove: 50 m, within the band


def _physics_file(tmp_path: Path, env: Any) -> Path:
    det = Physics(EnvFacts.of(env))
    det.thresholds = {"step@0.01": 0.0, "step@0.05": 0.0}
    path = tmp_path / "physics.npz"
    det.save(path)
    return path


class _Constant:
    """A victim that always accelerates half way."""

    observation_space = gym.spaces.Box(-1, 1, (39,))
    action_space = gym.spaces.Box(-1, 1, (1,))

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.full(1, 0.5, dtype=np.float32)


def test_fallback_intervenes_exactly_on_alarm_steps(v2: Any, tmp_path: Path) -> None:
    fallback = Fallback(v2, file=str(_physics_file(tmp_path, v2)))
    system = defense.DefendedPolicy(_Constant(), [fallback])
    system.reset()
    physics = fallback.detector
    stream = [_obs(0.0, 100.0, {}), _obs(3.8, 98.1, {}), _obs(12.0, 94.0, {}), _obs(11.4, 88.0, {})]
    # Step 2 claims 12 m/s where 0.5·7.6 m/s² from 3.8 m/s gives 7.6: the only physical violation.
    acted, alarms = [], []
    for obs in stream:
        verdict = system.decide(obs)
        again = system.decide(obs)  # deciding changes nothing
        assert np.array_equal(again.action, verdict.action) and again.intervened == verdict.intervened
        acted.append(float(verdict.action[0]))
        alarms.append(verdict.intervened)
        system.commit(verdict, verdict.action)
    assert alarms == [False, False, True, True]  # step 3 is scored from step 2's impossible speed
    assert acted == [0.5, 0.5, -1.0, -1.0]
    # The alarms are the detector's own: the same stream scored offline exceeds the threshold there.
    recorded = Stream(np.stack(stream).astype(np.float64), np.full((4, 1), 0.5), np.zeros(4, bool))
    offline = physics.score(recorded)
    assert list(offline > fallback.threshold)[:3] == [False, False, True]


def test_the_stealth_generator_can_be_told_to_evade_the_fallbacks_own_detector(tmp_path: Path) -> None:
    own = str(tmp_path / "maha.npz")
    chain = ("repair", f"fallback:detector=mahalanobis,file={own}")
    s = defense.prepared(AttackSettings(defenses=chain, detector=defense.OWN_DETECTOR), tmp_path)
    assert s.detector == own and s.defenses[0] == "repair" and f"file={own}" in s.defenses[1]
    given = AttackSettings(defenses=chain, detector="/elsewhere.npz")
    assert defense.prepared(given, tmp_path).detector == "/elsewhere.npz"  # a file named by the user stays
    with pytest.raises(ValueError, match="needs a fallback among the defenses"):
        defense.prepared(AttackSettings(defenses=("repair",), detector=defense.OWN_DETECTOR), tmp_path)
    with pytest.raises(ValueError, match="add one"):
        defense.prepared(AttackSettings(detector=defense.OWN_DETECTOR), tmp_path)


def test_smooth_averages_the_window_and_a_chain_reports_interventions(v2: Any) -> None:
    smooth = Smooth(v2, k=2)
    system = defense.DefendedPolicy(_Constant(), [smooth])
    system.reset()
    a, b = _obs(3.0, 100.0, {}), _obs(6.0, 97.0, {})
    first = system.decide(a)
    assert not first.intervened
    system.commit(first, first.action)
    second = system.decide(b)
    assert second.intervened and np.allclose(smooth.transform(b), (a + b) / 2)


def test_the_attacked_step_runs_the_defended_system(v2: Any) -> None:
    from attacks.attacker import Attacker, AttackerConfig

    class _Recorder(_Constant):
        def __init__(self) -> None:
            self.seen: list[np.ndarray] = []

        def act(self, obs: np.ndarray) -> np.ndarray:
            self.seen.append(np.asarray(obs).copy())
            return super().act(obs)

    victim = _Recorder()
    smooth = Smooth(v2, k=2)
    base = v2.unwrapped
    system = defense.DefendedPolicy(victim, [smooth])
    push = lambda v, s, lure, lo, hi: np.full_like(s, 0.05)  # noqa: E731
    spaces = base.observation_space, base.action_space
    attacker = Attacker(victim, push, AttackerConfig(budget=1), *spaces, system)
    a, b = _obs(3.0, 100.0, {}), _obs(6.0, 97.0, {})
    attacker.start(a, seed=0)
    attacker.perturb(False, np.ones(1, dtype=np.float32))
    attacker.execute()
    attacker.observe(b, 0.0, {"speed": 6.0})
    seen = attacker.perturb(True, np.ones(1, dtype=np.float32))
    victim.seen.clear()
    attacker.execute()
    assert np.allclose(victim.seen[-1], (a + seen) / 2)  # the victim acted on the smoothed, attacked obs
    assert attacker.trace[-1].intervened and attacker.trace[-1].attacked


def test_an_attacker_through_the_defense_queries_it_and_takes_its_gradient_straight_through(v2: Any) -> None:
    import torch

    from attacks.attacker import Attacker, AttackerConfig, DefendedView
    from robustdrive.victims import load_victim

    victim = load_victim("zoo:ppo")
    system = defense.DefendedPolicy(victim, [Smooth(v2, k=2)])
    system.reset()
    first, x = _obs(3.0, 100.0, {0: (60.0, 10.0)}), _obs(6.0, 97.0, {0: (52.0, 10.0)})
    system.commit(system.decide(first), np.zeros(1, dtype=np.float32))
    view = DefendedView(system)
    np.testing.assert_array_equal(view.act(x), system.decide(x).action)
    np.testing.assert_array_equal(view.act(np.stack([x, first]))[1], system.decide(first).action)
    assert np.allclose(system.seen(x), (first + x) / 2)
    ours = torch.tensor(x[None], requires_grad=True)
    view.action_tensor(ours).sum().backward()
    theirs = torch.tensor(system.seen(x)[None], requires_grad=True)
    victim.action_tensor(theirs).sum().backward()
    assert ours.grad is not None and theirs.grad is not None
    torch.testing.assert_close(ours.grad, theirs.grad)  # the defense's own Jacobian (½ here) is skipped

    got: list[Any] = []
    spy = lambda v, s, lure, lo, hi: got.append(v) or np.zeros_like(s)  # noqa: E731
    spaces = v2.unwrapped.observation_space, v2.unwrapped.action_space
    for through, kind in ((False, type(victim)), (True, DefendedView)):
        attacker = Attacker(victim, spy, AttackerConfig(budget=1, through_defense=through), *spaces, system)
        attacker.start(first, seed=0)
        attacker.perturb(True, np.ones(1, dtype=np.float32))
        assert type(got[-1]) is kind


def test_spec_parsing_labels_and_settings_round_trip() -> None:
    from robustdrive.attack_settings import AttackSettings

    spec = defense.DefenseSpec.parse("fallback:detector=dynamics,action=predict,fpr=0.05")
    assert spec.options == {"detector": "dynamics", "action": "predict", "fpr": 0.05}
    assert defense.DefenseSpec.parse(str(spec)) == spec
    assert defense.label(["repair", "fallback:detector=physics,file=/x.npz"]) == "repair+fallback-physics"
    s = AttackSettings.from_dict({"attack": "timed", "defenses": ["repair"]})
    assert s.defenses == ("repair",) and AttackSettings.from_dict(s.to_dict()) == s
    assert "defenses" not in AttackSettings().to_dict()  # older runs keep their cache keys


def test_a_defended_cell_trains_its_own_adversary() -> None:
    from robustdrive.experiments.grid import Experiment, expand

    exp = Experiment.from_dict({
        "name": "t", "base": {"victim": "zoo:ppo", "attack": "sparse"},
        "axes": {"defense": [{"name": "none", "defenses": []}, {"name": "repair", "defenses": ["repair"]}]},
    })  # fmt: skip
    cells = expand(exp)
    assert len({c.key for c in cells}) == 2 and len({c.train_key for c in cells}) == 2


def test_the_adversary_env_of_a_defended_attack_holds_the_defense() -> None:
    from attacks.build import make_adversary_env, make_attack
    from robustdrive.attack_settings import AttackSettings

    s = AttackSettings(attack="timed", victim="zoo:ppo", env="robustdrive/LeftTurn-v2", pg="pgd",
                       defenses=("repair", "smooth:k=2"))  # fmt: skip
    attack = make_attack("timed")
    env = make_adversary_env(s, attack, attack.eval_config(s))
    try:
        assert env.attacker.defended is not None
        assert [type(d) for d in env.attacker.defended.defenses] == [Repair, Smooth]
    finally:
        env.close()


@pytest.mark.parametrize(
    ("flag", "message"),
    [
        ("shield", "unknown defense 'shield'"),
        ("smooth:window=3", "has no option(s) ['window']"),
        ("smooth:k=0", "k must be an integer >= 1"),
        ("fallback:action=fly", "action must be one of"),
        ("fallback:detector=oracle", "unknown detector 'oracle'"),
        ("repair:leave", "options are KEY=VALUE pairs"),
    ],
)
def test_bad_defense_configs_are_one_line_errors(
    flag: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["attack", "--victim", "zoo:ppo", "--attack", "timed", "--episodes", "1", "--defense", flag,
            "--out", str(tmp_path / "run"), "--detect-root", str(tmp_path / "det"), "--compare"]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "run").exists() and not (tmp_path / "det").exists()


@pytest.mark.slow
def test_defended_systems_run_through_attack_detect_evaluate_and_a_benchmark(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    det = tmp_path / "det"
    common = ["--victim", "zoo:ppo", "--episodes", "2", "--pg", "pgd", "--workers", "1"]
    fallback = "fallback:detector=physics,action=brake"
    chain = ["--defense", "repair", "--defense", fallback, "--detect-root", str(det)]
    assert main(["attack", *common, "--attack", "timed", *chain, "--out", str(tmp_path / "att"),
                 "--compare", "none"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "intervention_steps" in out
    summary = json.loads((tmp_path / "att" / "metrics.json").read_text())
    assert summary["defenses"][0] == "repair" and "file=" in summary["defenses"][1]
    assert (det / "ppo" / "detectors" / "physics.npz").is_file()
    fit = ["--fit-episodes", "4", "--calibration-episodes", "2", "--out", str(det / "d")]
    assert main(["detect", *common, "--attack", "timed", "--defense", "smooth", "--detector", "physics",
                 *fit]) == 0  # fmt: skip
    assert "physics" in capsys.readouterr().out
    assert main(["evaluate", "--victim", "zoo:ppo", "--episodes", "2", "--defense", "repair"]) == 0
    assert "behind repair" in capsys.readouterr().out

    exp = tmp_path / "exp.yaml"
    exp.write_text(
        "name: two\nbase: {victim: 'zoo:ppo', episodes: 2, pg: pgd, timesteps: 64,"
        " hyperparams: {n_steps: 32}}\n"
        "axes:\n  defense:\n    - {name: Fallback, defenses: ['" + fallback + "']}\n"
        "  method:\n    - {name: No Attack, attack: none}\n    - {name: Ours, attack: sparse}\n"
        "report: {rows: [defense], columns: [method], metrics: [SR, CR, intervention_steps], "
        "figures: [frontier]}\n"
    )
    bench = tmp_path / "bench"
    assert main(["benchmark", str(exp), "--out", str(bench), "--workers", "1"]) == 0
    grid = json.loads((bench / "grid.json").read_text())
    trained = [c for c in grid["cells"] if c["settings"]["attack"] == "sparse"]
    config = (bench / "adversaries" / trained[0]["train_key"] / "config.yaml").read_text()
    assert "fallback" in config  # the adversary trained against the defended system
    assert (bench / "frontier.png").is_file() or any(bench.glob("**/frontier.png"))
