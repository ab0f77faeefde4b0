"""Shared vocabulary of nrtool: containers, units, configs, registries, seeding (numpy only).

The names below are re-exported lazily (PEP 562): ``import nrtool.core.geometry`` or
``from nrtool.core import Registry`` loads only the submodule that defines the name, so a module
that needs the registry does not import pydantic (``config``) or numpy (``events``) with it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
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

if not TYPE_CHECKING:  # mypy sees the imports above, not a catch-all __getattr__
    from nrtool.core._lazy import lazy_exports

    __getattr__, __dir__ = lazy_exports(
        __name__,
        {
            "StageConfig": "nrtool.core.config",
            "apply_overrides": "nrtool.core.config",
            "build_config": "nrtool.core.config",
            "load_toml": "nrtool.core.config",
            "EVENT_DTYPE": "nrtool.core.events",
            "EventArray": "nrtool.core.events",
            "ColorOrder": "nrtool.core.frames",
            "EventImageStack": "nrtool.core.frames",
            "FrameStream": "nrtool.core.frames",
            "SensorGeometry": "nrtool.core.geometry",
            "parse_size": "nrtool.core.geometry",
            "SpikeRecord": "nrtool.core.records",
            "Registry": "nrtool.core.registry",
            "derive_seed": "nrtool.core.seeding",
            "make_rng": "nrtool.core.seeding",
            "stage_rng": "nrtool.core.seeding",
            "Trajectory": "nrtool.core.trajectory",
            "US_PER_S": "nrtool.core.units",
            "ms_to_us": "nrtool.core.units",
            "ns_to_us": "nrtool.core.units",
            "s_to_us": "nrtool.core.units",
            "us_to_s": "nrtool.core.units",
        },
    )
    del lazy_exports
