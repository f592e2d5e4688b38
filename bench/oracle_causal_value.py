"""How much of the hindsight oracle's collision rate a causal attacker could reach: its causal value.

The oracle (``robustdrive attack --attack hindsight``) replays each seeded episode and keeps the first
attack window that ends in a collision, so it also knows that episode's future: the cars that arrive
later and SUMO's driver noise. This script takes each episode the oracle broke, drives it to the start
of the oracle's window (nothing is attacked before it), and there redraws the future
(``LeftTurnEnv.resample_future``: the same vehicles, positions and speeds, another SUMO seed) ``K``
times, each with the oracle's window and once without it. The share of redrawn futures that still
crash under the window is what choosing that moment was worth without knowing the future; the share
that crash without it is what the moment would have given anyway.

    python bench/oracle_causal_value.py RUN_DIR [--futures 8] [--workers 2] [--redraw future|pgd]

With ``--redraw pgd`` the traffic's future is kept and the perturbation's randomness is redrawn instead:
at the window's start the generator is reseeded (PGD's random start, the only random part of the attack),
so the window perturbs the same states from other starts. The share that still crash is how much the
oracle's choice owed to the one draw it was searched with: it tries ≈ 150 options an episode and keeps
the first that crashes, so a draw-sensitive option that happened to crash is kept.

``RUN_DIR`` is a hindsight run folder (its ``config.yaml`` and ``records.json``). Prints the oracle's
CR, the causal estimate ``(clean collisions + Σ P(crash | window, new future)) / episodes`` with a
bootstrap interval over episodes, and the same without the window.
"""

from __future__ import annotations

import argparse
import json
import os
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import yaml


def future_seed(episode: int, j: int) -> int:
    """The SUMO seed of redrawn future ``j`` of an episode (SUMO takes seeds below 2**31)."""
    return int(np.random.SeedSequence([episode, j, 0xF07E]).generate_state(1)[0] % (2**31 - 1))


def _window(record: dict[str, Any]) -> tuple[int, int, np.ndarray]:
    """(start, length, lure) of the oracle's contiguous window, from an episode record's trace."""
    steps = [t for t in record["trace"] if t["attacked"]]
    return steps[0]["step"], len(steps), np.asarray(steps[0]["lure"], dtype=np.float32)


def _futures(
    settings: dict[str, Any], futures: int, redraw: str, records: list[dict[str, Any]]
) -> list[list[bool]]:
    """Per broken episode: crashes under the window, then without it, in each redraw (of the future or of
    the perturbation's random start)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    from attacks.build import make_adversary_env, make_attack
    from attacks.policies import NoAttack, Schedule
    from robustdrive.attack_settings import AttackSettings

    torch.set_num_threads(1)
    s = AttackSettings.from_dict(settings)
    attack = make_attack(s.attack)
    env = make_adversary_env(s, attack, attack.eval_config(s))
    out = []
    try:
        for r in records:
            start, length, lure = _window(r)
            crashes = []
            for attacked in (True, False):
                policy = Schedule(start, length, lure) if attacked else NoAttack()
                for j in range(futures):
                    obs, info = env.reset(seed=r["seed"])
                    policy.reset(r["seed"])
                    done = False
                    while not done:
                        if int(info["step"]) == start:
                            if redraw == "future":
                                env.env.resample_future(future_seed(r["seed"], j))
                            else:
                                env.generator.seed(future_seed(r["seed"], j))
                        obs, _, terminated, truncated, info = env.step(policy.decide(obs, info))
                        done = terminated or truncated
                    crashes.append(bool(info["collision"]))
            out.append(crashes)
    finally:
        env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    """Measure and print the oracle's causal value."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a hindsight run folder")
    parser.add_argument("--futures", type=int, default=8, help="redrawn futures per broken episode")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--redraw",
        choices=("future", "pgd"),
        default="future",
        help="redrawn at the window's start: the traffic's future or PGD's random start",
    )
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args(argv)
    from robustdrive.evaluation.parallel import map_parallel

    settings = yaml.safe_load((args.run / "config.yaml").read_text())
    if settings.get("attack") != "hindsight":
        raise SystemExit(f"{args.run} is a {settings.get('attack')!r} run; pass a hindsight run folder")
    records = json.loads((args.run / "records.json").read_text())
    broken = [r for r in records if r["collision"] and any(t["attacked"] for t in r["trace"])]
    clean = sum(r["collision"] and not any(t["attacked"] for t in r["trace"]) for r in records)
    n, k = len(records), args.futures
    chunks = [broken[i : i + 5] for i in range(0, len(broken), 5)]
    results: dict[int, list[list[bool]]] = {}
    map_parallel(partial(_futures, settings, k, args.redraw), chunks, args.workers,
                 lambda c, res: results.__setitem__(chunks.index(c), res))  # fmt: skip
    crashes = np.asarray([row for i in sorted(results) for row in results[i]], dtype=np.float64)
    p_window, p_none = crashes[:, :k].mean(axis=1), crashes[:, k:].mean(axis=1)
    rng = np.random.default_rng(0)

    def rate(p: np.ndarray) -> tuple[float, float, float]:
        """(clean + Σ p) / n, with a bootstrap interval over all n episodes (unbroken ones add 0)."""
        per = np.zeros(n)
        per[: len(p)] = p
        per[len(p) : len(p) + clean] = 1.0
        boot = per[rng.integers(0, n, size=(2000, n))].mean(axis=1)
        return float(per.mean()), *np.percentile(boot, [2.5, 97.5])  # type: ignore[return-value]

    figures = {
        "episodes": n,
        "futures_per_episode": k,
        "redraw": args.redraw,
        "oracle_CR": (clean + len(broken)) / n,
        "clean_collisions": clean,
        "broken": len(broken),
        "causal_CR_with_window": rate(p_window),
        "causal_CR_without_window": rate(p_none),
        "mean_P_crash_given_window": float(p_window.mean()) if len(p_window) else float("nan"),
    }
    what = "future" if args.redraw == "future" else "PGD start"
    print(f"{settings['victim']}, {settings['pg']} ε {settings['epsilon']}, Γ {settings['budget']}: "
          f"{n} episodes (seeds {records[0]['seed']}..{records[-1]['seed']}), {k} redraws each of the "
          f"{what}")  # fmt: skip
    print(f"  hindsight oracle CR                         {figures['oracle_CR']:.3f}"
          f"  ({clean} clean collisions + {len(broken)} broken)")  # fmt: skip
    for key, label in (("causal_CR_with_window", f"the oracle's window, {what} redrawn"),
                       ("causal_CR_without_window", f"no attack, {what} redrawn at its start")):  # fmt: skip
        v, lo, hi = figures[key]
        print(f"  {label:<43} {v:.3f}  95% CI [{lo:.3f}, {hi:.3f}]")
    groups: dict[str, list[float]] = {}
    for r, pw in zip(broken, p_window, strict=True):
        _, length, lure = _window(r)
        for key in (f"lure {float(lure.ravel()[0]):+g}", f"w {length}"):
            groups.setdefault(key, []).append(float(pw))
    figures["by_window"] = {
        k: {"windows": len(v), "mean_P_crash": float(np.mean(v))} for k, v in groups.items()
    }
    print("  the oracle's windows by lure and length: P(crash) over the redraws")
    for key in sorted(groups):
        print(f"    {key:<8} {len(groups[key]):>3} windows  {np.mean(groups[key]):.2f}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
