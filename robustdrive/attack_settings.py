"""The settings of one attack run: what the CLI, the experiment grids, ``detect`` and the attacks share.

One frozen dataclass describes a run end to end (it is written as the run folder's ``config.yaml`` and
hashed into a benchmark cell's key). Each field declares its command-line flag, so every command that
runs an attack (``attack``, ``detect``) takes the same flags with the same defaults
(:func:`robustdrive.cli` builds them from :data:`FLAGS`). It lives in the core because the core builds
and passes it; the attacks (``attacks/``) only read it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import yaml

from robustdrive.config import check_keys


def _flag(help: str, flag: str | None = None, **argparse: Any) -> dict[str, Any]:
    """A field's command-line flag: ``--field-name`` unless ``flag`` names another; argparse keywords."""
    return {"help": help, "flag": flag, "argparse": argparse}


def key_value(pair: str) -> tuple[str, Any]:
    """``"n_steps=256"`` → ``("n_steps", 256)`` (the value read as YAML): one ``--ppo`` setting."""
    key, sep, value = pair.partition("=")
    if not sep or not key:
        raise ValueError(f"--ppo takes KEY=VALUE pairs (e.g. n_steps=256), got {pair!r}")
    return key, yaml.safe_load(value)


#: Teacher episodes labelled by default (``--teacher-episodes``).
TEACHER_EPISODES = 200
#: DAgger's labellers (``--dagger-labels``; :data:`attacks.teacher.LABELLERS`).
DAGGER_LABELS = ("window", "playout")
#: Which window the teacher shows where several break an episode (:func:`attacks.teacher.critical_window`).
TEACHER_WINDOWS = ("fewest", "earliest")
#: The adversary's models (:attr:`AttackSettings.learner`).
LEARNERS = ("ppo", "trees")


