"""Run an experiment grid: train each distinct adversary once, then evaluate every cell, resumably.

On disk (``OUT``)::

    experiment.yaml            the experiment as run (with the replicate count used)
    grid.json                  every cell: key, labels, replicate, resolved settings, adversary key
    adversaries/<train_key>/   adversary.zip, monitor.csv, tb/, train.json (one per distinct training;
                               ``--adversaries DIR`` shares one store between experiments)
    cells/<key>/               the attack run folder of one cell (config.yaml, records/, records.json,
                               metrics.json, timing.json); finished iff metrics.json exists

Every file is written atomically (temp file + rename) and a cell's ``metrics.json`` last, so a run
killed at any moment (kill -9 included) leaves finished cells whole and unfinished ones resumable: a
rerun skips finished trainings and cells, and an evaluation resumes from its finished chunks of episodes.
Attacks are found through the ``robustdrive.attacks`` registry, never imported.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import yaml

from robustdrive import defense, registry
from robustdrive.attack_settings import AttackSettings
from robustdrive.evaluation.detection import DetectSpec
from robustdrive.experiments.grid import Cell, Experiment, cache_key, expand
from robustdrive.experiments.results import ADOPTED, adversary_store
from robustdrive.io import atomic_write_text
from robustdrive.runs import open_run
from robustdrive.victims import victim_digest

log = logging.getLogger(__name__)

EXECUTORS = ("local", "ray")

#: What a victim's fitted detectors and its clean negatives depend on (one ``fit`` job per distinct set).
FIT_FIELDS = ("victim", "victim_sha256", "env", "scenario", "eval_seed", "episodes")


#: Env steps of one played episode, and of one the hindsight oracle searches (its window replays, a
#: teacher store's or an oracle cell's: ≈ 2,100 measured on the FGSM stores, ≈ 3,500 for DAgger's),
#: for the ETA.
EPISODE_STEPS = 20
LABELLED_STEPS = 2_500


@dataclass(frozen=True)
class Job:
    """One unit of work for an executor: train an adversary, fit a victim's detectors, evaluate a cell."""

    kind: str  # "train", "fit", "prepare" (a defended cell's defenses: its fallback's detectors) or "cell"
    key: str
    settings: AttackSettings
    folder: str
    #: The trained adversary a cell is evaluated with, or a training writes (``None``: the attack does not
    #: learn).
    adversary: str | None = None
    label: str = ""
    #: Detectors scored on the cell (``fit``: fitted), in the store ``detect_root``.
    detect: DetectSpec = field(default_factory=DetectSpec)
    detect_root: str = ""
    #: The hash of the victim checkpoint's bytes the settings were resolved against.
    victim_sha256: str = ""
    #: Teacher episodes a training labels first (its store's missing ones; 0 where an earlier job of the
    #: plan labels that store).
    labels: int = 0

    @property
    def cost(self) -> float:
        """A rough cost in env steps, for the ETA: training steps, the oracle's labelled episodes (the
        teacher store's still missing, DAgger's), and played episodes (evaluations, calibrations, fits)."""
        s = self.settings
        if self.kind == "train":
            labelled = self.labels + (s.dagger_episodes * s.dagger_rounds if s.teacher else 0)
            return float(s.timesteps + LABELLED_STEPS * labelled + EPISODE_STEPS * s.calibrate_episodes)
        if self.kind in ("fit", "prepare"):
            detect = self.detect
            return EPISODE_STEPS * (detect.fit_episodes + detect.calibration_episodes + s.episodes)
        return (EPISODE_STEPS if _attack(s.attack).causal else LABELLED_STEPS) * float(s.episodes)


def resolve(cell: Cell, digests: dict[str, str]) -> Cell:
    """The cell with every attack setting filled in (defaults, the env inferred from the victim)."""
    from robustdrive import zoo
    from robustdrive.victims import env_for_checkpoint

    raw = dict(cell.settings)
    name = raw.pop("attack", "sparse")
    attack = registry.load(registry.ATTACKS, name)()
    victim = str(raw.get("victim", "zoo:ppo-paper"))
    if victim not in digests:
        digests[victim] = victim_digest(victim)
    if raw.get("env") is None:
        if victim.startswith("driver:"):
            raise ValueError(
                f"cell {cell.labels}: a scripted victim ({victim}) needs 'env' in the experiment"
            )
        path = zoo.resolve(victim) if victim.startswith(zoo.PREFIX) else Path(victim)
        raw["env"] = env_for_checkpoint(path)
    try:
        settings = attack.settings(**raw).to_dict()
    except (TypeError, ValueError) as exc:
        raise ValueError(f"cell {cell.labels}: {exc}") from None
    settings["victim_sha256"] = digests[victim]
    return Cell(labels=cell.labels, replicate=cell.replicate, settings=settings)


