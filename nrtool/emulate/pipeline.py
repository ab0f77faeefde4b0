"""Streaming driver: frame chunks → emulator → erosion (E′) → resize (P) → images and events.

Order (``algorithms.md`` §1, §3, §4): the emulator runs at the input resolution; the optional
binary erosion ``s_BE`` is applied at that resolution; the event image is then resized to the
output sensor by OR-pooling (ON wins; ``resize_mode`` picks another rule); finally every
non-zero pixel of the image becomes one event stamped with the **current** frame's timestamp
(M0–M5), in row-major order. The DVS model emits its own interpolated events: erosion keeps the
events of pixels that survive the erosion of that interval's image, and resizing maps each event
to the output cell containing it (exact OR-pooling for integer factors).

Memory is bounded by one input chunk: state is carried from chunk to chunk. When no erosion
runs and the output size divides the input size, M0–M5 emulate and OR-pool in one fused pass
(:func:`pooled_factors`), which gives the same images without the full-resolution one.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.config import build_config
from nrtool.core.events import EventArray
from nrtool.core.frames import EventImageStack, FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.emulate.base import Emulator, EmulatorConfig, EventEmulator, PooledEmulator
from nrtool.emulate.registry import emulator_class
from nrtool.errors import ConfigError, EmulationError
from nrtool.transforms.event_image import (
    RESIZE_MODES,
    ResizeMode,
    binary_erosion,
    resize_event_image,
)

__all__ = [
    "EmulatedChunk",
    "check_options",
    "emulate",
    "emulate_chunks",
    "emulate_events",
    "images_to_events",
    "make_emulator",
    "pooled_factors",
    "resize_image",
]


@dataclass(frozen=True, slots=True)
class EmulatedChunk:
    """The output for one input chunk.

    Attributes:
        images: event images after erosion and resizing, one per emitted frame transition,
            each stamped with its current frame's time (µs).
        events: the same content as events on the output sensor, time-sorted.
        n_frames: input frames consumed by this chunk.
    """

    images: EventImageStack
    events: EventArray
    n_frames: int


def make_emulator(
    method: str | Emulator,
    config: EmulatorConfig | Mapping[str, Any] | None = None,
    rng: np.random.Generator | None = None,
    overrides: Iterable[str] = (),
) -> Emulator:
    """Build an emulator by registry name (case-insensitive) with a validated config.

    Args:
        method: a name of :data:`nrtool.emulate.EMULATORS` (``"m1"``, ``"M5"``, ``"dvs"`` …) or
            an emulator instance (returned as is).
        config: a config instance, or a mapping validated against the method's ``Config``.
        rng: generator for stochastic methods (the DVS model's mismatch and noise).
        overrides: dotted ``KEY=VALUE`` strings applied on top of ``config``.

    Raises:
        UnknownPluginError: no such method (the message lists the methods and close matches).
        ConfigError: an unknown key or a bad value.
        EmulationError: a value the method cannot run with (e.g. M5 with θ < 4).
    """
    if not isinstance(method, str):
        return method
    cls = emulator_class(method)
    model: type[EmulatorConfig] = cls.Config
    overrides = list(overrides)
    if isinstance(config, EmulatorConfig):
        if overrides:
            config = config.model_dump()
        elif not isinstance(config, model):
            msg = f"{method}: expected a {model.__name__}, got {type(config).__name__}"
            raise ConfigError(msg)
    if not isinstance(config, EmulatorConfig):
        config = build_config(model, config or {}, overrides, where=cls.name)
    return cls(config, rng)


def resize_image(
    image: NDArray[np.int8], out_hw: tuple[int, int], mode: ResizeMode = "max"
) -> NDArray[np.int8]:
    """Resize one event image; integer-factor OR-pooling uses a compiled kernel.

    Identical to :func:`nrtool.transforms.event_image.resize_event_image` (tested), faster for
    the common 640×480 → 160×120 case.

    Args:
        image: int8, shape (H, W).
        out_hw: target (rows, cols).
        mode: ``"max"`` (OR-pooling, ON wins), ``"nearest"`` or ``"linear_label"``.

    Returns:
        int8, shape ``out_hw``.
    """
    h, w = image.shape
    oh, ow = out_hw
    if (h, w) == (oh, ow):
        return image
    if mode == "max" and h % oh == 0 and w % ow == 0:
        # Deferred: importing nrtool.emulate must not import numba (~0.2 s) by itself.
        from nrtool.emulate import _kernels as kern

        out = np.empty((oh, ow), np.int8)
        kern.or_pool(np.ascontiguousarray(image), h // oh, w // ow, out)
        return out
    return resize_event_image(image, (oh, ow), mode)


def images_to_events(stack: EventImageStack) -> EventArray:
    """Turn event images into events: one per non-zero pixel, at the image's timestamp.

    Returns:
        Events on ``stack.geometry`` sorted by time, then row, then column.
    """
    k, y, x = np.nonzero(stack.images)
    p = (stack.images[k, y, x] > 0).astype(np.uint8)
    return EventArray(
        x.astype(np.uint16), y.astype(np.uint16), stack.t[k].astype(np.int64), p, stack.geometry
    )


def check_options(erosion: int, size: SensorGeometry | None, resize_mode: str) -> None:
    """Validate the post-processing options (``ConfigError`` naming the option)."""
    if erosion < 0:
        msg = f"erosion must be >= 0 (0 or 1 disables it), got {erosion}"
        raise ConfigError(msg)
    if resize_mode not in RESIZE_MODES:
        msg = f"resize mode must be one of {', '.join(RESIZE_MODES)}, got {resize_mode!r}"
        raise ConfigError(msg)


def pooled_factors(
    emu: Emulator,
    in_hw: tuple[int, ...],
    out_hw: tuple[int, int],
    erosion: int,
    resize_mode: str,
) -> tuple[int, int] | None:
    """The ``(fy, fx)`` of the fused "emulate + OR-pool" step, or None when it does not apply.

    It applies to emulators with ``step_pooled`` (M0–M5) when no erosion runs between emulation
    and resizing (``s_BE <= 1``), the resize rule is OR-pooling (``"max"``) and the output size
    divides the input size; ``(1, 1)`` when the sizes are equal. Otherwise the full-resolution
    image is made, eroded and resized (:func:`resize_image`); both give identical images.
    """
    if erosion > 1 or resize_mode != "max" or not isinstance(emu, PooledEmulator):
        return None
    h, w = int(in_hw[0]), int(in_hw[1])
    oh, ow = int(out_hw[0]), int(out_hw[1])
    if oh < 1 or ow < 1 or h % oh or w % ow:
        return None
    return h // oh, w // ow


def _post(
    image: NDArray[np.int8], erosion: int, out_hw: tuple[int, int], mode: ResizeMode
) -> NDArray[np.int8]:
    if erosion > 1:
        image = binary_erosion(image, erosion)
    return resize_image(image, out_hw, mode)


def _map_events(
    ev: EventArray, image: NDArray[np.int8], erosion: int, out: SensorGeometry
) -> EventArray:
    """Erosion mask and coordinate mapping for directly emitted (DVS) events."""
    if erosion > 1 and len(ev):
        keep = binary_erosion(image, erosion)[ev.y, ev.x] != 0
        ev = ev.select(keep)
    if out == ev.sensor:
        return ev
    x = (ev.x.astype(np.int64) * out.width) // ev.sensor.width
    y = (ev.y.astype(np.int64) * out.height) // ev.sensor.height
    return EventArray(x.astype(np.uint16), y.astype(np.uint16), ev.t, ev.p, out)


def emulate_chunks(
    frames: Iterable[FrameStream] | FrameStream,
    method: str | Emulator = "m1",
    config: EmulatorConfig | Mapping[str, Any] | None = None,
    rng: np.random.Generator | None = None,
    *,
    erosion: int = 0,
    size: SensorGeometry | None = None,
    resize_mode: ResizeMode = "max",
    overrides: Iterable[str] = (),
) -> Iterator[EmulatedChunk]:
    """Emulate a frame stream chunk by chunk, yielding images and events of each chunk.

    Args:
        frames: one :class:`FrameStream` or an iterable of chunks (e.g. ``Recording.frames()``);
            BGR, RGB or gray (converted to BGR).
        method: registry name or emulator instance.
        config: the method's config or a mapping of its fields.
        rng: generator of stochastic methods.
        erosion: binary-erosion structure size ``s_BE`` (0 or 1: off) at input resolution.
        size: output sensor size; None keeps the input resolution.
        resize_mode: ``"max"`` (OR-pooling, default), ``"nearest"`` or ``"linear_label"``.
        overrides: dotted ``KEY=VALUE`` config overrides.

    Yields:
        One :class:`EmulatedChunk` per input chunk (possibly with zero images).

    Raises:
        EmulationError: frames of changing size or decreasing timestamps.
    """
    check_options(erosion, size, resize_mode)
    emu = make_emulator(method, config, rng, overrides)
    chunks: Iterable[FrameStream] = [frames] if isinstance(frames, FrameStream) else frames
    direct = emu if isinstance(emu, EventEmulator) else None
    pooled = emu if isinstance(emu, PooledEmulator) else None
    state: Any = None
    out: SensorGeometry | None = size
    fused: tuple[int, int] | None = None
    last_t: int | None = None
    for chunk in chunks:
        bgr = chunk.to_bgr()
        imgs: list[NDArray[np.int8]] = []
        ts: list[int] = []
        evs: list[EventArray] = []
        for i in range(len(bgr)):
            frame = bgr.frames[i]
            t = int(bgr.t[i])
            if last_t is not None and t < last_t:
                msg = f"frame timestamps decrease: {t} µs after {last_t} µs"
                raise EmulationError(msg)
            last_t = t
            if state is None:
                state = emu.init_state(frame, t)
                geo = SensorGeometry(int(frame.shape[1]), int(frame.shape[0]))
                out = size or geo
                fused = pooled_factors(emu, frame.shape[:2], out.shape, erosion, resize_mode)
                if not emu.emits_first:
                    continue
            target = out if out is not None else SensorGeometry(frame.shape[1], frame.shape[0])
            if direct is not None:
                image, ev, state = direct.step_events(frame, state, t)
                evs.append(_map_events(ev, image, erosion, target))
                image = _post(image, erosion, target.shape, resize_mode)
            elif fused is not None and pooled is not None:
                image, state = pooled.step_pooled(frame, state, fused, t)
            else:
                image, state = emu.step(frame, state, t)
                image = _post(image, erosion, target.shape, resize_mode)
            imgs.append(image)
            ts.append(t)
        if out is None:
            continue
        stack = EventImageStack(
            np.stack(imgs) if imgs else np.zeros((0, *out.shape), np.int8),
            np.asarray(ts, np.int64),
        )
        if direct is not None:
            events = EventArray.concat(evs) if evs else EventArray.empty(out)
        else:
            events = images_to_events(stack)
        yield EmulatedChunk(stack, events, len(bgr))


def emulate(
    frames: Iterable[FrameStream] | FrameStream,
    method: str | Emulator = "m1",
    config: EmulatorConfig | Mapping[str, Any] | None = None,
    rng: np.random.Generator | None = None,
    *,
    erosion: int = 0,
    size: SensorGeometry | None = None,
    resize_mode: ResizeMode = "max",
    overrides: Iterable[str] = (),
) -> Iterator[EventImageStack]:
    """Emulate event images chunk by chunk (see :func:`emulate_chunks` for the arguments).

    Yields:
        One :class:`EventImageStack` per input chunk: int8 (n, H, W) ±1/0 images, each stamped
        with its current frame's time in µs.
    """
    for c in emulate_chunks(
        frames,
        method,
        config,
        rng,
        erosion=erosion,
        size=size,
        resize_mode=resize_mode,
        overrides=overrides,
    ):
        yield c.images


def emulate_events(
    frames: Iterable[FrameStream] | FrameStream,
    method: str | Emulator = "m1",
    config: EmulatorConfig | Mapping[str, Any] | None = None,
    rng: np.random.Generator | None = None,
    *,
    erosion: int = 0,
    size: SensorGeometry | None = None,
    resize_mode: ResizeMode = "max",
    overrides: Iterable[str] = (),
) -> Iterator[EventArray]:
    """Emulate an event stream chunk by chunk (see :func:`emulate_chunks` for the arguments).

    Yields:
        Time-sorted :class:`EventArray` chunks on the output sensor.
    """
    for c in emulate_chunks(
        frames,
        method,
        config,
        rng,
        erosion=erosion,
        size=size,
        resize_mode=resize_mode,
        overrides=overrides,
    ):
        yield c.events
