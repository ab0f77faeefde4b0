"""Per-interval activity of an emulation method, or of real events, on the frame intervals.

Consecutive frames ``t_0 < … < t_n`` define ``n`` intervals ``(t_k, t_{k+1}]``. Frame-image
methods give one event image per interval (the transition to frame ``k + 1``; the extra image of
the first frame of a method that ``emits_first``, M5, is dropped); the events of an
:class:`~nrtool.emulate.base.EventEmulator` (the DVS model) in ``(t_k, t_{k+1}]`` are binned
into interval k. Real events are binned on the same intervals — the windows of
:func:`nrtool.transforms.event_image.event_images_from_events` shifted by 1 µs, because emulated
events carry the time of the frame that ends their interval — keeping per pixel the **net
polarity** #ON − #OFF and the **event count** #ON + #OFF. When the output size differs from a
sensor, event coordinates are mapped to the output cell containing them.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.frames import FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.core.seeding import stage_rng
from nrtool.emulate import EventEmulator, emulate_chunks, make_emulator

__all__ = ["MethodRun", "bin_reference", "emulate_intervals"]


@dataclass(frozen=True, slots=True)
class MethodRun:
    """One method's (or the reference's) per-pixel activity on the comparison intervals.

    Attributes:
        name: method name (``"real"`` for the reference).
        net: int32, shape (n, H, W), net polarity #ON − #OFF per interval and output pixel.
        count: int32, shape (n, H, W), events per interval and output pixel.
        n_on: int64, shape (n,), ON events per interval.
        n_off: int64, shape (n,), OFF events per interval.
        params: the method's full config (empty for the reference).
    """

    name: str
    net: NDArray[np.int32]
    count: NDArray[np.int32]
    n_on: NDArray[np.int64]
    n_off: NDArray[np.int64]
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def n_events(self) -> NDArray[np.int64]:
        """Events per interval, int64 (n,)."""
        return self.n_on + self.n_off

    @property
    def total_events(self) -> int:
        """Events over all intervals."""
        return int(self.n_events.sum())

    @property
    def total_active(self) -> int:
        """Active pixels summed over the intervals."""
        return int(np.count_nonzero(self.count))

    def labels(self) -> NDArray[np.int8]:
        """Event images, int8 (n, H, W): +1 where any ON event, else −1 where any OFF (ON wins)."""
        n_on2 = self.count.astype(np.int64) + self.net  # 2·#ON
        return np.where(n_on2 > 0, 1, np.where(self.count > 0, -1, 0)).astype(np.int8)


def _accumulate(
    events: EventArray, edges: NDArray[np.int64], out: SensorGeometry
) -> tuple[NDArray[np.int32], NDArray[np.int32], NDArray[np.int64], NDArray[np.int64]]:
    """Per-interval net polarity and counts of ``events`` in ``[edges[k], edges[k+1])``."""
    n = len(edges) - 1
    h, w = out.shape
    b = np.searchsorted(edges, events.t, side="right") - 1
    ok = (b >= 0) & (b < n)
    x = events.x[ok].astype(np.int64)
    y = events.y[ok].astype(np.int64)
    if events.sensor != out:
        x = (x * out.width) // events.sensor.width
        y = (y * out.height) // events.sensor.height
    p = events.p[ok]
    flat = b[ok] * (h * w) + y * w + x
    size = n * h * w
    count = np.bincount(flat, minlength=size).astype(np.int32).reshape(n, h, w)
    on = np.bincount(flat[p == 1], minlength=size).astype(np.int32).reshape(n, h, w)
    net = (2 * on - count).astype(np.int32)
    n_on = np.bincount(b[ok][p == 1], minlength=n).astype(np.int64)
    n_off = np.bincount(b[ok][p == 0], minlength=n).astype(np.int64)
    return net, count, n_on, n_off


def emulate_intervals(
    frames: FrameStream,
    method: str,
    params: Mapping[str, Any] | None = None,
    overrides: Iterable[str] = (),
    *,
    seed: int = 0,
    size: SensorGeometry | None = None,
) -> MethodRun:
    """Emulate ``frames`` with one method; activity per interval ``(t_k, t_{k+1}]``.

    Args:
        frames: at least two frames (BGR, RGB or gray), increasing timestamps.
        method: emulator registry name.
        params: config values (harness defaults are not added here).
        overrides: ``KEY=VALUE`` strings on top of ``params``.
        seed: root seed; the generator is ``stage_rng(seed, "compare", method)``.
        size: output sensor size (OR-pooling of event images, coordinate mapping of an event
            emulator's events); None keeps the frame size.

    Returns:
        A :class:`MethodRun` with ``len(frames) − 1`` intervals.
    """
    key = method.strip().lower()
    emu = make_emulator(key, dict(params or {}), stage_rng(seed, "compare", key), overrides)
    out_geo = size or frames.geometry
    chunks = list(emulate_chunks(frames, emu, size=out_geo))
    t = np.asarray(frames.t, np.int64)
    n = len(t) - 1
    if isinstance(emu, EventEmulator):
        ev = EventArray.concat([c.events for c in chunks])
        # The model's events of interval k lie in (t_k, t_{k+1}]: bin on edges shifted by 1 µs.
        net, count, n_on, n_off = _accumulate(ev, t + 1, out_geo)
    else:
        imgs = np.concatenate([c.images.images for c in chunks])
        stamps = np.concatenate([c.images.t for c in chunks])
        if emu.emits_first:
            imgs, stamps = imgs[1:], stamps[1:]
        if len(imgs) != n or not np.array_equal(stamps, t[1:]):
            msg = f"{key}: expected one event image per frame interval"  # pragma: no cover
            raise RuntimeError(msg)
        net = imgs.astype(np.int32)
        count = (imgs != 0).astype(np.int32)
        n_on = np.count_nonzero(imgs > 0, axis=(1, 2)).astype(np.int64)
        n_off = np.count_nonzero(imgs < 0, axis=(1, 2)).astype(np.int64)
    return MethodRun(key, net, count, n_on, n_off, emu.config.model_dump(mode="json"))


def bin_reference(
    events: EventArray, edges_us: NDArray[np.int64], size: SensorGeometry | None = None
) -> MethodRun:
    """Bin real events on the frame intervals ``(edges[k], edges[k+1]]``.

    Args:
        events: time-sorted events.
        edges_us: int64 µs, shape (n + 1,), frame times.
        size: output size; event coordinates are mapped to it when it differs from the sensor.

    Returns:
        The reference as a :class:`MethodRun` named ``"real"``.
    """
    edges = np.asarray(edges_us, np.int64)
    if edges.ndim != 1 or len(edges) < 2 or bool(np.any(np.diff(edges) <= 0)):
        msg = "edges_us must be 1-D, increasing, with at least two entries"
        raise ValueError(msg)
    # (t_k, t_{k+1}]: the convention of emulated events (stamped with the current frame).
    net, count, n_on, n_off = _accumulate(events, edges + 1, size or events.sensor)
    return MethodRun("real", net, count, n_on, n_off)
