"""Does the learned lure matter, or does the switch do all the work? A trained adversary re-evaluated
with its lure replaced, on the same seeded episodes.

The sparse adversary decides *when* (p_t) and *which lure* (a'_t). This script keeps its switch and
replaces a'_t by (a) its sign (the corners the oracle searches), (b) +1 always (the `timed` rule's lure),
(c) −1 always, and tests each against the learned lure episode by episode (McNemar's test).

    python bench/lure_ablation.py RUN_DIR [--workers 2]

``RUN_DIR``: a learned attack's run folder (``config.yaml``, ``adversary.zip``).
"""

from __future__ import annotations

import argparse
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import yaml

VARIANTS = ("learned", "sign", "+1", "-1")


class _Lure:
    """The adversary's switch with another lure."""

    def __init__(self, policy: Any, variant: str) -> None:
        self.policy, self.variant = policy, variant

    def reset(self, seed: int) -> None:
        self.policy.reset(seed)

    def decide(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        out = np.array(self.policy.decide(obs, info), dtype=np.float32)
        if self.variant == "sign":
            out[1:] = np.where(out[1:] >= 0, 1.0, -1.0)
        elif self.variant in ("+1", "-1"):
            out[1:] = float(self.variant)
        return out


def _chunk(settings: dict[str, Any], adversary: str, variant: str, chunk: range) -> list[Any]:
    from attacks.build import load_adversary, make_adversary_env, make_attack, worker_threads
    from robustdrive.attack_settings import AttackSettings

    worker_threads()
    s = AttackSettings.from_dict(settings)
    attack = make_attack(s.attack)
    env = make_adversary_env(s, attack, attack.eval_config(s))
    try:
        policy = _Lure(attack.policy(s, env, load_adversary(adversary, env)), variant)
        return [attack.evaluate_episode(s, env, policy, seed) for seed in chunk]
    finally:
        env.close()


def _keep(done: dict[int, list[Any]], chunk: range, records: list[Any]) -> None:
    done[chunk.start] = records


def main(argv: list[str] | None = None) -> int:
    """Evaluate every lure variant and print them with the paired test against the learned lure."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    from robustdrive.evaluation import attack_metrics, paired_test
    from robustdrive.evaluation.parallel import map_parallel

    settings = yaml.safe_load((args.run / "config.yaml").read_text())
    adversary = args.run / "adversary.zip"
    if not adversary.is_file():
        raise SystemExit(f"{args.run} holds no adversary.zip; pass a learned attack's run folder")
    first, n = settings["eval_seed"], settings["episodes"]
    chunks = [range(a, min(a + 10, first + n)) for a in range(first, first + n, 10)]
    records: dict[str, list[Any]] = {}
    for variant in VARIANTS:
        done: dict[int, list[Any]] = {}
        map_parallel(partial(_chunk, settings, str(adversary), variant), chunks, args.workers,
                     partial(_keep, done))  # fmt: skip
        records[variant] = [r for k in sorted(done) for r in done[k]]
    print(f"{settings['attack']} adversary of {args.run} on {settings['victim']}, {n} episodes "
          f"(seeds {first}..{first + n - 1}), its switch with each lure:")  # fmt: skip
    for variant, recs in records.items():
        m = attack_metrics(recs)
        test = "" if variant == "learned" else f"   learned - it: {paired_test(records['learned'], recs)}"
        print(f"  lure {variant:<8} CR {m['CR']}  ANA {m['ANA'].value:.2f}  AE {m['AE'].value:.3f}{test}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
