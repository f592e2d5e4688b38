"""Which model tells the oracle's critical moments apart on new episodes: the PPO clone's MLP or boosted
trees? Held-out ranking of the teacher's attack labels, from a teacher store (no SUMO).

The teacher recipe clones the oracle's labels into the PPO policy's MLP; the ``trees`` learner fits
boosted trees to the same labels (:mod:`attacks.trees`). This script fits each learner on all but one
fold of the store's 10-episode chunks and ranks the held-out decisions by its attack score: AUROC, and
average precision (AP, what a budget-limited switch lives on: how many of its highest-scored moments are
the oracle's). Learners: the clone's MLP (64-64 tanh, class-balanced squared error on ±1, as
``attacks.teacher.clone``), the same with five members averaged, and the trees (``attacks.trees``'s
settings), each on the adversary's observation alone and with the physics features added.

    python bench/switch_learners.py --victim zoo:ppo --pg pgd --pgd-restarts 8   # the teacher recipe's store
    python bench/switch_learners.py --store ~/.cache/robustdrive/teacher/<digest>

The store must exist (a ``--teacher hindsight`` run labels it); ``--folds`` sets the split (4).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import numpy as np

#: A learner: (features, ±1 labels, seed) → a scoring function of features.
Learner = Callable[[np.ndarray, np.ndarray, int], Callable[[np.ndarray], np.ndarray]]


def mlp(members: int = 1) -> Learner:
    """The clone's MLP and loss (64-64 tanh, class-balanced squared error on ±1), ``members`` averaged."""

    def fit(x: np.ndarray, y: np.ndarray, seed: int) -> Callable[[np.ndarray], np.ndarray]:
        import torch

        torch.set_num_threads(1)
        mu, sd = x.mean(0), x.std(0) + 1e-6
        on = y > 0
        w = torch.tensor(np.where(on, 0.5 / on.mean(), 0.5 / (1 - on.mean())), dtype=torch.float32)
        xs, ys = torch.tensor((x - mu) / sd, dtype=torch.float32), torch.tensor(y, dtype=torch.float32)
        nets = []
        for m in range(members):
            torch.manual_seed(seed * 100 + m)
            net = torch.nn.Sequential(
                torch.nn.Linear(x.shape[1], 64), torch.nn.Tanh(), torch.nn.Linear(64, 64), torch.nn.Tanh(),
                torch.nn.Linear(64, 1),
            )  # fmt: skip
            opt = torch.optim.Adam(net.parameters(), lr=1e-3)
            steps = 4000  # attacks.teacher.CLONE_STEPS
            schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
            rng = np.random.default_rng(seed * 100 + m)
            for _ in range(steps):
                i = torch.as_tensor(rng.integers(0, len(xs), 256))
                loss = (w[i] * (net(xs[i]).squeeze(1) - ys[i]) ** 2).sum() / w[i].sum()
                opt.zero_grad()
                loss.backward()
                opt.step()
                schedule.step()
            nets.append(net)

        def score(z: np.ndarray) -> np.ndarray:
            with torch.no_grad():
                zs = torch.tensor((z - mu) / sd, dtype=torch.float32)
                return np.mean([n(zs).squeeze(1).numpy() for n in nets], axis=0)

        return score

    return fit


def trees(x: np.ndarray, y: np.ndarray, seed: int) -> Callable[[np.ndarray], np.ndarray]:
    """``attacks.trees``'s boosted classifier (one, on attack or not), class-balanced."""
    from sklearn.ensemble import GradientBoostingClassifier

    from attacks.trees import TREE_SETTINGS

    on = y > 0
    weight = np.where(on, 0.5 / on.mean(), 0.5 / (1 - on.mean()))
    model = GradientBoostingClassifier(init="zero", random_state=seed, **TREE_SETTINGS)
    model.fit(x, on, sample_weight=weight)
    return model.decision_function  # type: ignore[no-any-return]


def main(argv: list[str] | None = None) -> int:
    from sklearn.metrics import average_precision_score, roc_auc_score

    from attacks.teacher import Demonstrations, store
    from attacks.trees import _features
    from robustdrive.attack_settings import AttackSettings
    from robustdrive.envs.scenario import load_scenario

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--store", help="a teacher store folder (default: the one the settings below name)")
    p.add_argument("--victim", default="zoo:ppo")
    p.add_argument("--env", default="robustdrive/LeftTurn-v2")
    p.add_argument("--scenario", default="default")
    p.add_argument("--pg", default="pgd")
    p.add_argument("--pgd-restarts", type=int, default=8)
    p.add_argument("--epsilon", type=float, default=0.1)
    p.add_argument("--budget", type=int, default=5)
    p.add_argument("--folds", type=int, default=4)
    args = p.parse_args(argv)
    settings = AttackSettings(victim=args.victim, env=args.env, scenario=args.scenario, pg=args.pg,
                              pgd_restarts=args.pgd_restarts, epsilon=args.epsilon, budget=args.budget,
                              teacher="hindsight")  # fmt: skip
    folder = Path(args.store).expanduser() if args.store else store(settings)
    files = sorted(folder.glob("*.npz"))
    if not files:
        raise SystemExit(
            f"no teacher labels in {folder}: run a --teacher hindsight attack with these settings"
        )
    chunks = [Demonstrations.load(f) for f in files]
    width = chunks[0].obs.shape[1]
    state_dim = width - 2 if settings.augmented else width  # (s_t, n_t, a_t) with a one-number action
    v_max = load_scenario(args.scenario).ego_max_speed
    print(f"{folder}: {len(chunks)} chunks, {sum(c.episodes for c in chunks)} episodes, "
          f"{sum(len(c.obs) for c in chunks)} decisions, {int(sum((c.switch > 0).sum() for c in chunks))} "
          f"attacks; {args.folds}-fold over chunks, mean ± sd over folds")  # fmt: skip
    learners: dict[str, Learner] = {"MLP (the clone's)": mlp(), "MLP, 5 averaged": mlp(5), "trees": trees}
    print("| learner | inputs | AUROC | AP |\n|---|---|---|---|")
    for name, fit in learners.items():
        for physics in (False, True):
            aucs, aps = [], []
            for f in range(args.folds):
                train = Demonstrations.join([c for i, c in enumerate(chunks) if i % args.folds != f])
                test = Demonstrations.join([c for i, c in enumerate(chunks) if i % args.folds == f])

                def inputs(d: Demonstrations, physics: bool = physics) -> np.ndarray:
                    return _features(d.obs, state_dim, v_max) if physics else d.obs.astype(np.float64)

                score = fit(inputs(train), train.switch.reshape(-1), f)(inputs(test))
                truth = test.switch.reshape(-1) > 0
                aucs.append(roc_auc_score(truth, score))
                aps.append(average_precision_score(truth, score))
            what = "(s_t, n_t, a_t) + physics" if physics else "(s_t, n_t, a_t)"
            print(f"| {name} | {what} | {np.mean(aucs):.3f} ± {np.std(aucs):.3f} | "
                  f"{np.mean(aps):.3f} ± {np.std(aps):.3f} |", flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
