"""Shared vocabulary of nrtool: containers, units, configs, registries, seeding (numpy only)."""

from nrtool.core.config import StageConfig, apply_overrides, build_config, load_toml
from nrtool.core.events import EVENT_DTYPE, EventArray
from nrtool.core.frames import ColorOrder, EventImageStack, FrameStream
from nrtool.core.geometry import SensorGeometry, parse_size
from nrtool.core.records import SpikeRecord
from nrtool.core.registry import Registry
from nrtool.core.seeding import derive_seed, make_rng, stage_rng
from nrtool.core.trajectory import Trajectory
from nrtool.core.units import US_PER_S, ms_to_us, ns_to_us, s_to_us, us_to_s

__all__ = [
    "EVENT_DTYPE",
    "US_PER_S",
    "ColorOrder",
    "EventArray",
    "EventImageStack",
    "FrameStream",
    "Registry",
    "SensorGeometry",
    "SpikeRecord",
    "StageConfig",
    "Trajectory",
    "apply_overrides",
    "build_config",
    "derive_seed",
    "load_toml",
    "make_rng",
    "ms_to_us",
    "ns_to_us",
    "parse_size",
    "s_to_us",
    "stage_rng",
    "us_to_s",
]
