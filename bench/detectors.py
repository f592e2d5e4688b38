"""Detection cost: µs per scored step for each fitted detector (scoring a whole episode at once, as
``robustdrive detect`` does, and one step at a time, as an online monitor would), and the cost of
pgd-stealth: µs per cvxpy projection (one PGD iterate) and per whole PGD-10 call. A benchmark script,
not a test. Needs the fitted detectors of a victim (``robustdrive detect --victim zoo:ppo-paper ...``).

    python bench/detectors.py [--detectors runs/detect/ppo-paper/detectors] [--victim zoo:ppo-paper]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def _per_call_us(fn: object, repeats: int) -> float:
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn()  # type: ignore[operator]
    return (time.perf_counter() - t0) / repeats * 1e6


def main(argv: list[str] | None = None) -> int:
    """Print (and optionally write) the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--detectors", default="runs/detect/ppo-paper/detectors")
    parser.add_argument("--victim", default="zoo:ppo-paper")
    parser.add_argument("--repeats", type=int, default=300)
    parser.add_argument("--json", help="also write the figures here")
    args = parser.parse_args(argv)

    import torch

    from attacks.perturbation import GradientPerturbation
    from defenses.detectors import Mahalanobis, Stream, load_detector
    from defenses.stealth import StealthPGD
    from robustdrive.envs.observation import bounds
    from robustdrive.evaluation import EpisodeRecord
    from robustdrive.victims import load_victim

    torch.set_num_threads(1)
    folder = Path(args.detectors)
    if not folder.is_dir():
        raise SystemExit(f"{folder} does not exist: fit detectors first (robustdrive detect --victim ...)")
    records = json.loads((folder.parent / "clean-calibrate" / "records.json").read_text())
    streams = [Stream.of(EpisodeRecord.from_dict(d)) for d in records[:20]]
    steps = sum(len(s.obs) for s in streams)
    fig: dict[str, float] = {}
    for path in sorted(folder.glob("*.npz")):
        det = load_detector(path)
        batch = _per_call_us(lambda det=det: [det.score(s) for s in streams], max(1, args.repeats // 30))
        fig[f"{det.name}_us_per_step_batched"] = batch / steps
        window = streams[0]
        one = Stream(
            window.obs[:2], window.actions[:2], window.attacked[:2]
        )  # the newest step and its parent
        fig[f"{det.name}_us_per_step_online"] = _per_call_us(
            lambda det=det, one=one: det.score(one), args.repeats
        )
    maha = load_detector(folder / "mahalanobis.npz")
    victim = load_victim(args.victim)
    low, high = bounds("paper", 3)
    s = streams[0]
    assert isinstance(maha, Mahalanobis)
    gen = StealthPGD(epsilon=0.1, steps=10, random_start=True, detector=maha)
    x = torch.as_tensor(s.obs[1], dtype=torch.float32).reshape(1, -1)
    lo, hi = torch.as_tensor(low).reshape(1, -1), torch.as_tensor(high).reshape(1, -1)
    gen.observed(s.obs[0])
    delta = torch.full_like(x, 0.05)
    gen.project(x, delta, lo, hi)  # builds the problem once (cvxpy's canonicalisation)
    fig["stealth_projection_us"] = _per_call_us(lambda: gen.project(x, delta, lo, hi), args.repeats)
    lure = np.ones(1, dtype=np.float32)
    obs = s.obs[1].astype(np.float32)
    fig["stealth_pgd10_us"] = _per_call_us(
        lambda: gen(victim, obs, lure, low, high), max(1, args.repeats // 10)
    )
    pgd = GradientPerturbation(epsilon=0.1, steps=10, random_start=True)
    fig["pgd10_us"] = _per_call_us(lambda: pgd(victim, obs, lure, low, high), max(1, args.repeats // 10))
    for key, value in fig.items():
        print(f"{key:>36}: {value:10.1f} µs")
    if args.json:
        Path(args.json).write_text(json.dumps(fig, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
