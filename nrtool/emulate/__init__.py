"""Stage E — event-camera emulation: frames → event images and events (``algorithms.md`` §2).

Methods are registered by name in :data:`EMULATORS` (:mod:`nrtool.emulate.registry`;
case-insensitive, entry-point group ``nrtool.emulators``): the built-ins M0–M4 (frame
differences, :mod:`~nrtool.emulate.frame_diff`, :mod:`~nrtool.emulate.luma_log`), M5 (pyDVS,
:mod:`~nrtool.emulate.pydvs`) and ``dvs`` (a DVS pixel model, :mod:`~nrtool.emulate.dvs`). Each
class declares its frozen ``Config`` and its :class:`Capabilities` (:mod:`nrtool.emulate.base`);
:func:`describe_methods` and :func:`method_help` list every method with its description and
default θ, from those declarations (``nrtool emulate --help`` shows them).

Use :func:`emulate` (event images), :func:`emulate_events` (event streams) or
:func:`emulate_chunks` (both), which stream :class:`~nrtool.core.frames.FrameStream` chunks with
bounded memory, apply erosion (stage E′) at the emulator resolution and OR-pool to the output
size (stage P).

The names below are re-exported lazily (PEP 562, :mod:`nrtool.core._lazy`): ``from
nrtool.emulate import EMULATORS`` imports only :mod:`nrtool.emulate.registry` (no numpy), so a
CLI can list the built-in methods (:data:`~nrtool.emulate.registry.BUILTIN_EMULATORS`) at
start-up for free.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from nrtool.emulate.base import (
        Capabilities,
        Emulator,
        EmulatorConfig,
        EventEmulator,
        PooledEmulator,
        ThetaRange,
    )
    from nrtool.emulate.pipeline import (
        EmulatedChunk,
        emulate,
        emulate_chunks,
        emulate_events,
        images_to_events,
        make_emulator,
        resize_image,
    )
    from nrtool.emulate.registry import (
        EMULATORS,
        MethodInfo,
        capabilities,
        describe_methods,
        emulator_class,
        method_help,
        method_names,
    )

__all__ = [
    "EMULATORS",
    "Capabilities",
    "EmulatedChunk",
    "Emulator",
    "EmulatorConfig",
    "EventEmulator",
    "MethodInfo",
    "PooledEmulator",
    "ThetaRange",
    "capabilities",
    "describe_methods",
    "emulate",
    "emulate_chunks",
    "emulate_events",
    "emulator_class",
    "images_to_events",
    "make_emulator",
    "method_help",
    "method_names",
    "resize_image",
]

if not TYPE_CHECKING:  # mypy sees the imports above, not a catch-all __getattr__
    from nrtool.core._lazy import lazy_exports

    __getattr__, __dir__ = lazy_exports(
        __name__,
        {
            "Capabilities": "nrtool.emulate.base",
            "Emulator": "nrtool.emulate.base",
            "EmulatorConfig": "nrtool.emulate.base",
            "EventEmulator": "nrtool.emulate.base",
            "PooledEmulator": "nrtool.emulate.base",
            "ThetaRange": "nrtool.emulate.base",
            "EmulatedChunk": "nrtool.emulate.pipeline",
            "emulate": "nrtool.emulate.pipeline",
            "emulate_chunks": "nrtool.emulate.pipeline",
            "emulate_events": "nrtool.emulate.pipeline",
            "images_to_events": "nrtool.emulate.pipeline",
            "make_emulator": "nrtool.emulate.pipeline",
            "resize_image": "nrtool.emulate.pipeline",
            "EMULATORS": "nrtool.emulate.registry",
            "MethodInfo": "nrtool.emulate.registry",
            "capabilities": "nrtool.emulate.registry",
            "describe_methods": "nrtool.emulate.registry",
            "emulator_class": "nrtool.emulate.registry",
            "method_help": "nrtool.emulate.registry",
            "method_names": "nrtool.emulate.registry",
        },
    )
    del lazy_exports
