"""robustdrive detect end to end in real SUMO: observations in the trace, the table, JSON, resuming."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from attacks.build import make_adversary_env, make_attack
from attacks.policies import RandomLure, run_attacked_episode
from robustdrive.attack_settings import AttackSettings
from robustdrive.cli import main


def test_the_trace_holds_what_the_victim_saw_and_what_it_commanded() -> None:
    for attack, force in (("random", False), ("random", True)):
        s = AttackSettings(attack=attack, victim="zoo:ppo-paper", env="robustdrive/LeftTurn-v0", force=force)
        env = make_adversary_env(s, attack=make_attack(attack), config=make_attack(attack).eval_config(s))
        try:
            record = run_attacked_episode(env, policy=RandomLure(np.array([-1.0]), np.array([1.0])), seed=4)
            for t in record.trace[:5]:
                seen = np.asarray(t.observation, dtype=np.float32)
                assert t.attacked and t.forced == force
                if force:  # the observation is clean; the car did not do what the victim commanded
                    assert t.linf == 0.0 and t.commanded_action == t.clean_action != t.executed_action
                else:  # the victim acted on s + δ and the car did what it commanded
                    assert 0 < t.linf <= 0.1 + 1e-6 and t.commanded_action == t.executed_action
                    assert np.allclose(env.victim.act(seen), t.executed_action)
        finally:
            env.close()


def test_detect_prints_the_table_writes_json_and_a_rerun_resumes(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    argv = ["detect", "--victim", "zoo:ppo-paper", "--attack", "random", "--episodes", "4",
            "--fit-episodes", "8", "--calibration-episodes", "6", "--out", str(tmp_path / "det"),
            "--detector", "physics", "mahalanobis", "--json", str(tmp_path / "r.json")]  # fmt: skip
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "random (fgsm" in out and "mahalanobis" in out and "physics" in out
    result = json.loads((tmp_path / "r.json").read_text())
    assert result["episodes"] == 4 and set(result["detectors"]) == {"mahalanobis", "physics"}
    phys = result["detectors"]["physics"]["metrics"]
    # RA's FGSM moves every feature by ε, empty sectors included: the physics checks catch it every time
    assert phys["episode_detection"]["value"] == 1.0 and phys["episode_detection"]["n"] == 4
    assert result["stealth"]["attacked_fraction"]["value"] == 1.0
    assert abs(result["stealth"]["linf_mean"]["value"] - 0.1) < 1e-6
    root = tmp_path / "det" / "ppo-paper"
    stamps = {p: p.stat().st_mtime_ns for p in root.rglob("*.npz")} | {
        p: p.stat().st_mtime_ns for p in root.rglob("records/*.json")
    }
    assert main(argv) == 0  # everything reused: detectors and every finished chunk
    assert json.loads((tmp_path / "r.json").read_text()) == result
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items())
    assert main([*argv[:-2], "--detector", "nonsense"]) == 2  # a one-line error, not a traceback
