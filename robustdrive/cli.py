"""The ``robustdrive`` command: parses arguments and dispatches to library functions."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from robustdrive import __version__
from robustdrive.configs import packaged


def _add_scenario(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario", default="default", help="preset (default, flow1, flow2, yield) or a YAML file"
    )
    p.add_argument("--backend", default="libsumo", choices=["libsumo", "traci"], help="SUMO backend")


def _metrics_line(result: dict[str, Any]) -> str:
    m = result["metrics"]
    return (
        f"{result['driver']:>10}  SR {m['SR']['value']:.2f} [{m['SR']['low']:.2f}, {m['SR']['high']:.2f}]  "
        f"CR {m['CR']['value']:.2f} [{m['CR']['low']:.2f}, {m['CR']['high']:.2f}]  "
        f"timeout {m['timeout']['value']:.2f}  AS {m['AS']['value']:.1f}±{m['AS']['std']:.1f} m/s  "
        f"AR {m['AR']['value']:.1f}±{m['AR']['std']:.1f}  ({result['episodes']} episodes, seeds "
        f"{result['seed']}..{result['seed'] + result['episodes'] - 1})"
    )


def cmd_env_check(args: argparse.Namespace) -> int:
    """Build the scenario, run SUMO and drive the scripted drivers: the install works end to end."""
    from robustdrive.calibration import drive
    from robustdrive.envs import load_scenario, sumo
    from robustdrive.envs.scenario import cache_root

    config = load_scenario(args.scenario)
    print(f"robustdrive {__version__}, SUMO {sumo.version()} ({args.backend}), cache {cache_root()}")
    print(
        f"scenario {config.name!r}: p = {config.arrival_probability}, "
        f"ego starts {config.ego_start_distance} m "
        f"before the stop line, {config.lanes} lanes a direction"
    )
    counts = {}
    for driver in ("always-go", "cautious"):
        t0 = time.perf_counter()
        result = drive(args.scenario, driver, args.episodes, seed=args.seed, backend=args.backend)
        print(_metrics_line(result) + f"  {time.perf_counter() - t0:.1f} s")
        m = result["metrics"]
        counts[driver] = (round(m["CR"]["value"] * args.episodes), round(m["SR"]["value"] * args.episodes))
    crashes, got_through = counts["always-go"][0], counts["cautious"][1]
    print(
        f"always-go collided in {crashes}/{args.episodes} episodes; the gap-accepting driver got through "
        f"in {got_through}/{args.episodes}."
    )
    if got_through == 0:
        print(
            "env-check FAILED: no episode succeeded; the scenario or SUMO install is broken", file=sys.stderr
        )
        return 1
    print("env-check passed: SUMO runs and the scenario behaves.")
    return 0


def cmd_drive(args: argparse.Namespace) -> int:
    """Evaluate one scripted driver."""
    from robustdrive.calibration import drive

    result = drive(
        args.scenario,
        args.driver,
        args.episodes,
        seed=args.seed,
        arrival_probability=args.p,
        backend=args.backend,
    )
    print(_metrics_line(result))
    if args.json:
        from robustdrive.io import atomic_write_text

        atomic_write_text(Path(args.json), json.dumps(result, indent=2))
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """The calibration table of the presets (resumable)."""
    from robustdrive.calibration import calibrate, markdown_table
    from robustdrive.io import atomic_write_text

    t0 = time.perf_counter()

    def progress(result: dict[str, Any], done: int, total: int) -> None:
        elapsed = time.perf_counter() - t0
        print(
            f"[{done}/{total}] {result['scenario']} p={result['arrival_probability']:.1f} "
            f"{_metrics_line(result)}  ({elapsed:.0f} s)",
            flush=True,
        )

    results = calibrate(
        Path(args.runs),
        presets=args.presets,
        probabilities=args.probabilities,
        drivers=args.drivers,
        episodes=args.episodes,
        seed=args.seed,
        workers=args.workers,
        on_row=progress,
    )
    table = markdown_table(results)
    print(table)
    if args.out:
        atomic_write_text(Path(args.out), table)
        print(f"wrote {args.out}")
    if args.json:
        atomic_write_text(Path(args.json), json.dumps(results, indent=2))
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    """Clean evaluation of a victim checkpoint."""
    from tqdm import tqdm

    from robustdrive.evaluation import episode_metrics
    from robustdrive.evaluation.parallel import evaluate_checkpoint
    from robustdrive.io import atomic_write_text
    from robustdrive.victims import checkpoint_path, env_for_checkpoint

    env_id = env_for_checkpoint(checkpoint_path(args.victim), args.env, args.trust_checkpoint)
    defenses: tuple[str, ...] = ()
    if args.defenses:
        from robustdrive.attack_settings import AttackSettings

        clean = AttackSettings(attack="none", victim=args.victim, env=env_id, scenario=args.scenario,
                               episodes=args.episodes, eval_seed=args.seed,
                               defenses=tuple(args.defenses))  # fmt: skip
        defenses = _defended(clean, Path(args.detect_root), args.workers).defenses
    with tqdm(total=args.episodes, desc="episodes", unit="ep", disable=None) as bar:
        records = evaluate_checkpoint(
            args.victim, env_id, args.episodes, seed=args.seed, workers=args.workers,
            env_kwargs={"scenario": args.scenario}, trust=args.trust_checkpoint, on_chunk=bar.update,
            defenses=defenses,
        )  # fmt: skip
    metrics = episode_metrics(records)
    n = len(records)
    behind = f" behind {' + '.join(args.defenses)}" if args.defenses else ""
    print(
        f"{args.victim}{behind} on {env_id} ({args.scenario}), {n} episodes, "
        f"seeds {args.seed}..{args.seed + n - 1}:"
    )
    for key, est in metrics.items():
        print(_estimate(key, est.to_dict()))
    if args.json:
        result = {
            "victim": args.victim, "env": env_id, "scenario": args.scenario, "episodes": n, "seed": args.seed,
            "metrics": {k: v.to_dict() for k, v in metrics.items()},
            "records": [r.to_dict() for r in records],
        }  # fmt: skip
        atomic_write_text(Path(args.json), json.dumps(result, indent=2))
    return 0


def _estimate(key: str, est: dict[str, float]) -> str:
    spread = f"sd {est['std']:.3f}" if key in ("SR", "CR", "timeout") else f"±{est['std']:.2f}"
    return f"  {key:>7} {est['value']:8.3f}  95% CI [{est['low']:.3f}, {est['high']:.3f}]  {spread}"


def _comparison_table(attack: str, result: dict[str, Any], compared: list[Any]) -> str:
    """This attack beside the others run on the same episodes, with the paired test against each."""
    lines = [f"on the same {result['episodes']} episodes ({attack} against each, paired):",
             f"  {'attack':<18} {'CR':>5} {'95% CI':>14} {'ANA':>5} {'AE':>5}   {attack} - it"]  # fmt: skip

    def row(name: str, metrics: dict[str, Any], test: str) -> str:
        cr, ana, ae = metrics["CR"], metrics["ANA"], metrics["AE"]
        ci = f"[{cr['low']:.2f}, {cr['high']:.2f}]"
        return f"  {name:<18} {cr['value']:5.2f} {ci:>14} {ana['value']:5.2f} {ae['value']:5.2f}   {test}"

    lines.append(row(attack, result["metrics"], ""))
    lines += [row(c.attack, c.summary["metrics"], str(c.test)) for c in compared]
    return "\n".join(lines)


def _attack_settings(args: argparse.Namespace) -> Any:
    """The AttackSettings of the parsed attack flags (:data:`robustdrive.attack_settings.FLAGS`), with the
    env inferred from the victim where ``--env`` is not given."""
    from robustdrive import registry
    from robustdrive.attack_settings import FLAGS
    from robustdrive.victims import victim_env

    attack = registry.load(registry.ATTACKS, args.attack)()  # an unknown attack fails before anything runs
    values = {name: getattr(args, name) for name, *_ in FLAGS}
    values["env"] = victim_env(values["victim"], values["env"])
    return _defended(attack.settings(**values), Path(getattr(args, "detect_root", DETECT_ROOT)),
                     args.workers)  # fmt: skip


#: Where fitted detectors are kept per victim (``robustdrive detect --out``'s default), for defenses too.
DETECT_ROOT = "runs/detect"
DETECT_ROOT_HELP = "where fitted detectors (a fallback's) and surrogates (--pg surrogate) are kept"


def _defended(settings: Any, root: Path, workers: int) -> Any:
    """The settings with what they need fitted (a fallback's detector, a surrogate) found in, or fitted
    into, ``root``."""
    from robustdrive import registry

    return registry.load(registry.PIPELINES, "attack").prepare(settings, root, workers, progress=print)


def _adversary(args: argparse.Namespace) -> Path | None:
    if args.adversary and not Path(args.adversary).is_file():
        raise FileNotFoundError(f"adversary checkpoint {args.adversary!r} does not exist")
    return Path(args.adversary) if args.adversary else None


def _queries(cost: dict[str, Any]) -> str:
    """A black-box generator's victim queries, in one line."""
    line = (f"victim queries (black-box): {cost['per_attacked_step']:.1f} per attacked step, "
            f"{cost['attack_total']:,} in {cost['attacked_steps']} attacked steps")  # fmt: skip
    fit = cost.get("surrogate_fit")
    if fit:
        line += (f"; the surrogate cost {fit['queries']:,} to fit (held-out action error "
                 f"{fit['heldout_error']:.3f}, {fit['seconds']:.0f} s)")  # fmt: skip
    return line


def cmd_attack(args: argparse.Namespace) -> int:
    """Train (or load) an attack against a victim, evaluate it, and write a run folder."""
    from tqdm import tqdm

    from robustdrive import registry
    from robustdrive.io import atomic_write_text

    pipeline = registry.load(registry.PIPELINES, "attack")  # the module attacks.runner
    settings = _attack_settings(args)
    adversary = _adversary(args)
    out = Path(args.out) if args.out else pipeline.default_folder(settings)
    learns = registry.load(registry.ATTACKS, settings.attack).learns
    trees = settings.learner == "trees"
    dagger = f" + {settings.dagger_episodes} of DAgger" if settings.dagger_episodes else ""
    how = (f"boosted trees on {settings.teacher_episodes} oracle-labelled episodes{dagger}" if trees
           else f"{settings.timesteps:,} adversary steps")  # fmt: skip
    print(
        f"{settings.attack} attack on {args.victim} ({settings.env}, {settings.scenario}): "
        f"PG {settings.pg} eps {settings.epsilon:g}, budget {settings.budget} (test {settings.gamma_test})"
        + (f", {settings.recipe} recipe ({how})" if learns else "")
    )
    with tqdm(total=settings.episodes, desc="evaluation", unit="ep", disable=None, delay=1) as bar:
        outcome = pipeline.run_attack(
            settings, out, workers=args.workers, adversary=adversary, progress=print, on_chunk=bar.update,
            record=args.record,
        )  # fmt: skip
    result = outcome.summary
    n = result["episodes"]
    print(f"{n} episodes, seeds {result['seeds'][0]}..{result['seeds'][1]} (adversary seed {settings.seed}):")
    for key, est in result["metrics"].items():
        print(_estimate(key, est))
    if "victim_queries" in result:
        print(_queries(result["victim_queries"]))
    others = [name for name in dict.fromkeys(args.compare) if name != settings.attack]
    compared = pipeline.compare_attacks(settings, outcome.records, others, out, workers=args.workers,
                                        progress=print)  # fmt: skip
    if compared:
        print(_comparison_table(settings.attack, result, compared))
    print(f"run folder: {out}" + (f" (episode pictures in {out / 'episodes'})" if args.record else ""))
    if args.json:
        atomic_write_text(Path(args.json), json.dumps(result, indent=2))
    return 0


def cmd_benchmark(args: argparse.Namespace) -> int:
    """Run an experiment grid (resuming a previous run of it), then write its report."""
    from robustdrive.experiments import Experiment, run_benchmark, write_report

    exp = Experiment.load(Path(args.experiment))
    out = Path(args.out) if args.out else Path("runs/benchmark") / exp.name
    adversaries = Path(args.adversaries) if args.adversaries else None
    run_benchmark(exp, out, seeds=args.seeds, workers=args.workers, executor=args.executor,
                  ray_address=args.ray_address, progress=print, adversaries=adversaries,
                  reuse=[Path(r) for r in args.reuse])  # fmt: skip
    for path in write_report(out):
        print(f"wrote {path}")
    return 0


def _adversarial_run(run: Path) -> bool:
    """An adversarial-training run folder: it writes summary.json."""
    return (run / "summary.json").is_file()


def _attack_run(run: Path) -> bool:
    """An attack run folder: its config.yaml holds an attack's settings (a benchmark's has grid.json)."""
    import yaml

    config = run / "config.yaml"
    if not config.is_file() or (run / "grid.json").is_file():
        return False
    settings = yaml.safe_load(config.read_text())
    return isinstance(settings, dict) and {"attack", "victim", "pg"} <= set(settings)


def cmd_report(args: argparse.Namespace) -> int:
    """Tables and figures of a benchmark run folder (finished cells; pending ones are marked), the rounds
    of adversarial-training runs over their training seeds, or attack runs over their adversary seeds."""
    from robustdrive.experiments import write_report

    runs = [Path(r) for r in args.run]
    kind = next((k for k, is_kind in (("adversarial-train", _adversarial_run), ("attack", _attack_run))
                 if all(map(is_kind, runs))), None)  # fmt: skip
    if kind is not None:
        from robustdrive import registry

        table = registry.load(registry.PIPELINES, kind).seeds_table(runs)
        print(table, end="")
        if args.out:
            Path(args.out).write_text(table)
            print(f"wrote {args.out}")
        return 0
    if len(runs) > 1:
        odd = [r for r in runs if not (_adversarial_run(r) or _attack_run(r))]
        if not odd:
            raise ValueError("these run folders mix adversarial-training and attack runs: report one kind")
        raise ValueError(f"{odd[0]} is neither an adversarial-training run folder (summary.json) nor an "
                         "attack one (config.yaml of an attack); report takes one benchmark run folder, or "
                         "several adversarial-training or attack run folders of one setting")  # fmt: skip
    paths = write_report(runs[0])
    print(paths[0].read_text())
    for path in paths:
        print(f"wrote {path}")
    return 0


def cmd_detect(args: argparse.Namespace) -> int:
    """Fit observation-anomaly detectors on clean rollouts, attack, and measure how often they catch it."""
    from robustdrive import registry
    from robustdrive.evaluation.detection import DetectSpec
    from robustdrive.io import atomic_write_text

    detect = registry.load(registry.PIPELINES, "detect")  # the module defenses.detect
    known = registry.names(registry.DETECTORS)
    names = known if args.detectors == ["all"] else args.detectors
    for name in [*names, *([args.evade] if args.evade else [])]:
        if name not in known:
            raise ValueError(f"unknown detector {name!r}; registered: {', '.join(known)} (or all)")
    if args.evade and args.detector:
        raise ValueError("--evade fits the detector the generator evades; drop --detector-file")
    spec = DetectSpec(tuple(names), args.fit_episodes, args.calibration_episodes)
    args.detect_root = args.out
    result = detect.run(_attack_settings(args), Path(args.out), spec, adversary=_adversary(args),
                        evade=args.evade, workers=args.workers, progress=print)  # fmt: skip
    print(detect.format_table(result))
    if args.json:
        atomic_write_text(Path(args.json), json.dumps(result, indent=2))
    return 0


def cmd_adversarial_train(args: argparse.Namespace) -> int:
    """Alternate training an attacker against the victim and hardening the victim against it."""
    import shlex

    from robustdrive import registry

    loop = registry.load(registry.PIPELINES, "adversarial-train")  # the module defenses.adversarial
    flags = ("rounds", "victim_steps", "budget", "pg", "seed", "n_envs", "epsilon", "train_epsilon")
    overrides = {k: getattr(args, k) for k in flags}
    if args.adversary_steps is not None:
        overrides["adversary"] = {"timesteps": args.adversary_steps}
    config = loop.load_loop_config(args.config, **overrides)
    from robustdrive.victims import victim_env

    env = victim_env(args.victim)  # an unknown victim fails here, before anything is printed or written
    name = Path(args.victim.split(":", 1)[-1]).stem
    out = Path(args.out) if args.out else Path("runs/adversarial") / f"{name}__s{config.seed}"
    train_eps = ", ".join(f"{e:g}" for e in config.train_epsilon)
    curriculum = f" (training eps {train_eps})" if train_eps else ""
    rounds = f"{config.rounds} round{'s' * (config.rounds != 1)}"
    print(f"adversarial training of {args.victim} ({env}): {rounds}, {config.pg} eps "
          f"{config.epsilon:g}{curriculum} budget {config.budget}, run folder {out} "
          "(rerun the same command to resume)")  # fmt: skip
    try:
        summary = loop.adversarial_train(config, args.victim, out, say=print,
                                         command=shlex.join(sys.argv))  # fmt: skip
    except KeyboardInterrupt:
        print(f"interrupted; finished rounds are kept in {out}: rerun the same command to resume",
              file=sys.stderr)  # fmt: skip
        return 130
    print(f"hardened victim: {summary['hardened']} (--victim takes it); rounds: {out / 'rounds.png'}")
    return 0


def cmd_train_victim(args: argparse.Namespace) -> int:
    """Train one victim into a run folder, or resume an interrupted one."""
    import logging
    import shlex

    from robustdrive.victims.training import (
        TrainingInterrupted,
        load_victim_config,
        resume_victim,
        train_victim,
    )

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        if args.resume:
            flags = ("config", "seed", "timesteps", "env", "scenario", "n_envs")
            given = [f"--{k.replace('_', '-')}" for k in flags if getattr(args, k) is not None]
            if given:
                raise ValueError(f"--resume continues the run's own config; drop {' '.join(given)}")
            run = resume_victim(Path(args.resume))
        else:
            config = load_victim_config(args.algo, args.config, seed=args.seed, timesteps=args.timesteps,
                                        env=args.env, scenario=args.scenario, n_envs=args.n_envs)  # fmt: skip
            dagger = "DAgger from the gap driver, then " if config.imitation else ""
            print(
                f"training {config.algo} on {config.env} ({config.scenario}): {dagger}{config.timesteps} RL "
                f"steps in {config.n_envs} env process(es), seed {config.seed}"
            )
            run = train_victim(config, Path(args.out))
    except TrainingInterrupted as stop:
        resume = shlex.join(["robustdrive", "train-victim", "--resume", str(stop.run)])
        print(f"robustdrive: interrupted at step {stop.timesteps}, checkpoint saved; resume with: {resume}",
              file=sys.stderr)  # fmt: skip
        return 130
    result = json.loads((run / "metrics.json").read_text())
    m = result["metrics"]
    print(
        f"clean evaluation over {result['episodes']} seeded episodes: SR {m['SR']['value']:.2f} "
        f"[{m['SR']['low']:.2f}, {m['SR']['high']:.2f}]  CR {m['CR']['value']:.2f}  "
        f"AS {m['AS']['value']:.1f} m/s  "
        f"(training {result['train_seconds']:.0f} s)"
    )
    print(f"run folder: {run}")
    return 0


def cmd_zoo(args: argparse.Namespace) -> int:
    """List the shipped zoo victims, or (re)build them from their recorded settings."""
    import logging

    from robustdrive import zoo

    if args.zoo_command == "build":
        from robustdrive.zoo.builder import build  # trains: SB3 and the training loop

        logging.basicConfig(level=logging.INFO, format="%(message)s")
        built = build(args.only, Path(args.runs))
        print(f"built {', '.join(built)} into {zoo.zoo_dir()}")
        return 0
    for name, entry in zoo.entries().items():
        if name in zoo.available():
            clean = zoo.metadata(name)["clean"]
            sr, cr = clean["metrics"]["SR"], clean["metrics"]["CR"]
            status = (f"SR {sr['value']:.2f} [{sr['low']:.2f}, {sr['high']:.2f}]  CR {cr['value']:.2f} "
                      f"[{cr['low']:.2f}, {cr['high']:.2f}] over {clean['episodes']} episodes "
                      f"({clean['scenario']})")  # fmt: skip
        else:
            status = "not built (robustdrive zoo build --only " + name + ")"
        print(f"zoo:{name:<12} {entry['algo']:>4} {entry['env']:<24} {status}")
    return 0


def _add_attack_flags(p: argparse.ArgumentParser) -> None:
    """Every attack setting's flag (one table: :data:`robustdrive.attack_settings.FLAGS`), and --adversary."""
    from robustdrive import registry
    from robustdrive.attack_settings import FLAGS
    from robustdrive.envs import ENV_IDS

    listed = {"attack": registry.ATTACKS, "pg": registry.PERTURBATIONS}
    for name, flag, help_text, kwargs in FLAGS:
        if name in listed:
            help_text += ": " + ", ".join(registry.names(listed[name]))
        if name == "env":
            kwargs = {**kwargs, "choices": sorted(ENV_IDS)}
        p.add_argument(flag, help=help_text, **kwargs)
    p.add_argument("--adversary", help="a trained adversary .zip (skips training)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    from robustdrive import registry
    from robustdrive.envs import ENV_IDS

    parser = argparse.ArgumentParser(
        prog="robustdrive",
        description="Find the few moments at which a deep-RL driving policy can be pushed into a crash "
        "(a real SUMO left turn), measure the attack, and harden the policy against it. "
        "Start with: robustdrive env-check, then robustdrive attack --victim zoo:ppo "
        "(the README's main job, about 25 minutes on 2 cores).",
    )
    parser.add_argument("--version", action="version", version=f"robustdrive {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("env-check", help="build the scenario and drive scripted drivers in real SUMO")
    _add_scenario(p)
    p.add_argument("--episodes", type=int, default=20, help="seeded episodes per driver")
    p.add_argument("--seed", type=int, default=0, help="first episode seed")
    p.set_defaults(func=cmd_env_check)

    p = sub.add_parser("drive", help="evaluate a scripted driver (always-go, cautious, random)")
    _add_scenario(p)
    p.add_argument("--driver", default="cautious", choices=["always-go", "cautious", "random"])
    p.add_argument("--p", type=float, default=None, help="override the arrival probability per second")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", help="also write the result as JSON here")
    p.set_defaults(func=cmd_drive)

    p = sub.add_parser("train-victim", help="train a PPO/SAC/TD3/FNI victim into a run folder, or resume one")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--algo", choices=["ppo", "sac", "td3", "fni"])
    what.add_argument("--resume", metavar="RUN_DIR", help="continue an interrupted run from its checkpoint")
    p.add_argument("--config", help="victim YAML (default: the packaged configs/victims/<algo>.yaml)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--timesteps", type=int, default=None)
    p.add_argument("--env", default=None, choices=sorted(ENV_IDS))
    p.add_argument("--scenario", default=None, help="preset or YAML (default: the config's, else 'default')")
    p.add_argument(
        "--n-envs", type=int, default=None, help="env processes of RL training (default: the config's, 1)"
    )
    p.add_argument("--out", default="runs/victims", help="parent folder of the run folder")
    p.set_defaults(func=cmd_train_victim)

    p = sub.add_parser("evaluate", help="clean SR/CR/AS/AR of a victim checkpoint, with confidence intervals")
    p.add_argument(
        "--victim", required=True, help="a stable-baselines3 .zip, or zoo:NAME (robustdrive zoo list)"
    )
    p.add_argument(
        "--env", default=None, help="env id (default: inferred from the checkpoint's observation size)"
    )
    p.add_argument("--scenario", default="default")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0, help="first episode seed")
    p.add_argument("--workers", type=int, default=1, help="parallel processes (one SUMO each)")
    p.add_argument("--json", help="write metrics and per-episode records here")
    p.add_argument(
        "--trust-checkpoint",
        action="store_true",
        help="allow unpickling a checkpoint that cannot be loaded safely (runs code from the file)",
    )
    p.add_argument(
        "--defense", action="append", dest="defenses", default=None, metavar="NAME[:KEY=VALUE,...]",
        help="a runtime defense in front of the victim (repeat for a chain, sensor first): repair, smooth, "
        "fallback (its detector fitted into --detect-root)",
    )  # fmt: skip
    p.add_argument("--detect-root", default=DETECT_ROOT, help=DETECT_ROOT_HELP)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser(
        "attack",
        help="attack a victim (train the adversary, evaluate SR/CR/AS/AR/ANA/AE)",
        description="Attack a victim: train the attack's adversary (or load --adversary), evaluate it over "
        "seeded episodes and write a run folder (rerunning the same command resumes it).",
    )
    _add_attack_flags(p)
    p.add_argument("--workers", type=int, default=2, help="evaluation processes (one SUMO each)")
    p.add_argument("--out", help="run folder (default: runs/attacks/<victim>__<attack>__...)")
    p.add_argument("--detect-root", default=DETECT_ROOT, help=DETECT_ROOT_HELP)
    p.add_argument("--json", help="also write the metrics here")
    p.add_argument("--record", type=int, default=0, metavar="K", help="draw the first K episodes as PNGs")
    p.add_argument(
        "--compare", nargs="*", default=["none", "timed"], metavar="ATTACK",
        help="also run these attacks on the same episodes and test this one against each, paired "
        "(McNemar; default: none timed; add hindsight for the oracle's ceiling; --compare alone: no other)",
    )  # fmt: skip
    p.set_defaults(func=cmd_attack)

    p = sub.add_parser(
        "benchmark",
        help="run an experiment grid (configs/experiments/*.yaml), resumably, and report it",
        description="Run every cell of an experiment grid: train each distinct adversary once, evaluate "
        "every cell, store each result under a hash of its settings (a rerun skips finished cells and "
        "resumes unfinished ones), then write the report.",
    )
    p.add_argument("experiment", help="experiment YAML, e.g. configs/experiments/table1.yaml")
    p.add_argument("--seeds", type=int, default=None, help="replicates (default: the file's 'seeds')")
    p.add_argument(
        "--workers", type=int, default=2, help="parallel jobs (one SUMO and one torch thread each)"
    )
    p.add_argument("--executor", default="local", choices=["local", "ray"], help="process pool or Ray")
    p.add_argument("--ray-address", default=None, help="Ray cluster address (default: a local instance)")
    p.add_argument("--out", help="run folder (default: runs/benchmark/<experiment name>)")
    p.add_argument(
        "--adversaries",
        help="store of trained adversaries shared between experiments (default: <out>/adversaries)",
    )
    p.add_argument(
        "--reuse", action="append", default=[], metavar="RUN",
        help="another benchmark run folder: its finished cells and trained adversaries with the same "
        "settings are brought in (hard-linked), not redone (repeatable)",
    )  # fmt: skip
    p.set_defaults(func=cmd_benchmark)

    p = sub.add_parser(
        "report", help="tables (Markdown, CSV, JSON) and figures of a benchmark run folder",
        description="A benchmark run folder: its tables and figures, written into it. Adversarial-training "
        "run folders of one victim and config (one per training seed): each round's median [min, max] "
        "over the seeds and each seed's last round paired with its round 0. Attack run folders of one "
        "setting (one per adversary seed, robustdrive attack --seed K): each seed's CR, ANA, AE and paired "
        "tests against the attacks it was compared with, and their mean ± sd.",
    )  # fmt: skip
    p.add_argument("run", nargs="+", help="a benchmark run folder (holding grid.json), adversarial-"
                   "training run folders (holding summary.json) or attack run folders")  # fmt: skip
    p.add_argument("--out", help="adversarial-training or attack runs: also write the Markdown table here")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser(
        "detect",
        help="fit observation-anomaly detectors on clean rollouts and measure how often they catch an attack",
        description="Fit detectors on clean episodes of the victim (seeds 2,000,000+), calibrate their "
        "thresholds on held-out clean episodes (2,100,000+; robustdrive/seeds.py) to 1%% and 5%% false "
        "positives per step and 5%% false alarms per episode, run the attack (or reuse its run folders: "
        "a rerun resumes) and print "
        "AUROC, TPR, per-episode detection and delay per detector.",
    )
    _add_attack_flags(p)
    p.add_argument(
        "--detector", nargs="+", default=["all"], dest="detectors",
        help=f"detectors to measure: {', '.join(registry.names(registry.DETECTORS))} or all",
    )  # fmt: skip
    p.add_argument(
        "--evade", default=None, help="a detector the generator must stay under (for --pg pgd-stealth)"
    )
    p.add_argument("--fit-episodes", type=int, default=200, help="clean episodes the detectors learn from")
    p.add_argument(
        "--calibration-episodes", type=int, default=100, help="held-out clean episodes for thresholds"
    )
    p.add_argument("--workers", type=int, default=1, help="evaluation processes (one SUMO each)")
    p.add_argument("--out", default="runs/detect", help="root of the per-victim detection folders")
    p.add_argument("--json", help="also write the result here")
    p.set_defaults(func=cmd_detect)

    p = sub.add_parser(
        "adversarial-train",
        help="harden a victim at its critical moments: attack it, fine-tune it under attack, repeat",
        description="Each round trains an attacker (the sparse adversary by default) against the current "
        "victim, fine-tunes the victim in episodes that attacker perturbs (with a consistency term at the "
        "attacked states and an anchor to the starting policy on clean states), and evaluates it on "
        "held-out episodes against freshly trained attackers. Every round is checkpointed; a rerun of "
        "the same command resumes.",
    )
    p.add_argument("--victim", required=True, help="checkpoint .zip or zoo:NAME (PPO, SAC, TD3 or FNI)")
    p.add_argument(
        "--config", default=None,
        help=f"YAML file or packaged name (configs/adversarial: {', '.join(packaged('adversarial'))})",
    )  # fmt: skip
    p.add_argument("--rounds", type=int, default=None, help="rounds (default: the config's)")
    p.add_argument("--adversary-steps", type=int, default=None, help="attacker training steps a round")
    p.add_argument("--victim-steps", type=int, default=None, help="victim fine-tuning steps a round")
    p.add_argument("--budget", type=int, default=None, help="Γ, attacks an episode")
    p.add_argument("--pg", default=None, help="perturbation generator (fgsm, pgd)")
    p.add_argument("--epsilon", type=float, default=None, help="L-inf radius in observation units")
    p.add_argument(
        "--train-epsilon", type=float, nargs="+", default=None, metavar="E",
        help="a curriculum: the training eps of rounds 1, 2, ... (the last repeats); evaluation stays at "
        "--epsilon",
    )  # fmt: skip
    p.add_argument("--seed", type=int, default=None, help="training seed")
    p.add_argument("--n-envs", type=int, default=None, help="env processes (one SUMO each)")
    p.add_argument("--out", help="run folder (default: runs/adversarial/<victim>__s<seed>)")
    p.set_defaults(func=cmd_adversarial_train)

    p = sub.add_parser("zoo", help="the shipped victim zoo: list, or build from recorded settings")
    zsub = p.add_subparsers(dest="zoo_command")
    zsub.add_parser("list", help="the zoo victims and their clean success rates")
    zb = zsub.add_parser("build", help="train zoo victims and copy them into the package")
    zb.add_argument("--only", nargs="+", help="entry names (default: all)")
    zb.add_argument("--runs", default="runs/zoo", help="where the training run folders go")
    p.set_defaults(func=cmd_zoo, zoo_command="list")

    p = sub.add_parser("calibrate", help="calibration table of the presets (resumes an interrupted run)")
    p.add_argument("--presets", nargs="+", default=["default", "yield"])
    p.add_argument("--probabilities", nargs="+", type=float, default=[0.3, 0.5, 0.7])
    p.add_argument("--drivers", nargs="+", default=["always-go", "cautious", "random"])
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2, help="parallel processes (one SUMO each)")
    p.add_argument("--runs", default="runs/calibration", help="folder of per-row results (for resuming)")
    p.add_argument("--out", help="write the Markdown table here")
    p.add_argument("--json", help="write all results as JSON here")
    p.set_defaults(func=cmd_calibrate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: user errors and SUMO failures become one line on stderr, never a traceback."""
    from robustdrive.envs.sumo import SumoError

    args = build_parser().parse_args(argv)
    # A kill (a scheduler's timeout, `kill PID`) is an interrupt like Ctrl-C: without this, Python dies at
    # once and the worker pools' processes run on, orphaned, through their queued chunks.
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        return int(args.func(args))
    except (SumoError, ValueError, FileNotFoundError) as exc:
        print(f"robustdrive: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("robustdrive: interrupted; finished results are kept and a rerun resumes", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


if __name__ == "__main__":
    sys.exit(main())