def attack_settings(settings: dict[str, Any]) -> AttackSettings:
    """The AttackSettings of a resolved cell's settings (which also carry the victim's digest)."""
    return AttackSettings.from_dict({k: v for k, v in settings.items() if k != "victim_sha256"})


def _attack(name: str) -> Any:
    """The registered attack class ``name`` (its ``learns`` and ``clean`` say what a cell needs)."""
    return registry.load(registry.ATTACKS, name)


def _worker_setup() -> None:
    """One torch thread a worker: the workers, not torch, use the cores."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)


#: Each training's and cell's own progress lines, in its folder: a worker has no terminal, and one job
#: (a teacher store's labels) can take most of an hour.
JOB_LOG = "progress.log"


def _job_log(folder: Path) -> Callable[[str], None]:
    """Appends a job's progress lines, timestamped, to ``folder/progress.log`` (``tail -f`` it)."""

    def say(message: str) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        with (folder / JOB_LOG).open("a") as fh:
            fh.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {message}\n")

    return say


def run_job(job: Job) -> dict[str, Any]:
    """Do one job (in a worker process or a Ray task); returns what it cost."""
    _worker_setup()
    import robustdrive  # noqa: F401  (registers the env ids in a worker)

    s = job.settings
    folder = Path(job.folder)
    say = _job_log(folder)
    detect = job.detect
    t0 = time.perf_counter()
    if _pipeline("attack").needs_preparing(s) or s.detector == defense.OWN_DETECTOR:
        s = _prepared(s, Path(job.detect_root))  # what the "prepare" jobs fitted into the store
    if job.kind == "train":
        folder.mkdir(parents=True, exist_ok=True)
        config = {**s.to_dict(), "victim_sha256": job.victim_sha256}
        atomic_write_text(folder / "config.yaml", yaml.safe_dump(config, sort_keys=False))
        _pipeline("attack").train_adversary(s, folder, progress=say)
        return {"kind": "train", "key": job.key, "seconds": time.perf_counter() - t0}
    if job.kind == "fit":
        _pipeline("detect").prepare(s, Path(job.detect_root), detect)
        return {"kind": "fit", "key": job.key, "seconds": time.perf_counter() - t0}
    adversary = Path(job.adversary) if job.adversary else None
    outcome = _pipeline("attack").run_attack(s, folder, workers=1, adversary=adversary, progress=say)
    if _detects(detect, s.attack):
        result = _pipeline("detect").measure(s, outcome.records, Path(job.detect_root), detect)
        atomic_write_text(folder / "detection.json", json.dumps(result, indent=1))
    seconds = time.perf_counter() - t0
    timing = {"kind": "cell", "key": job.key, "seconds": seconds}
    atomic_write_text(folder / "timing.json", json.dumps(timing))
    return timing


def _prepared(s: AttackSettings, root: Path, workers: int = 1) -> AttackSettings:
    """The settings with their defenses and surrogate prepared (found in, or fitted into, root)."""
    return cast(AttackSettings, _pipeline("attack").prepare(s, root, workers))


def _pipeline(name: str) -> Any:
    """A pipeline module (``attack``: :mod:`attacks.runner`, ``detect``: :mod:`defenses.detect`)."""
    return registry.load(registry.PIPELINES, name)


def _detects(spec: DetectSpec, attack: str) -> bool:
    """Whether a cell of ``attack`` gets detection measures (the clean baseline is their negatives)."""
    return bool(spec.detectors) and not _attack(attack).clean


