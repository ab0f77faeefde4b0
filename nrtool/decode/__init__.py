"""Stages F and O: spikes → obstacle points → potential field → avoidance vector φ.

``algorithms.md`` §7–§8. Decoders are registered by name in :data:`DECODERS` (``fst``,
``spike-count``, ``raw-events``, ``random-events``); each maps a
:class:`~nrtool.core.records.SpikeRecord` to an :class:`ObstacleMap`, which
:func:`pf_step` / :class:`AvoidanceDecoder` turn into φ. Works on numpy arrays and core records
only (``decode`` and ``snn`` are sibling layers).
"""

from collections.abc import Callable

import numpy as np

from nrtool.core.records import SpikeRecord
from nrtool.core.registry import Registry
from nrtool.decode.config import DecodeConfig, PotentialFieldConfig
from nrtool.decode.fst import ObstacleMap, activation_map, first_spike_times, obstacle_points
from nrtool.decode.potential_field import (
    AvoidanceDecoder,
    AvoidanceStep,
    PFResult,
    clip_phi,
    mean_negative_gradient,
    pf_step,
    potential,
    potential_field,
    to_end_effector,
)

Decoder = Callable[[SpikeRecord, DecodeConfig, np.random.Generator], ObstacleMap]

#: Decoder registry (lazy: ``raw-events`` needs OpenCV).
DECODERS: Registry[Decoder] = Registry("decoder")
DECODERS.register_lazy("fst", "nrtool.decode.decoders:fst_decoder")
DECODERS.register_lazy("spike-count", "nrtool.decode.decoders:spike_count_decoder")
DECODERS.register_lazy("raw-events", "nrtool.decode.decoders:raw_events_decoder")
DECODERS.register_lazy("random-events", "nrtool.decode.decoders:random_events_decoder")

__all__ = [
    "DECODERS",
    "AvoidanceDecoder",
    "AvoidanceStep",
    "DecodeConfig",
    "Decoder",
    "ObstacleMap",
    "PFResult",
    "PotentialFieldConfig",
    "activation_map",
    "clip_phi",
    "first_spike_times",
    "mean_negative_gradient",
    "obstacle_points",
    "pf_step",
    "potential",
    "potential_field",
    "to_end_effector",
]
