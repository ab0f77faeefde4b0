"""Columnar event container (``design.md`` §5).

Polarity convention inside nrtool: ``p`` is ``uint8`` with **1 = ON, 0 = OFF** (AEDAT, DSEC,
tonic). Readers and writers convert other conventions (±1, bool, ``{1, 2}`` labels) only at the
I/O boundary. Time is int64 µs, non-decreasing. Columns (not a structured array) because time
windowing by ``searchsorted`` is the hot operation and needs a contiguous ``t``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nrtool.core._arrays import readonly
from nrtool.core.geometry import SensorGeometry

__all__ = ["EVENT_DTYPE", "EventArray"]

#: Structured dtype used by :meth:`EventArray.to_structured` (tonic's field names and order).
EVENT_DTYPE = np.dtype([("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("p", "u1")])


def _column(values: ArrayLike, dtype: type[np.generic], name: str) -> NDArray[Any]:
    arr = np.asarray(values)
    if arr.ndim != 1:
        msg = f"EventArray.{name} must be 1-D, got shape {arr.shape}"
        raise ValueError(msg)
    if arr.dtype != dtype:
        msg = f"EventArray.{name} must be {np.dtype(dtype).name}, got {arr.dtype.name}"
        raise TypeError(msg)
    # a read-only view keeps zero-copy windows cheap; the caller's array stays writable
    return readonly(arr)


@dataclass(frozen=True, slots=True)
class EventArray:
    """Immutable columnar events of one sensor.

    Attributes:
        x: uint16, shape (n,), column (0 = left).
        y: uint16, shape (n,), row (0 = top).
        t: int64 µs, shape (n,), non-decreasing.
        p: uint8, shape (n,), 1 = ON, 0 = OFF.
        sensor: pixel array size; every x < width and y < height.
    """

    x: NDArray[np.uint16]
    y: NDArray[np.uint16]
    t: NDArray[np.int64]
    p: NDArray[np.uint8]
    sensor: SensorGeometry

    def __post_init__(self) -> None:
        x = _column(self.x, np.uint16, "x")
        y = _column(self.y, np.uint16, "y")
        t = _column(self.t, np.int64, "t")
        p = _column(self.p, np.uint8, "p")
        n = len(t)
        if not (len(x) == len(y) == len(p) == n):
            msg = f"EventArray columns differ in length: x {len(x)}, y {len(y)}, t {n}, p {len(p)}"
            raise ValueError(msg)
        if n > 1 and bool(np.any(t[1:] < t[:-1])):
            bad = int(np.argmax(t[1:] < t[:-1])) + 1
            msg = (
                f"EventArray.t must be non-decreasing; "
                f"t[{bad}]={t[bad]} < t[{bad - 1}]={t[bad - 1]}"
            )
            raise ValueError(msg)
        if n:
            if int(x.max()) >= self.sensor.width or int(y.max()) >= self.sensor.height:
                msg = (
                    f"EventArray coordinates exceed the sensor {self.sensor}: "
                    f"max x {int(x.max())}, max y {int(y.max())}"
                )
                raise ValueError(msg)
            if int(p.max()) > 1:
                msg = f"EventArray.p must be 0 (OFF) or 1 (ON), got {int(p.max())}"
                raise ValueError(msg)
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "p", p)

    # ---------------------------------------------------------------- construction
    @classmethod
    def trusted(
        cls,
        x: NDArray[np.uint16],
        y: NDArray[np.uint16],
        t: NDArray[np.int64],
        p: NDArray[np.uint8],
        sensor: SensorGeometry,
    ) -> EventArray:
        """Wrap columns that the caller has already proved valid, without checking them again.

        For decoders that establish every invariant while they decode (dtypes, equal lengths,
        t non-decreasing, x < width, y < height, p in {0, 1}): the checks of the normal
        constructor are one pass over t and three over x, y, p, a measurable share of a fast
        reader's time. Dtypes and shapes are still asserted (cheap); the rest is the caller's
        promise. Anything else builds an ``EventArray`` normally.
        """
        for name, col, dt in (("x", x, np.uint16), ("y", y, np.uint16), ("t", t, np.int64),
                              ("p", p, np.uint8)):  # fmt: skip
            if col.dtype != dt or col.ndim != 1 or len(col) != len(t):
                want = f"{np.dtype(dt).name} of length {len(t)}"
                msg = f"EventArray.trusted: column {name} is not {want}"
                raise ValueError(msg)
        ev: EventArray = object.__new__(cls)
        for name, col in (("x", x), ("y", y), ("t", t), ("p", p)):
            object.__setattr__(ev, name, readonly(col))
        object.__setattr__(ev, "sensor", sensor)
        return ev

    @classmethod
    def empty(cls, sensor: SensorGeometry) -> EventArray:
        """Return an array with no events."""
        return cls(
            np.empty(0, np.uint16),
            np.empty(0, np.uint16),
            np.empty(0, np.int64),
            np.empty(0, np.uint8),
            sensor,
        )

    @classmethod
    def from_arrays(
        cls,
        x: ArrayLike,
        y: ArrayLike,
        t: ArrayLike,
        p: ArrayLike,
        sensor: SensorGeometry,
        *,
        sort: bool = False,
    ) -> EventArray:
        """Build from any numeric arrays, casting to the container dtypes.

        Args:
            x: column indices, shape (n,).
            y: row indices, shape (n,).
            t: timestamps in int µs, shape (n,).
            p: polarity; any value > 0 is ON, else OFF (so ±1, bool and 0/1 all work).
            sensor: pixel array size.
            sort: stable-sort by ``t`` first (readers of unsorted sources).
        """
        xa = np.asarray(x).astype(np.uint16, copy=False)
        ya = np.asarray(y).astype(np.uint16, copy=False)
        ta = np.asarray(t).astype(np.int64, copy=False)
        pa = (np.asarray(p) > 0).astype(np.uint8)
        if sort and ta.size > 1 and bool(np.any(ta[1:] < ta[:-1])):
            order = np.argsort(ta, kind="stable")
            xa, ya, ta, pa = xa[order], ya[order], ta[order], pa[order]
        return cls(xa, ya, ta, pa, sensor)

    @classmethod
    def from_structured(cls, arr: NDArray[np.void], sensor: SensorGeometry) -> EventArray:
        """Build from a structured array with fields ``x, y, t, p`` (tonic layout)."""
        return cls.from_arrays(arr["x"], arr["y"], arr["t"], arr["p"], sensor)

    @staticmethod
    def concat(parts: Sequence[EventArray]) -> EventArray:
        """Concatenate arrays of the same sensor, in order (their times must join up)."""
        if not parts:
            msg = "EventArray.concat needs at least one part"
            raise ValueError(msg)
        sensor = parts[0].sensor
        for q in parts[1:]:
            if q.sensor != sensor:
                msg = f"cannot concat events of sensors {sensor} and {q.sensor}"
                raise ValueError(msg)
        return EventArray(
            np.concatenate([q.x for q in parts]),
            np.concatenate([q.y for q in parts]),
            np.concatenate([q.t for q in parts]),
            np.concatenate([q.p for q in parts]),
            sensor,
        )

    # ---------------------------------------------------------------- access
    def __len__(self) -> int:
        return len(self.t)

    def __repr__(self) -> str:
        span = f", t {int(self.t[0])}…{int(self.t[-1])} µs" if len(self) else ""
        return f"EventArray(n={len(self)}, sensor={self.sensor}{span})"

    @property
    def n_on(self) -> int:
        """Number of ON events."""
        return int(np.count_nonzero(self.p))

    @property
    def n_off(self) -> int:
        """Number of OFF events."""
        return len(self) - self.n_on

    @property
    def t_start_us(self) -> int | None:
        """First timestamp (µs), or None when empty."""
        return int(self.t[0]) if len(self) else None

    @property
    def t_end_us(self) -> int | None:
        """Last timestamp (µs), or None when empty."""
        return int(self.t[-1]) if len(self) else None

    def signed_polarity(self) -> NDArray[np.int8]:
        """Return polarity as int8 ±1 (ON = +1, OFF = −1), shape (n,)."""
        return (self.p.astype(np.int8) * 2 - 1).astype(np.int8)

    def window(self, start_us: int | None = None, stop_us: int | None = None) -> EventArray:
        """Return the events with ``start_us <= t < stop_us`` as zero-copy views."""
        i0 = 0 if start_us is None else int(np.searchsorted(self.t, start_us, side="left"))
        i1 = len(self) if stop_us is None else int(np.searchsorted(self.t, stop_us, side="left"))
        i1 = max(i0, i1)
        return self[i0:i1]

    def __getitem__(self, key: slice) -> EventArray:
        k: object = key
        if not isinstance(k, slice) or (key.step not in (None, 1)):
            msg = "EventArray supports only contiguous slices; use select(mask) otherwise"
            raise TypeError(msg)
        return EventArray(self.x[key], self.y[key], self.t[key], self.p[key], self.sensor)

    def select(self, mask: NDArray[np.bool_]) -> EventArray:
        """Return the events where ``mask`` (bool, shape (n,)) is true; order is kept."""
        m = np.asarray(mask, dtype=bool)
        if m.shape != self.t.shape:
            msg = f"mask shape {m.shape} does not match {len(self)} events"
            raise ValueError(msg)
        return EventArray(self.x[m], self.y[m], self.t[m], self.p[m], self.sensor)

    def to_structured(self) -> NDArray[np.void]:
        """Return a structured copy with fields ``x, y, t, p`` (:data:`EVENT_DTYPE`)."""
        out = np.empty(len(self), dtype=EVENT_DTYPE)
        out["x"], out["y"], out["t"], out["p"] = self.x, self.y, self.t, self.p
        return out

    def equals(self, other: EventArray) -> bool:
        """Return True when both hold identical events on the same sensor."""
        return (
            self.sensor == other.sensor
            and np.array_equal(self.x, other.x)
            and np.array_equal(self.y, other.y)
            and np.array_equal(self.t, other.t)
            and np.array_equal(self.p, other.p)
        )
