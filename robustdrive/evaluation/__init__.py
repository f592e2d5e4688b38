"""Rollouts of a policy in the env, and the paper's metrics computed from their records."""

from robustdrive.evaluation.metrics import (
    Estimate,
    attack_efficiency,
    attack_metrics,
    bootstrap_mean,
    episode_metrics,
    proportion,
    sample_mean,
)
from robustdrive.evaluation.rollout import EpisodeRecord, Policy, StepTrace, episode_record, rollout

__all__ = [
    "EpisodeRecord",
    "Estimate",
    "Policy",
    "StepTrace",
    "attack_efficiency",
    "attack_metrics",
    "bootstrap_mean",
    "episode_metrics",
    "episode_record",
    "proportion",
    "rollout",
    "sample_mean",
]
