"""Rollouts of a policy in the env, and the paper's metrics computed from their records."""

from robustdrive.evaluation.metrics import Estimate, bootstrap_mean, episode_metrics, proportion, sample_mean
from robustdrive.evaluation.rollout import EpisodeRecord, Policy, rollout

__all__ = [
    "EpisodeRecord",
    "Estimate",
    "Policy",
    "bootstrap_mean",
    "episode_metrics",
    "proportion",
    "rollout",
    "sample_mean",
]
