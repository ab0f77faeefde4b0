"""Metrics over saved outputs (numpy only): trial metrics of ``algorithms.md`` §10, statistics."""

from nrtool.metrics.stats import bootstrap_ci, median_success, success_rate, wilson_interval
from nrtool.metrics.trajectory import (
    ISO_REDUCED_SPEED,
    METRICS,
    accelerations,
    collision_onsets,
    distance_to_goal,
    execution_time,
    fraction_above_speed,
    heading_changes,
    heading_rates,
    overlap_duration,
    overlap_samples,
    path_length,
    speeds,
    success,
    trial_metrics,
    velocities,
)

__all__ = [
    "ISO_REDUCED_SPEED",
    "METRICS",
    "accelerations",
    "bootstrap_ci",
    "collision_onsets",
    "distance_to_goal",
    "execution_time",
    "fraction_above_speed",
    "heading_changes",
    "heading_rates",
    "median_success",
    "overlap_duration",
    "overlap_samples",
    "path_length",
    "speeds",
    "success",
    "success_rate",
    "trial_metrics",
    "velocities",
    "wilson_interval",
]
