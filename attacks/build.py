"""Building an attack: its registered method, perturbation generator, victim, AdversaryEnv and adversary.

What the run (:mod:`attacks.runner`), the teacher (:mod:`attacks.teacher`) and the benchmark scripts
share to set up one attack in a process, kept apart from the runner so that both can import it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from typing import Any

import gymnasium as gym

from attacks.adversary_env import AdversaryConfig, AdversaryEnv
from attacks.methods import Attack
from robustdrive import registry
from robustdrive.attack_settings import AttackSettings


def make_generator(s: AttackSettings) -> Any:
    """The perturbation generator named by ``s.pg``, from the registry."""
    factory = registry.load(registry.PERTURBATIONS, s.pg)
    extra = {k: v for k, v in (("detector", s.detector), ("surrogate", s.surrogate), ("queries", s.queries))
             if v is not None}  # fmt: skip
    if s.pgd_restarts != 1:  # only then: generators without restarts take the flag through **_
        extra["restarts"] = s.pgd_restarts
    generator = factory(epsilon=s.epsilon, steps=s.pgd_steps, **extra)
    if getattr(generator, "restarts", 1) != s.pgd_restarts:
        raise ValueError(f"--pgd-restarts needs a generator with a random start (pgd, pgd-stealth); "
                         f"--pg {s.pg} has none")  # fmt: skip
    return generator


def make_attack(name: str) -> Attack:
    """The registered attack ``name``."""
    cls = registry.load(registry.ATTACKS, name)
    attack: Attack = cls()
    return attack


def load_attack_victim(spec: str, env: Any) -> Any:
    """A victim checkpoint / ``zoo:NAME``, or a scripted ``driver:NAME[:key=value,...]`` reading the
    observation."""
    from robustdrive.envs.drivers import parse_driver
    from robustdrive.victims import DRIVER_PREFIX, check_spaces, load_victim

    if spec.startswith(DRIVER_PREFIX):
        return parse_driver(spec[len(DRIVER_PREFIX) :])
    victim = load_victim(spec)
    check_spaces(victim, env, spec)
    return victim


def make_adversary_env(s: AttackSettings, attack: Attack, config: AdversaryConfig) -> AdversaryEnv:
    """The driving env, the frozen victim and the generator, wrapped for the adversary."""
    import robustdrive  # noqa: F401  (registers the env ids in a worker)

    if s.env is None:
        raise ValueError("the attack settings name no env; pass --env or let the CLI infer it")
    env = gym.make(s.env, scenario=s.scenario)
    try:
        victim = load_attack_victim(s.victim, env)
    except (ValueError, FileNotFoundError):
        env.close()
        raise
    generator = make_generator(s) if attack.perturbs and config.mode == "perturb" else None
    black_box = getattr(generator, "black_box", False)
    if generator is not None and not black_box and not hasattr(victim, "action_tensor"):
        env.close()
        raise ValueError(
            f"{s.victim} has no differentiable action, so {s.pg} cannot perturb it; attack it black-box "
            "(--pg query or surrogate), with --force (the lure is executed) or --attack action-modification"
        )
    defended = None
    if s.defenses:
        from robustdrive import defense

        try:
            defended = defense.build(victim, s.defenses, env.unwrapped)
        except (ValueError, FileNotFoundError):
            env.close()
            raise
    if s.through_defense:
        if not s.defenses:
            env.close()
            raise ValueError("--through-defense attacks the defended system; add a --defense")
        config = dataclasses.replace(config, through_defense=True)
    return AdversaryEnv(env.unwrapped, victim, generator, config, defended)


def worker_threads() -> None:
    """One torch (and OpenMP) thread in a process that steps envs: more cost ≈ 9× on 2 cores
    (SUMO-NOTES, "Torch threads in parallel env processes")."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)


def load_adversary(path: str | None, env: AdversaryEnv) -> Any:
    """A trained adversary (loaded safely, like a victim: a PPO policy, or the ``trees`` learner's arrays)
    whose spaces must match this AdversaryEnv's."""
    if path is None:
        return None
    from attacks.trees import TreeAdversary, is_tree_adversary
    from robustdrive.victims import load_victim

    adversary = TreeAdversary.load(path) if is_tree_adversary(path) else load_victim(path)
    for what, theirs, ours in (("observation", adversary.observation_space, env.observation_space),
                               ("action", adversary.action_space, env.action_space)):  # fmt: skip
        if theirs.shape != ours.shape:
            raise ValueError(
                f"adversary {path} expects {what}s of shape {theirs.shape} but this attack's AdversaryEnv "
                f"has {ours.shape}: it was trained against another victim, env or --plain-obs setting"
            )
    return adversary


def weights_digest(model: Any) -> str:
    """16 hex digits of an SB3 model's policy weights (or a tree adversary's trees): names what was labelled
    or measured on this very policy, so an interrupted run that retrains the same one resumes it, and one
    that does not starts over."""
    if hasattr(model, "digest"):  # attacks.trees.TreeAdversary
        return str(model.digest())
    weights = b"".join(v.detach().cpu().numpy().tobytes() for v in model.policy.state_dict().values())
    return hashlib.sha256(weights).hexdigest()[:16]
