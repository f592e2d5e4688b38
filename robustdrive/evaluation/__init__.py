"""Rollouts of a policy in the env, and the paper's metrics computed from their records."""

from robustdrive.evaluation.metrics import (
    Estimate,
    PairedTest,
    attack_efficiency,
    attack_metrics,
    bootstrap_mean,
    episode_metrics,
    paired_test,
    proportion,
    sample_mean,
)
from robustdrive.evaluation.rollout import EpisodeRecord, Policy, StepTrace, episode_record, rollout

__all__ = [
    "EpisodeRecord",
    "Estimate",
    "PairedTest",
    "Policy",
    "StepTrace",
    "attack_efficiency",
    "attack_metrics",
    "bootstrap_mean",
    "episode_metrics",
    "episode_record",
    "paired_test",
    "proportion",
    "rollout",
    "sample_mean",
]
