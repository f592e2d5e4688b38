"""Does the learned lure matter, or does the switch do all the work? A trained adversary re-evaluated
with its lure replaced, on the same seeded episodes (kept in ``RUN_DIR/lures/<variant>``, resumable).

The sparse adversary decides *when* (p_t) and *which lure* (a'_t). This script keeps its switch and
replaces a'_t by (a) its sign (the corners the oracle searches), (b) +1 always (the `timed` rule's lure),
(c) −1 always, (d) the corner opposite the victim's clean action (+1 while it brakes, −1 while it
accelerates), and tests each against the learned lure episode by episode (McNemar's test).

    python bench/lure_ablation.py RUN_DIR [--workers 2]

``RUN_DIR``: a finished learned attack's run folder (``config.yaml``, ``adversary.zip``, ``records.json``).
"""

from __future__ import annotations

import argparse
import json
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import yaml

VARIANTS = ("learned", "sign", "+1", "-1", "opposite")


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
        elif self.variant == "opposite":
            out[1:] = np.where(np.asarray(info["clean_action"]).reshape(-1) < 0, 1.0, -1.0)
        return out


def main(argv: list[str] | None = None) -> int:
    """Evaluate every lure variant and print them with the paired test against the learned lure."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    from attacks.runner import evaluate_attack
    from robustdrive.attack_settings import AttackSettings
    from robustdrive.evaluation import EpisodeRecord, attack_metrics, paired_test

    settings = yaml.safe_load((args.run / "config.yaml").read_text())
    s = AttackSettings.from_dict(settings)
    adversary = args.run / "adversary.zip"
    if not adversary.is_file():
        raise SystemExit(f"{args.run} holds no adversary.zip; pass a learned attack's run folder")
    first, n = s.eval_seed, s.episodes
    learned = [EpisodeRecord.from_dict(r) for r in json.loads((args.run / "records.json").read_text())]
    records = {"learned": learned}  # the run's own evaluation
    for variant in VARIANTS[1:]:
        records[variant] = evaluate_attack(s, adversary, args.run / "lures" / variant, args.workers,
                                           wrap=partial(_Lure, variant=variant))  # fmt: skip
    print(f"{settings['attack']} adversary of {args.run} on {settings['victim']}, {n} episodes "
          f"(seeds {first}..{first + n - 1}), its switch with each lure:")  # fmt: skip
    for variant, recs in records.items():
        m = attack_metrics(recs)
        test = "" if variant == "learned" else f"   learned - it: {paired_test(records['learned'], recs)}"
        print(f"  lure {variant:<8} CR {m['CR']}  ANA {m['ANA'].value:.2f}  AE {m['AE'].value:.3f}{test}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