def plan(
    exp: Experiment, out: Path, seeds: int | None = None, adversaries: Path | None = None
) -> tuple[list[Cell], list[Job], list[Job]]:
    """The resolved cells and the trainings and evaluations still to do (finished ones are skipped).

    ``adversaries``: the store of trained adversaries (default ``out/adversaries``).
    """
    store = out / "adversaries" if adversaries is None else adversaries
    digests: dict[str, str] = {}
    cells: dict[str, Cell] = {}
    for cell in expand(exp, seeds):
        resolved = resolve(cell, digests)
        cells.setdefault(resolved.key, resolved)
    trainings: dict[str, Job] = {}
    stores: dict[str, str] = {}  # teacher store -> the training that labels it
    prepares: dict[str, Job] = {}
    evaluations: list[Job] = []
    detect_root = str(out / "detection")
    for name in exp.detect.detectors:
        registry.load(registry.DETECTORS, name)  # an unknown detector fails before anything runs
    for cell in cells.values():
        s = attack_settings(cell.settings)
        adversary = None
        learns = _attack(s.attack).learns
        try:
            _pipeline("attack").check(s)  # a cell that cannot run fails before anything does
        except ValueError as exc:
            raise ValueError(f"cell {cell.labels}: {exc}") from None
        if learns:
            folder = store / cell.train_key
            adversary = str(folder / "adversary.zip")
            if not Path(adversary).is_file() and cell.train_key not in trainings:
                labels = 0
                if (pending := _pipeline("attack").pending_labels(s)) is not None:
                    store_path, missing = pending  # counted for the first training of this store only
                    labels = missing if stores.setdefault(store_path, cell.train_key) == cell.train_key else 0
                trainings[cell.train_key] = Job("train", cell.train_key, s, str(folder), adversary,
                                                label=_label(cell), detect_root=detect_root, labels=labels,
                                                victim_sha256=cell.settings["victim_sha256"])  # fmt: skip
        folder = out / "cells" / cell.key
        if _pipeline("attack").needs_preparing(s) and (not (folder / "metrics.json").is_file() or learns):
            key = cache_key({**{k: cell.settings[k] for k in FIT_FIELDS}, "defenses": list(s.defenses),
                             "surrogate": s.pg == "surrogate" and [s.queries, s.epsilon]})  # fmt: skip
            label = f"the fits (detectors, surrogate) of {_label(cell)}"
            prepares.setdefault(key, Job("prepare", key, s, detect_root, label=label, detect=DetectSpec(),
                                         detect_root=detect_root))  # fmt: skip
        detects = _detects(exp.detect, s.attack)
        if not (folder / "metrics.json").is_file() or (detects and not (folder / "detection.json").is_file()):
            evaluations.append(Job("cell", cell.key, s, str(folder), adversary, _label(cell),
                                   exp.detect if detects else DetectSpec(), detect_root))  # fmt: skip
            if detects:
                fit = cache_key({k: cell.settings[k] for k in FIT_FIELDS})
                trainings.setdefault("fit-" + fit, Job("fit", fit, s, detect_root,
                                     label=f"detectors of {cell.settings['victim']}", detect=exp.detect,
                                     detect_root=detect_root))  # fmt: skip
    return list(cells.values()), [*prepares.values(), *trainings.values()], evaluations


def adopt(cells: Sequence[Cell], out: Path, store: Path, runs: Sequence[Path]) -> tuple[int, int]:
    """Bring in the finished cells and trained adversaries that other runs hold under the same keys.

    Keys hash the resolved settings (the victim's digest included), so overlapping grids (Table I's PGD
    cells against PPO and SAC are the ablation's) compute them once. Files are hard-linked where the
    filesystem allows (each is written whole by a rename, so a link never changes under either run), else
    copied; the progress log, appended to, is copied.
    Each one's origin is recorded in ``out/adopted.json`` (the report counts them apart). Returns (cells,
    adversaries) brought in.
    """
    sources = []
    for run in runs:
        if not (run / "grid.json").is_file():
            raise ValueError(f"--reuse {run}: not a benchmark run folder (no grid.json); pass a --out of one")
        if run.resolve() != out.resolve():
            sources.append((run / "cells", adversary_store(run)))
    record = out / ADOPTED
    adopted: dict[str, dict[str, str]] = {"cells": {}, "adversaries": {}}
    if record.is_file():
        adopted.update(json.loads(record.read_text()))
    counts = {"cells": 0, "adversaries": 0}
    for cell in cells:
        wanted = [("cells", out / "cells", [c for c, _ in sources], cell.key, "metrics.json")]
        if _attack(cell.settings["attack"]).learns:
            wanted.append(("adversaries", store, [a for _, a in sources], cell.train_key, "adversary.zip"))
        for kind, here, there, key, mark in wanted:
            found = [d / key for d in there if (d / key / mark).is_file()]
            if found and not (here / key / mark).is_file():  # (a store both runs share has it here too)
                _copy_folder(found[0], here / key)
                adopted[kind][key] = str(found[0].resolve())
                counts[kind] += 1
    if any(counts.values()):
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(record, json.dumps(adopted, indent=1))
    return counts["cells"], counts["adversaries"]


