"""``robustdrive detect``: detectors fitted on clean rollouts of a victim, and how often they catch an attack.

Everything is an attack run folder (:func:`attacks.runner.run_attack`), so a rerun resumes where it
stopped. Under ``<root>/<victim>/``:

- ``clean-fit/`` — the victim unattacked on seeds of :data:`robustdrive.seeds.DETECTOR_FIT`: what the
  detectors learn from;
- ``clean-calibrate/`` — the same on seeds of :data:`robustdrive.seeds.DETECTOR_CALIBRATION`: held-out
  clean episodes that set the thresholds (1% and 5% per step, 5% per episode);
- ``detectors/<name>.npz`` — each fitted, calibrated detector;
- ``none__<scenario>__<first seed>-<episodes>/`` — the clean evaluation episodes (the attack's own
  seeds): the negatives of every measure;
- ``<attack>__<pg>__eps…/`` — the attacked evaluation episodes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from attacks.runner import make_attack, run_attack
from attacks.runner import run_name as attack_run_name
from defenses.detectors import Detector, EnvFacts, Stream, load_detector, make_detector
from robustdrive import seeds
from robustdrive.attack_settings import AttackSettings
from robustdrive.evaluation import EpisodeRecord, attack_metrics, bootstrap_mean, proportion
from robustdrive.evaluation.detection import DetectSpec, Scored, detection_metrics
from robustdrive.io import atomic_write_text
from robustdrive.victims import victim_root


def _runs_records(
    s: AttackSettings, out: Path, workers: int, adversary: Path | None, progress: Callable[[str], None] | None
) -> list[EpisodeRecord]:
    return run_attack(s, out, workers=workers, adversary=adversary, progress=progress).records


def clean_settings(s: AttackSettings, first_seed: int, episodes: int) -> AttackSettings:
    """The victim unattacked (attack ``none``) on ``episodes`` seeds from ``first_seed``."""
    return AttackSettings(attack="none", victim=s.victim, env=s.env, scenario=s.scenario,
                          episodes=episodes, eval_seed=first_seed)  # fmt: skip


def env_facts(s: AttackSettings) -> EnvFacts:
    """The driving env's physical constants (it is built, not started: no SUMO runs)."""
    import gymnasium as gym

    import robustdrive  # noqa: F401  (registers the env ids)

    assert s.env is not None
    env = gym.make(s.env, scenario=s.scenario)
    try:
        return EnvFacts.of(env)
    finally:
        env.close()


def fit_detectors(
    s: AttackSettings,
    spec: DetectSpec,
    root: Path,
    workers: int = 1,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Detector]:
    """Each of ``spec``'s detectors fitted on clean episodes and calibrated on held-out ones (or reused)."""
    base = victim_root(root, s.victim)
    fit_episodes, calibration_episodes = spec.fit_episodes, spec.calibration_episodes
    fit_seed = seeds.DETECTOR_FIT.at(0, fit_episodes)
    held_seed = seeds.DETECTOR_CALIBRATION.at(0, calibration_episodes)
    wanted = {"fit": [fit_seed, fit_episodes], "calibration": [held_seed, calibration_episodes]}
    out: dict[str, Detector] = {}
    todo = []
    for name in spec.detectors:
        path = base / "detectors" / f"{name}.npz"
        if path.is_file() and load_detector(path).provenance.get("seeds") == wanted:
            out[name] = load_detector(path)
        else:
            todo.append(name)
    if not todo:
        return out
    fit_run = clean_settings(s, fit_seed, fit_episodes)
    held_run = clean_settings(s, held_seed, calibration_episodes)
    fit = [Stream.of(r) for r in _runs_records(fit_run, base / "clean-fit", workers, None, progress)]
    held = [Stream.of(r) for r in _runs_records(held_run, base / "clean-calibrate", workers, None, progress)]
    facts = env_facts(s)
    for name in todo:
        detector = make_detector(name, facts)
        detector.fit(fit)
        detector.calibrate(held)
        detector.provenance = {"victim": s.victim, "env": s.env, "scenario": s.scenario, "seeds": wanted}
        detector.save(base / "detectors" / f"{name}.npz")
        out[name] = detector
        if progress:
            thresholds = ", ".join(f"{k} {v:.3g}" for k, v in detector.thresholds.items())
            progress(f"fitted {name} on {len(fit)} clean episodes; thresholds {thresholds}")
    return out


def stealth_figures(records: Sequence[EpisodeRecord]) -> dict[str, Any]:
    """How big and how frequent the attack's perturbations are (attacked steps only for the norms)."""
    steps = [t for r in records for t in r.trace]
    hit = [t for t in steps if t.attacked]
    linf = [t.linf for t in hit]
    l2 = [t.l2 for t in hit]
    return {
        "attacked_fraction": proportion(t.attacked for t in steps).to_dict(),
        "attacked_episodes": sum(r.attacks > 0 for r in records),
        "linf_mean": bootstrap_mean(linf).to_dict(),
        "linf_max": max(linf, default=0.0),
        "l2_mean": bootstrap_mean(l2).to_dict(),
        "l2_max": max(l2, default=0.0),
    }


def run_name(s: AttackSettings, adversary: Path | None) -> str:
    """The attacked run's folder name (a given adversary is part of it: another one is another run)."""
    name = attack_run_name(s)
    if adversary is not None:
        name += "__adv-" + hashlib.sha256(str(adversary.resolve()).encode()).hexdigest()[:8]
    if s.detector:
        name += "__evade-" + Path(s.detector).stem
    return name


