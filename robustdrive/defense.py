"""Runtime defenses: what sits between the observation the victim receives and the action the ego executes.

A defense sees, step by step, the observation that reached the car (s_t, or s_t + δ_t under attack) and
the action the ego then executed, and may do two things before the victim acts:

- **transform** the observation the next stage sees (a repair onto the kinematically consistent set, a
  smoothing filter), and
- **override** the action: execute a fallback instead of the victim's choice (on a detector's alarm).

Defenses chain, sensor first: ``--defense repair --defense fallback`` repairs, then the fallback's
detector watches the repaired stream. :class:`DefendedPolicy` runs a chain in front of a victim and is
itself a stateful policy for one episode; the attacked step (:class:`attacks.attacker.Attacker`) drives
it, so every attack, ``detect`` and the benchmark take a defended system unchanged. The implementations
live in ``defenses/`` and are found through the ``robustdrive.defenses`` entry points, as a user's own
would be.

A defense is named on the command line as ``NAME`` or ``NAME:KEY=VALUE,KEY=VALUE`` (values read as YAML),
e.g. ``fallback:detector=dynamics,action=predict``.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import yaml

from robustdrive import registry

#: A transformed observation that moved by more than this (max abs) counts as an intervention.
CHANGED = 1e-6


@dataclass(frozen=True)
class DefenseSpec:
    """One defense of a chain: its registered name and options, as written ``NAME:KEY=VALUE,...``."""

    name: str
    options: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def parse(cls, text: str) -> DefenseSpec:
        """``"fallback:detector=physics,action=brake"`` → DefenseSpec('fallback', {...})."""
        name, _, rest = str(text).partition(":")
        options: dict[str, Any] = {}
        for pair in filter(None, rest.split(",")):
            key, sep, value = pair.partition("=")
            if not sep or not key.strip():
                raise ValueError(
                    f"defense {text!r}: options are KEY=VALUE pairs after the name, e.g. "
                    "fallback:detector=physics,action=brake"
                )
            options[key.strip()] = yaml.safe_load(value)
        if not name.strip():
            raise ValueError(f"defense {text!r} has no name; registered: {', '.join(defense_names())}")
        return cls(name.strip(), options)

    def __str__(self) -> str:
        return self.name + "".join(
            (":" if i == 0 else ",") + f"{k}={v}" for i, (k, v) in enumerate(sorted(self.options.items()))
        )

    @property
    def label(self) -> str:
        """A short name for folders: the name and its option values (a prepared file left out)."""
        values = [str(v) for k, v in sorted(self.options.items()) if k not in FILE_OPTIONS]
        return "-".join([self.name, *values])


#: Options that hold what :meth:`Defense.prepare` computed (fitted files): not part of a defense's identity.
FILE_OPTIONS = frozenset({"file", "model_file"})


class Defense:
    """Base class: one stage of a defended system, stateful within an episode.

    ``transform`` and ``override`` must not change the defense's state (the attacked step asks about the
    clean observation too, to tell the adversary the defended system's clean action); ``commit`` is
    called once a step with what this stage received and what the ego executed.
    """

    name: ClassVar[str] = ""
    #: Option name -> default; anything else given is refused.
    defaults: ClassVar[dict[str, Any]] = {}

    def __init__(self, env: Any, **options: Any) -> None:
        self.check(options)
        self.env = env
        self.options = {**self.defaults, **options}

    @classmethod
    def check(cls, options: dict[str, Any]) -> None:
        """Refuse unknown options, naming the valid ones (subclasses also check the values)."""
        unknown = sorted(set(options) - set(cls.defaults) - FILE_OPTIONS)
        if unknown:
            raise ValueError(
                f"defense {cls.name!r} has no option(s) {unknown}; valid: {sorted(cls.defaults) or 'none'}"
            )

    @classmethod
    def prepare(cls, spec: DefenseSpec, settings: Any, root: Path, workers: int = 1,
                progress: Callable[[str], None] | None = None) -> DefenseSpec:  # fmt: skip
        """The spec with whatever the defense must fit for this victim (a detector) done and named in it."""
        return spec

    def reset(self) -> None:
        """A new episode."""

    def transform(self, obs: np.ndarray) -> np.ndarray:
        """What the next stage sees instead of ``obs`` (the identity by default)."""
        return obs

    def override(self, obs: np.ndarray, act: Callable[[np.ndarray], np.ndarray]) -> np.ndarray | None:
        """An action to execute instead of the victim's, or ``None`` (the default); ``act`` is the
        victim's policy (e.g. to act on a predicted observation)."""
        return None

    def commit(self, obs: np.ndarray, executed: np.ndarray) -> None:
        """Remember this step: ``obs`` as this stage received it, ``executed`` the ego's action."""


@dataclass(frozen=True)
class Verdict:
    """What a defended system does with one received observation."""

    action: np.ndarray
    #: A stage changed the observation or replaced the action.
    intervened: bool
    #: The observation each stage received (the first: the received one).
    inputs: tuple[np.ndarray, ...]


