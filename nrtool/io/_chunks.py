"""Shared reader plumbing: re-chunk decoded pieces into bounded, time-ordered ``EventArray`` s.

Every reader decodes its container in pieces of whatever size the format dictates (a packet, a
message, a block of records) and pushes them into an :class:`EventChunker`, which

- applies the ``[start_us, stop_us)`` window,
- drops events outside the sensor (with one warning naming the source),
- stable-sorts a chunk whose pieces arrive slightly out of order, and clamps the rare events that
  would step back behind an already emitted chunk (one warning with the count for each repair),
- emits chunks of exactly ``chunk_size`` events (the last may be shorter), so memory is bounded by
  the chunk size and never by the file size.

It also provides :func:`warn_reader`, the one warning category readers use
(:class:`ReaderWarning`), and :class:`StreamStats`, the streaming count/ON/OFF/time-range pass
behind ``nrtool inspect``.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.frames import ColorOrder, FrameStream
from nrtool.core.geometry import SensorGeometry

__all__ = [
    "EventChunker",
    "EventPiece",
    "FrameBatcher",
    "ReaderWarning",
    "StreamStats",
    "warn_reader",
]

#: One decoded piece of events: (x, y, t µs int64, p) columns of equal length.
EventPiece = tuple[NDArray[Any], NDArray[Any], NDArray[Any], NDArray[Any]]


class ReaderWarning(UserWarning):
    """A recording was read only in part or had to be repaired (truncation, disorder, …)."""


def warn_reader(message: str) -> None:
    """Emit a :class:`ReaderWarning` attributed to the caller of the reader."""
    warnings.warn(message, ReaderWarning, stacklevel=3)


class FrameBatcher:
    """Group frames decoded one at a time into :class:`FrameStream` blocks.

    A block holds at most ``chunk_size`` frames of one shape and colour order; a change of either
    starts a new block. Use ``yield from batcher.push(...)`` per frame and ``yield from
    batcher.finish()`` at the end.
    """

    def __init__(self, chunk_size: int) -> None:
        self.chunk_size = max(1, int(chunk_size))
        self._frames: list[NDArray[np.uint8]] = []
        self._times: list[int] = []
        self._color: ColorOrder = "gray"

    def _flush(self) -> FrameStream:
        block = FrameStream(np.stack(self._frames), np.asarray(self._times, np.int64), self._color)
        self._frames, self._times = [], []
        return block

    def push(self, img: NDArray[np.uint8], t_us: int, color: ColorOrder) -> Iterator[FrameStream]:
        """Add one frame (uint8 (H, W) gray or (H, W, 3)) stamped ``t_us``."""
        if self._frames and (color != self._color or self._frames[0].shape != img.shape):
            yield self._flush()
        self._color = color
        self._frames.append(np.ascontiguousarray(img))
        self._times.append(int(t_us))
        if len(self._frames) >= self.chunk_size:
            yield self._flush()

    def finish(self) -> Iterator[FrameStream]:
        """Yield the last, partial block."""
        if self._frames:
            yield self._flush()


class EventChunker:
    """Collect decoded pieces and yield bounded, windowed, time-ordered chunks.

    Args:
        sensor: pixel array of the stream; events outside it are dropped.
        chunk_size: events per emitted chunk (the last may be shorter); must be ≥ 1.
        start_us: window start (inclusive) in µs, or None.
        stop_us: window stop (exclusive) in µs, or None.
        source: the file (and stream) name used in warnings.
    """

    def __init__(
        self,
        sensor: SensorGeometry,
        chunk_size: int,
        start_us: int | None = None,
        stop_us: int | None = None,
        source: str = "",
    ) -> None:
        if chunk_size < 1:
            msg = f"chunk_size must be >= 1, got {chunk_size}"
            raise ValueError(msg)
        self.sensor = sensor
        self.chunk_size = int(chunk_size)
        self.start_us = start_us
        self.stop_us = stop_us
        self.source = source
        self._buf: (
            tuple[NDArray[np.uint16], NDArray[np.uint16], NDArray[np.int64], NDArray[np.uint8]]
            | None
        ) = None
        self._fill = 0
        self._last_t: int | None = None
        self._n_dropped = 0
        self._n_clamped = 0
        self._n_sorted = 0
        self._n_odd_polarity = 0
        #: True once an event at or after ``stop_us`` was seen: monotone sources may stop reading.
        self.past_stop = False

    # ------------------------------------------------------------------ filters
    def _keep(self, t: NDArray[np.int64]) -> NDArray[np.bool_] | None:
        """Window mask of ``t`` (None: keep all)."""
        if self.start_us is None and self.stop_us is None:
            return None
        keep: NDArray[np.bool_] | None = None
        if self.start_us is not None and int(t.min()) < self.start_us:
            keep = t >= self.start_us
        if self.stop_us is not None and int(t.max()) >= self.stop_us:
            after = t >= self.stop_us
            self.past_stop = bool(after[-1])
            keep = ~after if keep is None else keep & ~after
        return keep

    def _inside(self, x: NDArray[Any], y: NDArray[Any]) -> NDArray[np.bool_] | None:
        # max()/min() are cheap checks; the mask is built only when some event falls outside.
        # Signed columns (foreign layouts, float coordinates cast to int64) can be negative,
        # and a negative value must not wrap into a valid uint16 coordinate.
        w, h = self.sensor.width, self.sensor.height
        signed = x.dtype.kind != "u" or y.dtype.kind != "u"
        if (
            int(x.max()) < w
            and int(y.max()) < h
            and (not signed or (int(x.min()) >= 0 and int(y.min()) >= 0))
        ):
            return None
        inside = (x < w) & (y < h)
        if signed:
            inside &= (x >= 0) & (y >= 0)
        self._n_dropped += int(len(x) - np.count_nonzero(inside))
        return inside

    def _buffer(
        self,
    ) -> tuple[NDArray[np.uint16], NDArray[np.uint16], NDArray[np.int64], NDArray[np.uint8]]:
        if self._buf is None:
            c = self.chunk_size
            self._buf = (
                np.empty(c, np.uint16),
                np.empty(c, np.uint16),
                np.empty(c, np.int64),
                np.empty(c, np.uint8),
            )
            self._fill = 0
        return self._buf

    # ------------------------------------------------------------------ input
    def push(
        self,
        x: NDArray[Any],
        y: NDArray[Any],
        t: NDArray[Any],
        p: NDArray[Any],
    ) -> Iterator[EventArray]:
        """Add one decoded piece (copied into the chunk buffer); yield every full chunk.

        Args:
            x: column, any integer dtype, shape (n,).
            y: row, any integer dtype, shape (n,).
            t: int64 µs, shape (n,).
            p: polarity, uint8 0/1 (other dtypes: any value > 0 is ON, so ±1 works), shape (n,).
                A value above 1 is no polarity of any format: it is read as ON and counted in
                a warning.
        """
        if len(t) == 0:
            return
        t = np.asarray(t, dtype=np.int64)
        keep = self._keep(t)
        if keep is not None:
            x, y, t, p = x[keep], y[keep], t[keep], p[keep]
            if len(t) == 0:
                return
        inside = self._inside(x, y)
        if inside is not None:
            x, y, t, p = x[inside], y[inside], t[inside], p[inside]
        if len(p) and (p.dtype != np.uint8 or int(p.max()) > 1):
            self._n_odd_polarity += int(np.count_nonzero(p > 1))  # of the events kept
            p = (p > 0).astype(np.uint8)
        a, n = 0, len(t)
        while a < n:
            bx, by, bt, bp = self._buffer()
            k = min(n - a, self.chunk_size - self._fill)
            f = self._fill
            bx[f : f + k], by[f : f + k], bt[f : f + k], bp[f : f + k] = (
                x[a : a + k],
                y[a : a + k],
                t[a : a + k],
                p[a : a + k],
            )
            self._fill += k
            a += k
            if self._fill == self.chunk_size:
                yield self._emit()

    def push_into(
        self,
        n: int,
        fill: Callable[
            [NDArray[np.uint16], NDArray[np.uint16], NDArray[np.int64], NDArray[np.uint8]], Any
        ],
    ) -> Iterator[EventArray]:
        """Let ``fill(x, y, t, p)`` decode ``n`` events straight into the chunk buffer.

        The views passed to ``fill`` are uint16, uint16, int64 µs and uint8 (0/1) of length
        ``n``; this saves the copy of :meth:`push` when the piece fits the current chunk.
        """
        if n == 0:
            return
        self._buffer()
        if self._fill + n > self.chunk_size:
            tmp = (
                np.empty(n, np.uint16),
                np.empty(n, np.uint16),
                np.empty(n, np.int64),
                np.empty(n, np.uint8),
            )
            fill(*tmp)
            yield from self.push(*tmp)
            return
        bx, by, bt, bp = self._buffer()
        f = self._fill
        views = (bx[f : f + n], by[f : f + n], bt[f : f + n], bp[f : f + n])
        fill(*views)
        mask = self._keep(views[2])
        inside = self._inside(views[0], views[1])
        if inside is not None:
            mask = inside if mask is None else mask & inside
        m = n
        if mask is not None:
            m = int(np.count_nonzero(mask))
            for v in views:
                v[:m] = v[mask]
        self._fill += m
        if self._fill == self.chunk_size:
            yield self._emit()

    # ------------------------------------------------------------------ output
    def _emit(self) -> EventArray:
        if self._buf is None:  # pragma: no cover - only called with a filled buffer
            msg = "EventChunker has no buffer to emit"
            raise RuntimeError(msg)
        count = self._fill
        bx, by, bt, bp = self._buf
        x, y, t, p = bx[:count], by[:count], bt[:count], bp[:count]
        if count < self.chunk_size // 4:
            # a short last chunk: copy it so the full-size buffer is not kept alive
            x, y, t, p = x.copy(), y.copy(), t.copy(), p.copy()
        self._buf = None
        self._fill = 0
        if count > 1 and bool(np.any(t[1:] < t[:-1])):
            # Sources such as merged bag topics can be locally out of order; a stable sort
            # keeps the order of equal timestamps. Counted: the events that arrive after a
            # later timestamp (below the running maximum).
            self._n_sorted += int(np.count_nonzero(t < np.maximum.accumulate(t)))
            order = np.argsort(t, kind="stable")
            x, y, t, p = x[order], y[order], t[order], p[order]
        if self._last_t is not None and len(t) and int(t[0]) < self._last_t:
            low = t < self._last_t
            self._n_clamped += int(np.count_nonzero(low))
            np.maximum(t, self._last_t, out=t)
        out = EventArray(x, y, t, p, self.sensor)  # validates order, ranges and dtypes
        if len(t):
            self._last_t = int(t[-1])
        return out

    def feed(self, pieces: Iterable[EventPiece]) -> Iterator[EventArray]:
        """:meth:`push` each ``(x, y, t, p)`` piece until one passes ``stop_us``, then finish.

        The whole read loop of a reader whose decoder yields pieces; ``pieces`` is not consumed
        past the window's end (a generator stops decoding there).
        """
        for x, y, t, p in pieces:
            yield from self.push(x, y, t, p)
            if self.past_stop:
                break
        yield from self.finish()

    def finish(self) -> Iterator[EventArray]:
        """Yield the remaining events and emit the repair warnings, once each."""
        if self._fill:
            yield self._emit()
        where = f"{self.source}: " if self.source else ""
        if self._n_dropped:
            warn_reader(f"{where}dropped {self._n_dropped} events outside the {self.sensor} sensor")
        if self._n_sorted:
            warn_reader(f"{where}{self._n_sorted} events out of time order were re-sorted")
        if self._n_odd_polarity:
            warn_reader(
                f"{where}{self._n_odd_polarity} events with a polarity above 1 (expected 0 = OFF "
                "or 1 = ON) were read as ON"
            )
        if self._n_clamped:
            warn_reader(
                f"{where}{self._n_clamped} events stepped back in time across chunks; "
                "their timestamps were clamped to keep the stream ordered"
            )


@dataclass
class StreamStats:
    """Running totals of an event stream (count, ON/OFF split, first/last timestamp)."""

    count: int = 0
    n_on: int = 0
    t_start_us: int | None = None
    t_end_us: int | None = None

    def add(self, ev: EventArray) -> None:
        """Account one chunk."""
        if not len(ev):
            return
        self.count += len(ev)
        self.n_on += ev.n_on
        if self.t_start_us is None:
            self.t_start_us = int(ev.t[0])
        self.t_end_us = int(ev.t[-1])

    @property
    def n_off(self) -> int:
        """OFF events."""
        return self.count - self.n_on