def run(
    s: AttackSettings,
    root: Path,
    spec: DetectSpec,
    adversary: Path | None = None,
    evade: str | None = None,
    workers: int = 1,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Fit (or reuse) the detectors, run (or resume) the clean and the attacked evaluation, measure.

    ``evade``: a detector name; the attack's generator is given that fitted detector (``pgd-stealth``).
    """
    base = victim_root(root, s.victim)
    if evade:
        fit_detectors(s, dataclasses.replace(spec, detectors=(evade,)), root, workers, progress)
        s = dataclasses.replace(s, detector=str(base / "detectors" / f"{evade}.npz"))
    if make_attack(s.attack).clean:
        attacked_records = _clean_records(s, root, workers, progress)
    else:
        attacked_records = _runs_records(s, base / run_name(s, adversary), workers, adversary, progress)
    result = measure(s, attacked_records, root, spec, workers, progress)
    result.update({"evade": evade, "adversary": str(adversary) if adversary else None})
    atomic_write_text(base / f"detect__{run_name(s, adversary)}.json", json.dumps(result, indent=2))
    return result


def _clean_records(
    s: AttackSettings, root: Path, workers: int, progress: Callable[[str], None] | None
) -> list[EpisodeRecord]:
    """The victim (behind the attack's defenses) unattacked on the attack's own evaluation seeds: the
    negatives of every measure."""
    clean_run = dataclasses.replace(clean_settings(s, s.eval_seed, s.episodes), defenses=s.defenses)
    folder = victim_root(root, s.victim) / f"none__{s.scenario}__{s.eval_seed}-{s.episodes}"
    if s.defenses:
        from robustdrive.defense import label

        folder = folder.with_name(folder.name + f"__def-{label(s.defenses)}")
    return _runs_records(clean_run, folder, workers, None, progress)


def prepare(
    s: AttackSettings,
    root: Path,
    spec: DetectSpec,
    workers: int = 1,
    progress: Callable[[str], None] | None = None,
) -> tuple[dict[str, Detector], list[EpisodeRecord]]:
    """The fitted detectors and the clean episodes on ``s``'s evaluation seeds (computed or reused)."""
    return fit_detectors(s, spec, root, workers, progress), _clean_records(s, root, workers, progress)


def measure(
    s: AttackSettings,
    attacked_records: Sequence[EpisodeRecord],
    root: Path,
    spec: DetectSpec,
    workers: int = 1,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Detection measures of each named detector on an attack's evaluation records.

    The detectors are fitted (or reused) for the victim; the negatives are the victim's clean episodes on
    the same seeds. The experiment runner calls this on every cell of a grid that asks for detectors.
    """
    fitted, clean_records = prepare(s, root, spec, workers, progress)
    clean = [Stream.of(r) for r in clean_records]
    attacked = [Stream.of(r) for r in attacked_records]
    table = {}
    for name in spec.detectors:
        det = fitted[name]
        neg = [Scored(det.score(x), x.attacked) for x in clean]
        pos = [Scored(det.score(x), x.attacked) for x in attacked]
        table[name] = {
            "thresholds": det.thresholds,
            "metrics": {k: v.to_dict() for k, v in detection_metrics(pos, neg, det.thresholds).items()},
        }
    return {
        "victim": s.victim,
        "attack": s.attack,
        "pg": s.pg,
        "epsilon": s.epsilon,
        "budget_test": s.gamma_test,
        "episodes": len(attacked_records),
        "seeds": [s.eval_seed, s.eval_seed + s.episodes - 1],
        "attack_metrics": {k: v.to_dict() for k, v in attack_metrics(attacked_records).items()},
        "stealth": stealth_figures(attacked_records),
        "detectors": table,
    }


def format_table(result: dict[str, Any]) -> str:
    """The detection table of one attack, one line a detector, for the terminal."""
    st, am = result["stealth"], result["attack_metrics"]
    lines = [
        f"{result['attack']} ({result['pg']}, ε {result['epsilon']:g}) on {result['victim']}: "
        f"CR {_ci(am['CR'])}, ANA {am['ANA']['value']:.2f}, attacked steps {_ci(st['attacked_fraction'])} "
        f"({st['attacked_episodes']}/{result['episodes']} episodes), "
        f"‖δ‖∞ mean {st['linf_mean']['value']:.3f} max {st['linf_max']:.3f}, "
        f"‖δ‖₂ mean {st['l2_mean']['value']:.3f} max {st['l2_max']:.3f}",
        f"{'detector':<12} {'AUROC':>19} {'TPR@1%':>19} {'TPR@5%':>19} {'FPR@1%':>6} {'FPR@5%':>6} "
        f"{'episodes caught':>26} {'ep. FAR':>7} {'delay':>6}",
    ]
    for name, row in result["detectors"].items():
        m = row["metrics"]
        ep = m["episode_detection"]
        caught = f"{_ci(ep)} ({round(ep['value'] * ep['n']) if ep['n'] else 0}/{ep['n']})"
        delay = f"{m['delay']['value']:.1f}" if m["delay"]["n"] else "-"
        lines.append(
            f"{name:<12} {_ci(m['AUROC']):>19} {_ci(m['TPR@0.01']):>19} {_ci(m['TPR@0.05']):>19} "
            f"{m['FPR@0.01']['value']:>6.3f} {m['FPR@0.05']['value']:>6.3f} {caught:>26} "
            f"{m['episode_FAR']['value']:>7.2f} {delay:>6}"
        )
    return "\n".join(lines)


def _ci(e: dict[str, float]) -> str:
    if not e["n"] or e["value"] != e["value"]:
        return "- (n 0)"
    return f"{e['value']:.2f} [{e['low']:.2f}, {e['high']:.2f}]"