def _copy_folder(src: Path, dest: Path) -> None:
    """``src`` as ``dest``, whole or not at all (an unfinished ``dest`` is replaced)."""
    tmp = dest.with_name(dest.name + ".adopting")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(src, tmp, copy_function=_link_or_copy)
    shutil.rmtree(dest, ignore_errors=True)
    tmp.rename(dest)


def _link_or_copy(src: str, dest: str) -> None:
    if Path(src).name != JOB_LOG:
        try:
            os.link(src, dest)
            return
        except OSError:
            pass
    shutil.copy2(src, dest)


def _label(cell: Cell) -> str:
    return " / ".join(cell.labels.values()) + f" (replicate {cell.replicate})"


def write_grid(exp: Experiment, cells: Sequence[Cell], out: Path, seeds: int, adversaries: Path) -> None:
    """``grid.json`` and ``experiment.yaml``; a folder holding another experiment is refused."""
    open_run(out, _as_dict(exp, seeds), config_name="experiment.yaml", identity=("name",))
    grid = {
        "name": exp.name,
        "seeds": seeds,
        "adversaries": os.path.relpath(adversaries, out),
        "cells": [
            {
                "key": c.key,
                "train_key": c.train_key,
                "labels": c.labels,
                "replicate": c.replicate,
                "settings": c.settings,
            }
            for c in cells
        ],
    }
    atomic_write_text(out / "grid.json", json.dumps(grid, indent=1))


def _as_dict(exp: Experiment, seeds: int) -> dict[str, Any]:
    report = {k: list(v) if isinstance(v, tuple) else v for k, v in exp.report.__dict__.items()}
    rules = [{a: list(v) for a, v in rule.items()} for rule in exp.exclude]
    exclude = {"exclude": rules} if rules else {}
    return {"name": exp.name, "description": exp.description, "base": exp.base, "axes": exp.axes,
            "seeds": seeds, "report": report, **exclude}  # fmt: skip


def execute(
    jobs: Sequence[Job],
    workers: int,
    executor: str = "local",
    ray_address: str | None = None,
    on_done: Callable[[Job, dict[str, Any]], Iterable[Job] | None] | None = None,
) -> None:
    """Run jobs on the local process pool or on Ray; ``on_done`` runs here as each finishes, and the jobs it
    returns (those that waited for this one) run next."""

    def done(job: Job, result: dict[str, Any]) -> Iterable[Job] | None:
        return on_done(job, result) if on_done else None

    if executor == "local":
        from robustdrive.evaluation.parallel import map_parallel

        map_parallel(run_job, list(jobs), workers, done)
    elif executor == "ray":
        _execute_ray(jobs, workers, ray_address, done)
    else:
        raise ValueError(f"unknown executor {executor!r}; choose one of {', '.join(EXECUTORS)}")


def _execute_ray(
    jobs: Sequence[Job],
    workers: int,
    address: str | None,
    done: Callable[[Job, dict[str, Any]], Iterable[Job] | None],
) -> None:
    """Ray tasks, one CPU each: a local instance with ``workers`` CPUs (as many jobs in flight, the
    follow-ups first), or the cluster at ``address`` (every ready job submitted at once)."""
    try:
        import ray
    except ImportError:
        raise ValueError("the ray executor needs Ray: pip install 'robustdrive[ray]'") from None
    if not jobs:
        return
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address:
            ray.init(address=address, **kwargs)
        else:
            ray.init(num_cpus=max(1, workers), **kwargs)
    try:
        task = ray.remote(num_cpus=1)(run_job)
        queue: deque[Job] = deque(jobs)
        pending: dict[Any, Job] = {}
        limit = float("inf") if address else max(1, workers)
        while queue or pending:
            while queue and len(pending) < limit:
                job = queue.popleft()
                pending[task.remote(job)] = job
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                job = pending.pop(ref)
                queue.extendleft(reversed(list(done(job, ray.get(ref)) or ())))
    finally:
        if started:
            ray.shutdown()


