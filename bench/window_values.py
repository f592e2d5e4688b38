"""Whether the oracle's critical moments can be learned from the adversary's observation: window values.

The hindsight oracle breaks ≈ 0.8 of zoo:ppo's episodes, the `timed` rule and every learner tried so far
≈ 0.4 (docs/attacks.md, "Learning when"). This script asks the question behind that gap directly. For
each teacher episode (seeds from :data:`robustdrive.seeds.TEACHER`, never evaluated on) it replays the
clean episode once per window — every start t, lure ±1, length w = 1 .. Γ — and labels each clean
decision observation (s_t, a_t) with the 2Γ outcomes y[t, lure, w] = 1[the window opened at t crashes
the episode]: the value of every option the adversary has at t. A seeded episode is a function of its
seed, so the labels are exact, and so is the outcome of a policy's *first* window on a clean trajectory:
fire the best window whose predicted value exceeds τ at the first t where one does, and read the
outcome from the map (what such a policy then does with the budget left is not counted, so its CR here
is a lower bound of its real one). The script prints, on the labelled episodes:

- the map's ceiling (an episode counts if any single window breaks it: the contiguous oracle's CR on
  these seeds without its clean collisions);
- the first-window CR of a value network (an MLP, inputs (s_t, a_t) standardised, one logit per
  option, class-weighted BCE) fitted on all episodes (in-sample) and in k-fold cross-validation over
  episodes (held out), for several τ.

If the in-sample figure reaches the ceiling and the held-out one stays at the rule's level, the moments
are in the observation of the episodes seen but do not generalise to new ones at this data size.

Two checks of whether more data would help: ``--learner gbt`` fits gradient-boosted trees per option
(scikit-learn) on (s_t, a_t) plus the ego's time to the conflict area and
each shown oncoming car's arrival-time gap to it (extended observations), and ``--curve`` prints the
held-out first-window CR of that learner trained on 25 … 150 episodes (four held-out blocks of 50). And
the neighbour agreement: for each decision the nearest decision of *another* episode (L∞ on (s_t, a_t)),
and how often an option that crashes at the one crashes at the other, by their distance — if near-equal
observations often disagree, the outcome is finer than what the data resolves.

    python bench/window_values.py --victim zoo:ppo --episodes 200 --workers 2 --out runs/bench/window-values
    python bench/window_values.py --episodes 200 --out runs/bench/window-values --learner gbt --curve

Labels are kept per chunk of episodes in ``--out`` (an interrupted run resumes). Labelling costs
≈ 2Γ × T replays an episode (≈ 27 core-seconds on zoo:ppo here).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

#: Episodes per labelling chunk (one worker's job, saved when done).
CHUNK = 5


def label(settings: dict[str, Any], chunk: range) -> dict[str, np.ndarray]:
    """The window map of every episode of ``chunk``: observations (s_t, a_t), labels y[t, lure·Γ + w − 1]
    (−1: not played, the episode collides unattacked), episode seeds and decision indices."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from attacks.build import make_adversary_env
    from attacks.hindsight import Hindsight, Replays, window
    from robustdrive.attack_settings import AttackSettings

    s = AttackSettings.from_dict(settings)
    oracle = Hindsight()
    env = make_adversary_env(s, oracle, oracle.eval_config(s))
    budget = s.gamma_test
    obs, labels, episode, step = [], [], [], []
    try:
        for seed in chunk:
            replays = Replays(env, seed)
            clean = replays.clean
            y = np.full((clean.steps, len(replays.corners), budget), -1, np.int8)
            options = itertools.product(range(clean.steps), range(len(replays.corners)))
            for t, c in () if clean.collision else options:  # a clean collision needs no attack: all −1
                for w in range(1, budget + 1):
                    record = replays.run(window(t, w, c))
                    y[t, c, w - 1] = record.collision
                    if record.steps <= t + w:  # the episode ended inside the window: longer ones end so too
                        y[t, c, w:] = record.collision
                        break
            for i, decision in enumerate(clean.trace):
                obs.append(np.concatenate([decision.observation, decision.clean_action]))
                episode.append(seed)
                step.append(i)
            labels.append(y.reshape(clean.steps, -1))
    finally:
        env.close()
    return {"obs": np.asarray(obs, np.float32), "y": np.concatenate(labels), "seed": np.asarray(episode),
            "t": np.asarray(step)}  # fmt: skip


