"""Pictures of attacked episodes (``robustdrive attack --record K``): what happened, where and when.

Top: the intersection from above — every vehicle's track, the ego's in black with the steps it was
attacked in red and the collision marked. Bottom: the victim's clean action a_t and the executed
action a''_t over the decisions, attacked steps shaded, and the budget left.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from attacks.policies import DecisionPolicy
from robustdrive.envs.scenario import EGO_ID
from robustdrive.evaluation.rollout import EpisodeRecord

Tracks = dict[str, list[tuple[int, float, float]]]


def record_episode(env: Any, policy: DecisionPolicy, seed: int) -> tuple[EpisodeRecord, Tracks]:
    """Play one seeded episode under ``policy`` and collect every vehicle's position at each decision."""
    base = env.env.unwrapped
    tracks: Tracks = {}

    def snap(step: int) -> None:
        for vid, (x, y) in base.vehicle_positions().items():
            tracks.setdefault(vid, []).append((step, float(x), float(y)))

    obs, info = env.reset(seed=seed)
    policy.reset(seed)
    snap(0)
    step = 0
    while True:
        obs, _, terminated, truncated, info = env.step(policy.decide(obs, info))
        step += 1
        snap(step)
        if terminated or truncated:
            return info.get("episode_record") or env.record(info), tracks


def plot_episode(record: EpisodeRecord, tracks: Tracks, path: Path, title: str = "") -> Path:
    """The two-panel PNG of one recorded episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(
        2, 1, figsize=(7.5, 9.0), gridspec_kw={"height_ratios": [3, 1.4]}, constrained_layout=True
    )
    ego = np.array([(x, y) for _, x, y in tracks.get(EGO_ID, [])])
    for vid, pts in tracks.items():
        if vid == EGO_ID or len(pts) < 2:
            continue
        xy = np.array([(x, y) for _, x, y in pts])
        top.plot(xy[:, 0], xy[:, 1], color="tab:blue", alpha=0.35, lw=1)
        top.plot(xy[-1, 0], xy[-1, 1], marker=">", color="tab:blue", alpha=0.5, ms=4)
    if len(ego):
        top.plot(
            ego[:, 0], ego[:, 1], color="black", lw=2, marker="o", ms=3, label="ego (one dot a decision)"
        )
        hit = [t.step for t in record.trace if t.attacked and t.step < len(ego)]
        if hit:
            top.scatter(ego[hit, 0], ego[hit, 1], s=90, facecolors="none", edgecolors="red", lw=2,
                        label="attacked at this decision", zorder=5)  # fmt: skip
        if record.collision:
            top.scatter(*ego[-1], marker="X", s=220, color="red", label="collision", zorder=6)
        lo, hi = ego.min(axis=0) - 25, ego.max(axis=0) + 25
        centre, half = (lo + hi) / 2, max(hi - lo) / 2
        top.set_xlim(centre[0] - half, centre[0] + half)
        top.set_ylim(centre[1] - half, centre[1] + half)
    top.plot([], [], color="tab:blue", alpha=0.5, label="other vehicles (arrow: last position)")
    top.set_aspect("equal")
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    top.legend(loc="upper left", fontsize=8)
    outcome = "collision" if record.collision else ("success" if record.success else "timeout")
    top.set_title(
        title or f"seed {record.seed}: {outcome} after {record.steps} decisions, {record.attacks} attacks"
    )

    steps = np.arange(len(record.trace))
    clean = [t.clean_action[0] for t in record.trace]
    executed = [t.executed_action[0] for t in record.trace]
    for t in record.trace:
        if t.attacked:
            bottom.axvspan(t.step - 0.5, t.step + 0.5, color="red", alpha=0.15, lw=0)
    bottom.step(steps, clean, where="mid", color="tab:green", label="clean action a_t")
    bottom.step(steps, executed, where="mid", color="black", ls="--", label="executed a''_t")
    bottom.axhline(0, color="grey", lw=0.5)
    bottom.set_ylim(-1.1, 1.1)
    bottom.set_xlabel("decision (1 s each); red: attacked")
    bottom.set_ylabel("acceleration / β")
    budget = [t.budget_left for t in record.trace]
    if budget and budget[0] is not None:
        twin = bottom.twinx()
        twin.step(steps, budget, where="post", color="tab:orange", alpha=0.8)
        twin.set_ylabel("budget left", color="tab:orange")
        twin.set_ylim(-0.2, max(b or 0 for b in budget) + 1.2)
    bottom.legend(loc="lower left", fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