class DefendedPolicy:
    """A victim behind a chain of defenses; a stateful policy within an episode (``reset`` starts one).

    ``decide`` is free of side effects, ``commit`` advances the defenses; ``act`` does both, for use
    as a plain policy (``robustdrive evaluate --defense``).
    """

    def __init__(self, victim: Any, defenses: Sequence[Defense]) -> None:
        self.victim = victim
        self.defenses = list(defenses)
        self.observation_space = victim.observation_space
        self.action_space = victim.action_space

    def reset(self) -> None:
        """A new episode for every stage."""
        for d in self.defenses:
            d.reset()

    def _transformed(self, received: np.ndarray) -> list[np.ndarray]:
        """The observation each stage receives, and last what the victim acts on."""
        inputs = [np.asarray(received, dtype=np.float32)]
        for d in self.defenses:
            inputs.append(np.asarray(d.transform(inputs[-1]), dtype=np.float32))
        return inputs

    def seen(self, received: np.ndarray) -> np.ndarray:
        """What the victim acts on after every transforming stage (no state changes)."""
        return self._transformed(received)[-1]

    def decide(self, received: np.ndarray) -> Verdict:
        """The action the ego executes for ``received`` (no state changes)."""
        inputs = self._transformed(received)
        obs = inputs[-1]
        changed = any(
            bool(np.max(np.abs(b - a), initial=0.0) > CHANGED) for a, b in itertools.pairwise(inputs)
        )
        for d, seen in zip(self.defenses, inputs, strict=False):
            action = d.override(seen, self.victim.act)
            if action is not None:
                return Verdict(np.asarray(action, dtype=np.float32).reshape(-1), True, tuple(inputs[:-1]))
        action = np.asarray(self.victim.act(obs), dtype=np.float32).reshape(-1)
        return Verdict(action, changed, tuple(inputs[:-1]))

    def commit(self, verdict: Verdict, executed: np.ndarray) -> None:
        """Tell every stage what it received and what the ego executed."""
        act = np.asarray(executed, dtype=np.float32).reshape(-1)
        for d, seen in zip(self.defenses, verdict.inputs, strict=True):
            d.commit(seen, act)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Decide and commit: the defended system as a plain policy."""
        verdict = self.decide(obs)
        self.commit(verdict, verdict.action)
        return verdict.action


def defense_names() -> list[str]:
    """The registered runtime defenses."""
    return registry.names(registry.DEFENSES)


def specs(texts: Sequence[str]) -> list[DefenseSpec]:
    """Parsed and checked specs (an unknown name or option fails here, before anything runs)."""
    out = []
    for text in texts:
        spec = DefenseSpec.parse(text)
        registry.load(registry.DEFENSES, spec.name).check(spec.options)
        out.append(spec)
    return out


def build(victim: Any, texts: Sequence[str], env: Any) -> DefendedPolicy:
    """``victim`` behind the defenses named in ``texts`` (prepared: fitted files named), for ``env``."""
    stages = []
    for spec in specs(texts):
        cls = registry.load(registry.DEFENSES, spec.name)
        stages.append(cls(env, **spec.options))
    return DefendedPolicy(victim, stages)


def prepare(texts: Sequence[str], settings: Any, root: Path, workers: int = 1,
            progress: Callable[[str], None] | None = None) -> tuple[str, ...]:  # fmt: skip
    """Each defense prepared for ``settings``' victim (fitted detectors found in or fitted into ``root``)."""
    out = []
    for spec in specs(texts):
        cls = registry.load(registry.DEFENSES, spec.name)
        out.append(str(cls.prepare(spec, settings, root, workers, progress)))
    return tuple(out)


#: ``detector: fallback`` in attack settings: the detector-aware generator evades the fitted detector that
#: the defended system's own ``fallback`` raises its alarms with.
OWN_DETECTOR = "fallback"


def prepared(settings: Any, root: Path, workers: int = 1,
             progress: Callable[[str], None] | None = None) -> Any:  # fmt: skip
    """``settings`` (:class:`robustdrive.attack_settings.AttackSettings`) with its defenses prepared and
    ``detector: fallback`` resolved to the fallback's fitted file."""
    if not settings.defenses:
        if settings.detector == OWN_DETECTOR:
            raise ValueError("detector: fallback evades the defended system's fallback; add one (--defense)")
        return settings
    texts = prepare(settings.defenses, settings, root, workers, progress)
    detector = settings.detector
    if detector == OWN_DETECTOR:
        files = [s.options["file"] for s in specs(texts) if s.name == "fallback"]
        if not files:
            raise ValueError(f"detector: fallback needs a fallback among the defenses, got {list(texts)}")
        detector = files[0]
    return replace(settings, defenses=texts, detector=detector)


def label(texts: Sequence[str]) -> str:
    """The chain's short name for folders (``repair+fallback-brake-physics``)."""
    return "+".join(DefenseSpec.parse(t).label for t in texts)


__all__ = ["DefendedPolicy", "Defense", "DefenseSpec", "Verdict", "build", "label", "prepare", "specs"]
