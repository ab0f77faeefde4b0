"""Stage E — event-camera emulation: frames → event images and events (``algorithms.md`` §2).

Methods are registered by name in :data:`EMULATORS` (case-insensitive, entry-point group
``nrtool.emulators``); each class declares its frozen ``Config``:

========  ==================================================================  =============
name      method                                                              default θ
========  ==================================================================  =============
``m0``    grayscale difference (linear or +10 log)                            28
``m1``    multi-channel RGB difference, all channels beyond ±θ (paper)       28
``m2``    M1 after a normalised 5×5 box blur                                  28
``m3``    multi-channel ln(I + 10) difference                                 0.20
``m4``    luma log "Salvatore" (ε-guarded)                                    0.25
``m5``    pyDVS reference frame (R₀ = 128, power-of-two update, θ ≥ 4)        12
``dvs``   DVS pixel model: log reference, interpolated timestamps, noise      0.2
========  ==================================================================  =============

Use :func:`emulate` (event images), :func:`emulate_events` (event streams) or
:func:`emulate_chunks` (both), which stream :class:`~nrtool.core.frames.FrameStream` chunks with
bounded memory, apply erosion (stage E′) at the emulator resolution and OR-pool to the output
size (stage P).
"""

from __future__ import annotations

from typing import Any

from nrtool.core.registry import Registry
from nrtool.emulate.base import Emulator, EmulatorConfig, EventEmulator
from nrtool.emulate.pipeline import (
    EmulatedChunk,
    emulate,
    emulate_chunks,
    emulate_events,
    images_to_events,
    make_emulator,
    resize_image,
)

__all__ = [
    "EMULATORS",
    "EmulatedChunk",
    "Emulator",
    "EmulatorConfig",
    "EventEmulator",
    "emulate",
    "emulate_chunks",
    "emulate_events",
    "images_to_events",
    "make_emulator",
    "resize_image",
]

#: Emulation methods by name; values are emulator classes ``cls(config, rng)``.
EMULATORS: Registry[Any] = Registry("emulation method", group="nrtool.emulators")
EMULATORS.register_lazy("m0", "nrtool.emulate.frame_diff:M0Grayscale")
EMULATORS.register_lazy("m1", "nrtool.emulate.frame_diff:M1RgbDiff")
EMULATORS.register_lazy("m2", "nrtool.emulate.frame_diff:M2BlurDiff")
EMULATORS.register_lazy("m3", "nrtool.emulate.frame_diff:M3LogDiff")
EMULATORS.register_lazy("m4", "nrtool.emulate.luma_log:M4LumaLog")
EMULATORS.register_lazy("m5", "nrtool.emulate.pydvs:M5PyDvs")
EMULATORS.register_lazy("dvs", "nrtool.emulate.dvs:DvsEmulator")