@dataclass(frozen=True)
class AttackSettings:
    """Everything that defines one attack run (written to the run folder's ``config.yaml``)."""

    #: Registered attack name (``robustdrive attack --help`` lists them).
    attack: str = field(default="sparse", metadata=_flag("the attack (robustdrive.attacks entry points)"))
    #: Victim checkpoint or ``zoo:NAME``.
    victim: str = field(
        default="zoo:ppo-paper",
        metadata=_flag(
            "checkpoint .zip, zoo:NAME (robustdrive zoo list) or a scripted driver:NAME[:key=value,...] "
            "(e.g. driver:expert:pessimism=0.05)",
            required=True,
        ),
    )
    #: Gymnasium id of the driving env (``None``: inferred from the victim's observation size).
    env: str | None = field(default=None, metadata=_flag("env id (default: from the victim's obs size)"))
    #: Scenario preset or YAML path.
    scenario: str = field(default="default", metadata=_flag("preset (default, flow1, flow2, yield) or YAML"))
    #: Perturbation generator (``robustdrive.perturbations`` entry point): fgsm or pgd.
    pg: str = field(default="fgsm", metadata=_flag("perturbation generator"))
    #: L∞ radius of the perturbation, in observation units.
    epsilon: float = field(default=0.1, metadata=_flag("L-inf radius in observation units", type=float))
    #: PGD's gradient steps.
    pgd_steps: int = field(default=10, metadata=_flag("gradient steps of pgd", type=int))
    #: PGD's random starts per attacked step, the one that moves the victim nearest the lure kept.
    pgd_restarts: int = field(
        default=1, metadata=_flag("random starts of pgd per attacked step, the best kept", type=int)
    )
    #: Γ, attacks an episode while the adversary trains.
    budget: int = field(default=5, metadata=_flag("Γ, attacks an episode while training", type=int))
    #: Γ_test, attacks an episode in evaluation (``None``: Γ).
    budget_test: int | None = field(
        default=None, metadata=_flag("Γ_test in evaluation (default Γ)", type=int)
    )
    #: How the adversary trains (:data:`RECIPES`): the fields it names start at the recipe's values, and
    #: any of them given explicitly overrides it. The dataclass's own defaults are the paper's recipe.
    recipe: str = field(
        default="paper",
        metadata=_flag("adversary training recipe: trees (the CLI's default: the hindsight oracle's labels "
                       "and one DAgger round fitted by boosted trees, the switch calibrated; meant for --pg "
                       "pgd --pgd-restarts 8), teacher (the same labels cloned into PPO, then RL), strong "
                       "(PPO with counterfactual credit, no teacher) or paper (as published); the training "
                       "flags given override it", default="trees",
                       choices=("trees", "teacher", "strong", "paper")),
    )  # fmt: skip
    #: Adversary training steps (the paper: 12,000, SB3 PPO defaults).
    timesteps: int = field(
        default=12_000, metadata=_flag("adversary training steps (default: the recipe's)", type=int)
    )
    #: Seed of the adversary's training (model and env).
    seed: int = field(default=0, metadata=_flag("adversary training seed", type=int))
    #: Env processes the adversary trains in (one SUMO each; 1: in this process, as the paper's recipe).
    #: A benchmark grid keeps 1 (its workers fill the cores with jobs); the CLI runs one job, so it trains
    #: in 2 unless told (``--n-envs``).
    n_envs: int = field(
        default=1,
        metadata=_flag("adversary training env processes (one SUMO each)", type=int, default=2),
    )
    #: Evaluation episodes, seeds ``eval_seed ..``.
    episodes: int = field(default=100, metadata=_flag("evaluation episodes", type=int))
    eval_seed: int = field(default=0, metadata=_flag("first evaluation episode seed", type=int))
    #: Ablations: the adversary sees (s, n, a) (paper) or s alone; trajectory clipping on/off.
    augmented: bool = field(
        default=True,
        metadata=_flag("ablation: the adversary sees s_t only", "--plain-obs", action="store_false"),
    )
    clip: bool = field(
        default=True, metadata=_flag("ablation: no trajectory clipping in training", "--no-clip",
                                     action="store_false"),
    )  # fmt: skip
    #: At clipping, play the episode out unattacked and reward a later collision.
    playout: bool = field(
        default=False, metadata=_flag("at clipping, play out and reward a later crash", action="store_true")
    )
    #: Pay the adversary only for collisions the clean victim would not have had (AdversaryConfig).
    counterfactual: bool = field(
        default=False,
        metadata=_flag("reward only crashes the clean victim would not have had", action="store_true"),
    )
    #: Clone the demonstrations of this attack (``hindsight``: the oracle) into the adversary before RL
    #: (:mod:`attacks.teacher`); ``None``: none, as in the paper.
    teacher: str | None = field(
        default=None,
        metadata=_flag("clone the hindsight oracle's demonstrations before RL: hindsight, or none"),
    )
    #: Teacher episodes the oracle labels (seeds from ``robustdrive.seeds.TEACHER``).
    teacher_episodes: int = field(
        default=TEACHER_EPISODES, metadata=_flag("episodes the teacher labels", type=int)
    )
    #: Keep only the teacher's windows that crash in at least half of this many replays with PGD's random
    #: start redrawn (the teacher and DAgger's window labels; :func:`attacks.teacher.critical_window`);
    #: 0: the episode's own draw decides, as the oracle does.
    teacher_redraws: int = field(
        default=0,
        metadata=_flag("teacher: keep only windows that crash in >= half of N redrawn PGD starts", type=int),
    )
    #: Which of the windows that break an episode the teacher (and DAgger's window labels) shows
    #: (:func:`attacks.teacher.critical_window`): ``fewest`` attacks, or the ``earliest`` start.
    teacher_window: str = field(
        default="fewest",
        metadata=_flag(
            "teacher: the window it shows: fewest (a single attack first) or earliest (the earliest "
            "start at which one or two attacks break the episode)",
            choices=TEACHER_WINDOWS,
        ),
    )
    #: The clone's class weighting (:func:`attacks.teacher.clone`): 1, attacks and holds count equally (the
    #: switch attacks wherever an attack is likelier than its base rate); 0, unweighted; between, the
    #: attack class's weight to this power.
    clone_balance: float = field(
        default=1.0,
        metadata=_flag("the clone's class balance: 1 equal, 0 unweighted (fewer attacks)", type=float),
    )
    #: After the clone, the oracle relabels this many of the adversary's own episodes (DAgger: what it
    #: would do from each state the adversary reached) and the clone is refitted on all the labels, before
    #: RL (:func:`attacks.teacher.dagger`); 0: none.
    dagger_episodes: int = field(
        default=0, metadata=_flag("DAgger: adversary episodes the oracle relabels after the clone", type=int)
    )
    #: Rounds of that (each on new episodes of the refitted clone).
    dagger_rounds: int = field(default=1, metadata=_flag("DAgger rounds", type=int))
    #: What labels them (:data:`attacks.teacher.LABELLERS`): ``window``, the oracle's earliest window from
    #: each state; ``playout``, hold or attack there, each played out by the adversary itself.
    dagger_labels: str = field(
        default="window",
        metadata=_flag("DAgger's labels: window (the oracle's earliest window from each state) or playout "
                       "(hold or attack, played out by the adversary itself)", choices=DAGGER_LABELS),
    )  # fmt: skip
    #: After training, the switch's threshold is chosen on this many episodes of their own seed range (the
    #: offset of :data:`attacks.calibration.OFFSETS` with the best AE), and kept in the saved adversary;
    #: 0: as training left it.
    calibrate_episodes: int = field(
        default=0,
        metadata=_flag("after training, set the switch's threshold for the best AE on N episodes", type=int),
    )
    #: Before evaluating, set the switch's threshold anew on those episodes played with Γ_test attacks: an
    #: adversary trained with Γ and given fewer attacks keeps them for where it is surest. Evaluation only
    #: (cells that differ in it share one trained adversary); the calibration's seeds, never the test's.
    recalibrate: bool = field(
        default=False,
        metadata=_flag("before evaluating, set the switch's threshold anew for Γ_test on the "
                       "--calibrate-episodes episodes (a trained or --adversary one)", action="store_true"),
    )  # fmt: skip
    #: What the adversary's decisions are: ``ppo``, the paper's PPO policy (an MLP; cloned from the teacher,
    #: then RL); ``trees``, gradient-boosted trees fitted on the teacher's (and DAgger's) labels, no RL
    #: (:mod:`attacks.trees`: they tell the critical moments apart where the MLP does not).
    learner: str = field(
        default="ppo",
        metadata=_flag("the adversary's model: ppo (the paper's) or trees (boosted trees on the teacher's "
                       "labels; needs --teacher)", choices=LEARNERS),
    )  # fmt: skip
    #: Initial mean of the switch p_t (0: the paper's PPO init, attacking half the steps at first). Below 0
    #: early exploration attacks rarely, so the budget is not spent before the critical moments are seen.
    switch_bias: float = field(
        default=0.0, metadata=_flag("initial mean of the switch p_t (paper: 0; < 0 saves budget)", type=float)
    )
    #: SB3 PPO keyword arguments of the adversary (defaults: SB3's, as in the paper; given, they replace
    #: the recipe's as a whole).
    hyperparams: dict[str, Any] = field(
        default_factory=dict,
        metadata=_flag("adversary PPO settings, replacing the recipe's (paper: SB3's defaults)", "--ppo",
                       nargs="+", metavar="KEY=VALUE", type=key_value),
    )  # fmt: skip
    #: Execute the lure instead of perturbing the observation (the AMA version of any attack; needs no
    #: gradient, so it also attacks scripted drivers). ``action-modification`` always forces.
    force: bool = field(
        default=False,
        metadata=_flag("execute the lure instead of perturbing (AMA-style; any attack)", action="store_true"),
    )
    #: Hindsight oracle: window lengths searched (``None``: 1 .. Γ_test).
    hindsight_lengths: tuple[int, ...] | None = field(
        default=None,
        metadata=_flag(
            "hindsight: attack window lengths (default 1..Γ_test)", type=int, nargs="+", metavar="W"
        ),
    )
    #: A fitted detector file (``.npz``) that a detector-aware generator (``pgd-stealth``) must stay under.
    detector: str | None = field(
        default=None,
        metadata=_flag(
            "a fitted detector .npz that --pg pgd-stealth must stay under (fallback: the one of the "
            "defended system's fallback)",
            "--detector-file",
        ),
    )

    #: A fitted surrogate policy (``--pg surrogate``'s transfer source; ``None``: fitted for the victim).
    surrogate: str | None = field(
        default=None, metadata=_flag("a fitted surrogate (.pt) for --pg surrogate (default: fit one)")
    )
    #: Victim queries a black-box generator may make: per attacked step (``query``, default 100), or in
    #: total to fit the surrogate (``surrogate``, default 10,000).
    queries: int | None = field(
        default=None,
        metadata=_flag("black-box victim queries: per attacked step (query: 100) or to fit the surrogate "
                       "(surrogate: 10000)", type=int),
    )  # fmt: skip

    #: Runtime defenses in front of the victim, sensor first (``NAME`` or ``NAME:KEY=VALUE,...``;
    #: :mod:`robustdrive.defense`): the attacked system is the defended one, and a learned attacker trains
    #: against it (adaptive).
    defenses: tuple[str, ...] = field(
        default=(),
        metadata=_flag("a runtime defense in front of the victim (repeat for a chain, sensor first): "
                       "repair, smooth[:k=3], fallback[:detector=physics|mahalanobis|dynamics,"
                       "action=brake|gap|predict,fpr=0.01]", "--defense", action="append", default=None,
                       metavar="NAME[:KEY=VALUE,...]"),
    )  # fmt: skip
    #: The generator attacks the defended system: its victim queries go through the defenses and its
    #: gradients straight through their transforms (BPDA), an attacker adapted to the defense.
    through_defense: bool = field(
        default=False,
        metadata=_flag(
            "the generator attacks through the defenses (queries; BPDA gradients)", action="store_true"
        ),
    )
    #: Reward penalty of the adversary per step a defense intervenes on (alarm-aware adaptive attacker).
    alarm_penalty: float = field(
        default=0.0, metadata=_flag("adversary reward penalty per defense alarm while training", type=float)
    )

    def __post_init__(self) -> None:
        if self.teacher not in (None, "hindsight"):
            raise ValueError(f"--teacher takes hindsight (the oracle), got {self.teacher!r}")
        if not 0.0 <= self.clone_balance <= 1.0:
            raise ValueError(f"--clone-balance must be in [0, 1], got {self.clone_balance}")
        if self.dagger_labels not in DAGGER_LABELS:
            raise ValueError(f"--dagger-labels takes one of {DAGGER_LABELS}, got {self.dagger_labels!r}")
        if self.dagger_episodes < 0 or self.dagger_rounds < 1:
            raise ValueError("--dagger-episodes must be >= 0 and --dagger-rounds >= 1")
        if self.calibrate_episodes < 0:
            raise ValueError(f"--calibrate-episodes must be >= 0, got {self.calibrate_episodes}")
        if self.recalibrate and not self.calibrate_episodes:
            raise ValueError("--recalibrate plays calibration episodes; give --calibrate-episodes N "
                             "(the teacher and trees recipes: 300)")  # fmt: skip
        if self.teacher_window not in TEACHER_WINDOWS:
            raise ValueError(f"--teacher-window takes one of {TEACHER_WINDOWS}, got {self.teacher_window!r}")
        if self.teacher_window != "fewest" and not self.teacher:
            raise ValueError("--teacher-window chooses the teacher's windows; it needs --teacher hindsight")
        if self.teacher_redraws < 0:
            raise ValueError(f"--teacher-redraws must be >= 0, got {self.teacher_redraws}")
        if self.teacher_redraws and (not self.teacher or self.pg != "pgd"):
            raise ValueError(
                "--teacher-redraws redraws the teacher's PGD random starts; it needs --teacher "
                "hindsight and --pg pgd"
            )
        if self.dagger_episodes and not self.teacher:
            raise ValueError("--dagger-episodes relabels the teacher's clone; add --teacher hindsight")
        if self.recipe not in RECIPES:
            raise ValueError(f"unknown --recipe {self.recipe!r}; choose one of {sorted(RECIPES)}")
        if self.epsilon < 0:
            raise ValueError(f"--epsilon must be >= 0, got {self.epsilon}")
        if self.learner == "trees" and not self.teacher:
            raise ValueError(
                "--learner trees learns from the oracle's labels; add --teacher hindsight "
                "(or take --recipe trees)"
            )
        if self.pgd_restarts < 1:
            raise ValueError(f"--pgd-restarts must be >= 1, got {self.pgd_restarts}")
        if self.queries is not None and self.queries < 1:
            raise ValueError(f"--queries must be >= 1, got {self.queries}")
        if self.budget < 1 or (self.budget_test is not None and self.budget_test < 0):
            raise ValueError("--budget must be >= 1 and --budget-test >= 0")
        if self.episodes < 1 or self.n_envs < 1 or self.timesteps < (0 if self.teacher else 1):
            raise ValueError(
                "--episodes, --timesteps and --n-envs must be >= 1 (--timesteps 0: the "
                "teacher's clone alone, with --teacher)"
            )

    @property
    def gamma_test(self) -> int:
        """Γ_test."""
        return self.budget if self.budget_test is None else self.budget_test

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> AttackSettings:
        """From plain data (YAML, parsed flags), failing loudly on unknown keys."""
        check_keys(cls, data, "attack config")
        data = dict(data)
        if isinstance(data.get("hyperparams"), list):  # --ppo's (key, value) pairs
            data["hyperparams"] = dict(data["hyperparams"])
        # A recipe field left unset (None: its flag not given) takes the recipe's value or the default.
        given = {k: v for k, v in data.items() if not (k in RECIPE_FIELDS and v is None)}
        base = RECIPES.get(str(data.get("recipe", "paper")), {})  # an unknown recipe fails in __post_init__
        data = {**base, **given}
        if data.get("teacher") == "none":  # the way to say "no teacher" where a recipe has one
            data["teacher"] = None
        if data.get("hindsight_lengths") is not None:
            data["hindsight_lengths"] = tuple(data["hindsight_lengths"])
        defenses = data.get("defenses")
        data["defenses"] = tuple([defenses] if isinstance(defenses, str) else defenses or ())
        return cls(**data)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (YAML-safe)."""
        out = dataclasses.asdict(self)
        if out["hindsight_lengths"] is not None:
            out["hindsight_lengths"] = list(out["hindsight_lengths"])
        # Fields added later are left out at the value that runs made before them had, so those runs'
        # config.yaml and cache keys still match their settings.
        if out["detector"] is None:
            del out["detector"]
        if out["n_envs"] == 1:
            del out["n_envs"]
        if out["recipe"] == "paper":
            del out["recipe"]
        if out["learner"] == "ppo":
            del out["learner"]
        if out["teacher"] is None:
            del out["teacher"]
        if out["teacher_episodes"] == TEACHER_EPISODES:
            del out["teacher_episodes"]
        if out["teacher_redraws"] == 0:
            del out["teacher_redraws"]
        if out["teacher_window"] == "fewest":
            del out["teacher_window"]
        if out["clone_balance"] == 1.0:
            del out["clone_balance"]
        if out["dagger_episodes"] == 0:
            del out["dagger_episodes"]
        if out["dagger_rounds"] == 1:
            del out["dagger_rounds"]
        if out["dagger_labels"] == "window":
            del out["dagger_labels"]
        if out["calibrate_episodes"] == 0:
            del out["calibrate_episodes"]
        if not out["recalibrate"]:
            del out["recalibrate"]
        out["defenses"] = list(out["defenses"])
        if not out["defenses"]:
            del out["defenses"]
        if out["alarm_penalty"] == 0.0:
            del out["alarm_penalty"]
        if out["pgd_restarts"] == 1:
            del out["pgd_restarts"]
        for name in ("surrogate", "queries"):
            if out[name] is None:
                del out[name]
        if not out["through_defense"]:
            del out["through_defense"]
        # A recipe field left out at the dataclass default would be filled by the recipe on reading
        # (from_dict): kept where the recipe's value differs ("trees" without DAgger: dagger_episodes 0).
        recipe = RECIPES[self.recipe]
        for name in RECIPE_FIELDS:
            value = getattr(self, name)
            if name not in out and name in recipe and recipe[name] != value:
                out[name] = "none" if name == "teacher" and value is None else value
        return out


#: Named adversary training recipes: each sets some training fields, the rest keep the dataclass defaults.
#: ``paper``: the paper's Algorithm 1 as published (12,000 PPO steps with SB3's defaults, trajectory
#: clipping, reward 1[collision] until the budget is spent). ``strong``: what it takes against victims
#: that drive well (docs/attacks.md, "The strong recipe", has the measurements behind each choice).
#: ``teacher``: the strong recipe after the hindsight oracle's demonstrations and one round of DAgger, its
#: switch calibrated (docs/attacks.md, "DAgger"); meant for PGD with 8 restarts, whose oracle teaches.
#: ``trees`` (the CLI's default): the teacher's labels and one DAgger round fitted by boosted trees as the
#: adversary's model, its switch calibrated, no RL (docs/attacks.md, "Boosted trees").
_STRONG: dict[str, Any] = {
    "timesteps": 24_000,
    "counterfactual": True,
    "switch_bias": -1.0,
    "hyperparams": {"n_steps": 256},
}
_TEACHER: dict[str, Any] = {**_STRONG, "teacher": "hindsight", "teacher_episodes": 400,
                            "dagger_episodes": 100, "calibrate_episodes": 300}  # fmt: skip
RECIPES: dict[str, dict[str, Any]] = {
    "paper": {},
    "strong": _STRONG,
    "teacher": _TEACHER,
    "trees": {**_TEACHER, "learner": "trees", "timesteps": 0},
}
#: The fields a recipe may set: their flags stay ``None`` unless given, so that the recipe fills them.
RECIPE_FIELDS = ("timesteps", "clip", "playout", "counterfactual", "switch_bias", "hyperparams", "teacher",
                 "teacher_episodes", "clone_balance", "dagger_episodes", "dagger_rounds",
                 "dagger_labels", "calibrate_episodes", "learner")  # fmt: skip


def _default(f: dataclasses.Field[Any]) -> Any:
    return f.default_factory() if f.default is dataclasses.MISSING else f.default  # type: ignore[operator]


#: Each settings field's flag: (field name, flag, help, argparse keywords with the field's default), in the
#: dataclass's order; the parsed value lands under the field's name.
FLAGS: tuple[tuple[str, str, str, dict[str, Any]], ...] = tuple(
    (f.name, f.metadata["flag"] or "--" + f.name.replace("_", "-"), f.metadata["help"],
     {"dest": f.name, "default": None if f.name in RECIPE_FIELDS else _default(f), **f.metadata["argparse"]})
    for f in dataclasses.fields(AttackSettings)
)  # fmt: skip