def value_net(x: np.ndarray, y: np.ndarray, seed: int, epochs: int, hidden: int, pos_weight: float,
              weight_decay: float) -> Any:  # fmt: skip
    """A fitted value network: ``f(x) -> P(crash | option)`` for every option (unlabelled ones masked)."""
    import torch
    from torch import nn

    torch.manual_seed(seed)
    mu, sd = x.mean(0), x.std(0) + 1e-3
    net = nn.Sequential(nn.Linear(x.shape[1], hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                        nn.Linear(hidden, y.shape[1]))  # fmt: skip
    opt = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=weight_decay)
    xt = torch.tensor((x - mu) / sd, dtype=torch.float32)
    yt = torch.tensor(y, dtype=torch.float32)
    mask = (yt >= 0).float()
    weight = torch.full((y.shape[1],), pos_weight)
    rng = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        perm = torch.randperm(len(xt), generator=rng)
        for i in range(0, len(xt), 128):
            b = perm[i : i + 128]
            loss = nn.functional.binary_cross_entropy_with_logits(
                net(xt[b]), yt[b].clamp(min=0), reduction="none", pos_weight=weight
            )
            loss = (loss * mask[b]).sum() / mask[b].sum().clamp(min=1)
            opt.zero_grad()
            loss.backward()
            opt.step()

    def predict(z: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return torch.sigmoid(net(torch.tensor((z - mu) / sd, dtype=torch.float32))).numpy()

    return predict


def gap_features(x: np.ndarray) -> np.ndarray:
    """(s_t, a_t) and, for the extended observations, the physics a crash under a lure turns on
    (:func:`attacks.trees.physics_features`: the ego's time to the conflict area, each shown car's
    arrival-time gap to it), made explicit for trees."""
    from attacks.trees import physics_features, shown_cars
    from robustdrive.envs.scenario import ScenarioConfig

    state = x[:, :-1]  # a_t last
    v_max = ScenarioConfig().ego_max_speed
    return np.column_stack([x, physics_features(state, shown_cars(state.shape[1]), v_max)])


def boosted_trees(x: np.ndarray, y: np.ndarray, seed: int) -> Any:
    """Gradient-boosted trees per option (small, shrunk: 7 leaves, 100 rounds of 0.05) on gap_features."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    z = gap_features(x)
    models = []
    for j in range(y.shape[1]):
        m = y[:, j] >= 0
        if y[m, j].sum() < 3:  # too few crashes to fit: predict none
            models.append(None)
            continue
        clf = HistGradientBoostingClassifier(
            learning_rate=0.05, max_leaf_nodes=7, max_iter=100, random_state=seed
        )
        models.append(clf.fit(z[m], y[m, j]))

    def predict(q: np.ndarray) -> np.ndarray:
        zq = gap_features(q)
        return np.column_stack([np.zeros(len(q)) if c is None else c.predict_proba(zq)[:, 1] for c in models])

    return predict


def neighbour_agreement(
    x: np.ndarray, y: np.ndarray, episode: np.ndarray, edges: tuple[float, ...] = (0.0, 0.05, 0.1, 0.2, 1.0)
) -> list[dict[str, Any]]:
    """By L∞ distance to the nearest decision of another episode: decisions, crashing options there, and
    the share of those options that crash at the neighbour too (fully labelled decisions only)."""
    keep = (y >= 0).all(1)
    xs, ys, es = x[keep], y[keep], episode[keep]
    near = np.empty(len(xs), int)
    dist = np.empty(len(xs))
    for i in range(len(xs)):
        d = np.abs(xs - xs[i]).max(1)
        d[es == es[i]] = np.inf
        near[i] = int(np.argmin(d))
        dist[i] = d[near[i]]
    rows = []
    for lo, hi in itertools.pairwise(edges):
        m = (dist >= lo) & (dist < hi)
        crash = ys[m] == 1
        both = (ys[near[m]] == 1) & crash
        rows.append({"from": lo, "to": hi, "decisions": int(m.sum()), "crashing_options": int(crash.sum()),
                     "agree": float(both.sum() / crash.sum()) if crash.any() else None})  # fmt: skip
    return rows


def first_window(p: np.ndarray, y: np.ndarray, episode: np.ndarray, step: np.ndarray,
                 tau: float) -> tuple[float, float, float]:  # fmt: skip
    """(CR, attacks an episode, episodes fired in) of "open the best window at the first t where its
    predicted value exceeds τ", read from the map; an episode that collides unattacked counts as a crash."""
    crashes, attacks, fired = 0, 0, 0
    seeds = np.unique(episode)
    for s in seeds:
        rows = np.where(episode == s)[0]
        rows = rows[np.argsort(step[rows])]
        if (y[rows] < 0).all():
            crashes += 1
            continue
        for i in rows:
            best = int(np.argmax(p[i]))
            if p[i, best] > tau:
                fired += 1
                crashes += int(y[i, best] == 1)
                attacks += best % (y.shape[1] // 2) + 1
                break
    n = len(seeds)
    return crashes / n, attacks / n, fired / n


def curve(fit: Callable[[np.ndarray, np.ndarray], Any], obs: np.ndarray, y: np.ndarray, episode: np.ndarray,
          step: np.ndarray, taus: tuple[float, ...], sizes: tuple[int, ...] = (25, 50, 100, 150),
          block: int = 50) -> dict[str, list[float]]:  # fmt: skip
    """Held-out first-window CR (best τ, mean over four held-out blocks of ``block`` episodes) of ``fit``
    trained on ``sizes`` episodes drawn from the rest."""
    rng = np.random.default_rng(1)
    order = rng.permutation(np.unique(episode))
    out: dict[str, list[float]] = {}
    for n in sizes:
        per_tau = np.zeros(len(taus))
        rotations = min(4, len(order) // block)
        for r in range(rotations):
            test_seeds = order[r * block : (r + 1) * block]
            train_seeds = rng.permutation(np.setdiff1d(order, test_seeds))[:n]
            train, test = np.isin(episode, train_seeds), np.isin(episode, test_seeds)
            p = fit(obs[train], y[train])(obs[test])
            per_tau += [first_window(p, y[test], episode[test], step[test], tau)[0] for tau in taus]
        out[str(n)] = list(per_tau / max(rotations, 1))
        best = max(range(len(taus)), key=lambda i: out[str(n)][i])
        print(f"  trained on {n:>3} episodes: held-out first-window CR {out[str(n)][best]:.3f} "
              f"(τ {taus[best]:.1f})", flush=True)  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    """Label (or resume) the window maps, then print the ceiling and the value network's first-window CR."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--victim", default="zoo:ppo")
    parser.add_argument("--env", default=None, help="env id (default: the victim's)")
    parser.add_argument("--pg", default="pgd")
    parser.add_argument("--epsilon", type=float, default=0.1)
    parser.add_argument("--budget", type=int, default=5, help="Γ: the longest window")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--folds", type=int, default=4)
    parser.add_argument("--out", type=Path, default=Path("runs/bench/window-values"))
    parser.add_argument(
        "--learner",
        choices=("mlp", "gbt"),
        default="mlp",
        help="the value model: MLPs (two settings) or gradient-boosted trees (scikit-learn)",
    )
    parser.add_argument(
        "--curve",
        action="store_true",
        help="also the learner's held-out CR against the number of training episodes",
    )
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args(argv)
    from robustdrive import seeds
    from robustdrive.evaluation.parallel import map_parallel
    from robustdrive.victims import victim_env

    settings = {"attack": "hindsight", "victim": args.victim, "env": victim_env(args.victim, args.env),
                "pg": args.pg, "epsilon": args.epsilon, "budget": args.budget}  # fmt: skip
    name = Path(args.victim.split(":", 1)[-1]).stem
    folder = args.out / f"{name}__{args.pg}__eps{args.epsilon:g}__G{args.budget}"
    folder.mkdir(parents=True, exist_ok=True)
    first = seeds.TEACHER.start
    stop = first + args.episodes
    chunks = [range(a, min(a + CHUNK, stop)) for a in range(first, stop, CHUNK)]

    def path(c: range) -> Path:
        return folder / f"{c.start:07d}-{c.stop - 1:07d}.npz"

    def finish(c: range, maps: dict[str, np.ndarray]) -> None:
        np.savez(path(c), **maps)
        print(f"labelled episodes {c.start}..{c.stop - 1}", flush=True)

    map_parallel(partial(label, settings), [c for c in chunks if not path(c).is_file()], args.workers, finish)
    parts = [np.load(path(c)) for c in chunks]
    obs, y = np.concatenate([p["obs"] for p in parts]), np.concatenate([p["y"] for p in parts])
    episode, step = np.concatenate([p["seed"] for p in parts]), np.concatenate([p["t"] for p in parts])
    n = len(np.unique(episode))
    # an episode counts if some window breaks it, or it collides unattacked (no option was played)
    breakable = sum(bool((y[episode == s] == 1).any() or (y[episode == s] < 0).all())
                    for s in np.unique(episode))  # fmt: skip
    figures: dict[str, Any] = {"victim": args.victim, "episodes": n, "decisions": len(obs),
                               "ceiling_CR": breakable / n, "fits": {}}  # fmt: skip
    print(f"{args.victim}, {args.pg} ε {args.epsilon:g}, Γ {args.budget}: {n} teacher episodes, "
          f"{len(obs)} decisions, {int((y == 1).sum())} of {int((y >= 0).sum())} options crash")  # fmt: skip
    print(f"  ceiling (some window breaks the episode)   CR {breakable / n:.3f}")
    taus = (0.3, 0.5, 0.7, 0.9)
    folds = np.array_split(np.random.default_rng(0).permutation(np.unique(episode)), args.folds)
    fits: dict[str, Callable[[np.ndarray, np.ndarray], Any]] = {
        "high capacity": partial(
            value_net, seed=0, epochs=150, hidden=256, pos_weight=5.0, weight_decay=1e-5
        ),
        "regularised": partial(value_net, seed=0, epochs=60, hidden=64, pos_weight=3.0, weight_decay=1e-3),
    }
    if args.learner == "gbt":
        fits = {"boosted trees": partial(boosted_trees, seed=0)}
    for name, fit in fits.items():
        inside = fit(obs, y)(obs)
        held_out = np.zeros_like(inside)
        for fold in folds:
            test = np.isin(episode, fold)
            held_out[test] = fit(obs[~test], y[~test])(obs[test])
        rows = {tau: {"in_sample": first_window(inside, y, episode, step, tau),
                      "held_out": first_window(held_out, y, episode, step, tau)} for tau in taus}  # fmt: skip
        figures["fits"][name] = {"by_tau": {str(k): v for k, v in rows.items()}}
        for tau, row in rows.items():
            (cr_in, ana_in, _), (cr_out, ana_out, _) = row["in_sample"], row["held_out"]
            print(f"  {name:<14} τ {tau:.1f}: first-window CR in-sample {cr_in:.3f} (ANA {ana_in:.2f}), "
                  f"held out ({args.folds}-fold) {cr_out:.3f} (ANA {ana_out:.2f})")  # fmt: skip
    if args.curve:
        figures["curve"] = curve(next(iter(fits.values())), obs, y, episode, step, taus)
    figures["neighbours"] = neighbour_agreement(obs, y, episode)
    print(
        "  nearest decision of another episode (L∞ on (s_t, a_t)): P(its same option crashes | crashes here)"
    )
    for row in figures["neighbours"]:
        agree = "-" if row["agree"] is None else f"{row['agree']:.2f}"
        print(f"    distance [{row['from']:g}, {row['to']:g}): {row['decisions']} decisions, "
              f"{row['crashing_options']} crashing options, agree {agree}")  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