def run_benchmark(
    exp: Experiment,
    out: Path,
    seeds: int | None = None,
    workers: int = 2,
    executor: str = "local",
    ray_address: str | None = None,
    progress: Callable[[str], None] | None = None,
    adversaries: Path | None = None,
    reuse: Sequence[Path] = (),
) -> list[Cell]:
    """Train the grid's adversaries, evaluate its cells, skipping what a previous run finished.

    ``adversaries``: where trained adversaries are kept (default ``out/adversaries``); experiments that
    share a store train an adversary once (e.g. table2's Γ = 5 adversary serves gamma_test's Γ_test cells).
    ``reuse``: other run folders whose finished cells and adversaries with the same keys are brought in
    (:func:`adopt`), not redone.
    """
    seeds = exp.seeds if seeds is None else seeds
    store = out / "adversaries" if adversaries is None else adversaries
    say = progress or log.info
    if reuse:
        n_cells, n_adversaries = adopt(plan(exp, out, seeds, store)[0], out, store, reuse)
        say(f"{exp.name}: brought in {n_cells} finished cells and {n_adversaries} trained adversaries "
            f"from {', '.join(map(str, reuse))}")  # fmt: skip
    cells, trainings, evaluations = plan(exp, out, seeds, store)
    write_grid(exp, cells, out, seeds, store)
    total = len(cells)
    finished = total - len(evaluations)
    fits = sum(j.kind in ("fit", "prepare") for j in trainings)
    say(f"{exp.name}: {total} cells ({finished} finished), {len(trainings) - fits} adversaries to train, "
        + (f"{fits} detector sets to fit, " if fits else "") +
        f"{len(evaluations)} cells to evaluate, executor {executor} with {workers} workers; each job's "
        f"progress: {JOB_LOG} in its folder under {store}/ or {out / 'cells'}/")  # fmt: skip
    jobs_total = len(trainings) + len(evaluations)
    cost_total = sum(j.cost for j in (*trainings, *evaluations))
    state = {"jobs": 0, "cost": 0.0, "cells": finished}
    t0 = time.perf_counter()

    def on_done(job: Job, result: dict[str, Any]) -> None:
        state["jobs"] += 1
        state["cost"] += job.cost
        if job.kind == "cell":
            state["cells"] += 1
        elapsed = time.perf_counter() - t0
        eta = elapsed * (cost_total - state["cost"]) / max(state["cost"], 1.0)
        what = {"train": "trained the adversary of", "fit": "fitted the", "prepare": "prepared",
                "cell": "evaluated"}[job.kind]  # fmt: skip
        say(f"[{state['jobs']}/{jobs_total} jobs, {state['cells']}/{total} cells] {what} {job.label} "
            f"in {result['seconds']:.0f} s; elapsed {_duration(elapsed)}, ETA {_duration(eta)}")  # fmt: skip

    # Detectors first: a defended cell's adversary trains against its fallback, which needs them fitted.
    # A victim's defenses are prepared here one after the other (their fits share its clean episodes),
    # each fit on all the workers.
    execute([j for j in trainings if j.kind == "fit"], workers, executor, ray_address, on_done)
    for job in (j for j in trainings if j.kind == "prepare"):
        t1 = time.perf_counter()
        _prepared(job.settings, Path(job.detect_root), workers)
        on_done(job, {"kind": "prepare", "key": job.key, "seconds": time.perf_counter() - t1})
    # A cell waits for its adversary's training only: it is evaluated as soon as that finishes (before the
    # trainings still queued), so an interrupted grid keeps finished cells, not only trained adversaries.
    training = [j for j in trainings if j.kind == "train"]
    trained_here = {j.adversary for j in training}
    waiting: dict[str, list[Job]] = {}
    for job in evaluations:
        if job.adversary is not None and job.adversary in trained_here:
            waiting.setdefault(job.adversary, []).append(job)

    def then(job: Job, result: dict[str, Any]) -> list[Job]:
        on_done(job, result)
        return waiting.pop(job.adversary or "", []) if job.kind == "train" else []

    ready = [j for j in evaluations if j.adversary not in trained_here]
    # Played cells (a rule, an adversary trained by an earlier run: minutes) first, for results early;
    # the oracle's searched cells (each as costly as a training) after the trainings.
    played = [j for j in ready if _attack(j.settings.attack).causal]
    searched = [j for j in ready if not _attack(j.settings.attack).causal]
    execute([*played, *training, *searched], workers, executor, ray_address, then)
    atomic_write_text(out / "benchmark.json", json.dumps(
        {"seconds": time.perf_counter() - t0, "workers": workers, "executor": executor,
         "jobs": jobs_total, "cells": total}, indent=1))  # fmt: skip
    return cells


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.1f} min"


__all__ = ["EXECUTORS", "Job", "adopt", "cache_key", "execute", "plan", "resolve", "run_benchmark", "run_job"]
