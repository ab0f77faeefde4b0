"""Foreign HDF5 event layouts: DSEC, v2e, event_utils, MVSEC (full and window excerpts).

``formats.md`` §9. The layout is detected from the datasets present (never from the file name):

==================  ==========================================================================
layout              datasets
==================  ==========================================================================
``dsec``            group ``events`` with ``x, y, t, p``; ``t`` uint32 µs plus a ``t_offset``
                    scalar (root or group); ``ms_to_idx`` speeds up windows. 640×480.
``event_utils``     ``events/xs, ys, ts`` (float64 s), ``ps`` (bool); ``images/image%09d`` with
                    attribute ``timestamp`` (s); root attribute ``sensor_resolution`` (H, W).
``v2e``             dataset ``events`` (N, 4) unsigned ``[t µs, x, y, p]``; optional ``frame``
                    (n, H, W) uint8 with ``frame_ts`` (µs).
``mvsec-excerpt``   ``events`` float64 (N, 4) ``[x, y, t s, p ±1]``; ``image1``/``image2`` the
                    frames bounding the window at ``start``/``stop`` (s). 346×260.
``mvsec``           ``davis/{left,right}/events`` float64 (N, 4) ``[x, y, t s, p ±1]``,
                    ``image_raw`` (n, 260, 346) with ``image_raw_ts`` (s).
``table-xytp``      any other (N, 4) ``events`` table: the time column is the one that is
                    non-decreasing (column 2: ``[x, y, t, p]``, column 0: ``[t, x, y, p]``);
                    seconds when fractional, else µs.
==================  ==========================================================================

Float seconds are converted to µs by rounding (``core.units.s_to_us``). Reading is by row
slices of at most the chunk size, and time windows are found by binary search on the time
dataset (or DSEC's ``ms_to_idx``), so neither memory nor seek time grows with the file.

DSEC files are Blosc-compressed: ``hdf5plugin`` (a dependency of nrtool) is imported before
any file is opened, so its filters (Blosc, Blosc2, Zstd, LZ4, bitshuffle, …) are available.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.frames import ColorOrder, FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.core.units import s_to_us
from nrtool.errors import ReaderError
from nrtool.io._chunks import EventChunker, warn_reader
from nrtool.io.base import Recording, StreamInfo, window_slice
from nrtool.io.hdf5.checks import check_dataset, check_links, int_attr, read_slice

__all__ = ["ForeignHdf5Recording", "detect_layout", "to_frames"]

_READ_ROWS = 1 << 20
Cols = tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]


def _columns(
    g: Any, names: tuple[str, ...], path: Path, kinds: tuple[str, ...]
) -> tuple[list[Any], int]:
    """Check 1-D columns of one length; return them and the length."""
    cols = []
    for k, kind in zip(names, kinds, strict=True):
        if k not in g:
            msg = f"{path}: missing dataset {g.name.rstrip('/')}/{k}"
            raise ReaderError(msg)
        cols.append(check_dataset(g[k], path, ndim=(1,), kinds=kind))
    n = int(cols[2].shape[0])  # the time column
    for c in cols:
        if int(c.shape[0]) != n:
            msg = f"{path}: dataset {c.name} has {c.shape[0]} rows, {cols[2].name} has {n}"
            raise ReaderError(msg)
    return cols, n


def _seconds_to_us(v: NDArray[Any], ds: Any, path: Path) -> NDArray[np.int64]:
    """Float seconds → int64 µs, refusing NaN, infinities and values beyond ±10⁶ years."""
    arr = np.asarray(v, np.float64)
    if len(arr) and not bool(np.all(np.abs(arr) < 3.0e13)):  # also False for NaN
        bad = arr[~(np.abs(arr) < 3.0e13)][0]
        msg = f"{path}: dataset {ds.name} holds the time {bad} s, not a finite time"
        raise ReaderError(msg)
    return s_to_us(arr)


@dataclass
class _EventSource:
    """One event stream of a foreign layout: row count, a row-slice decoder, a time probe."""

    name: str
    n: int
    read: Callable[[int, int], Cols]
    time_at: Callable[[int], int]
    sensor: SensorGeometry | None
    index: Callable[[int], tuple[int, int]] | None = None  # bound for the bisection
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class _FrameSource:
    name: str
    t: NDArray[np.int64]
    load: Callable[[int, int], NDArray[np.uint8]]
    shape: tuple[int, ...]


def _slicer(ds: Any) -> Callable[[int, int], NDArray[np.uint8]]:
    def load(a: int, b: int) -> NDArray[np.uint8]:
        return np.asarray(ds[a:b])

    return load


def detect_layout(h5: Any) -> str | None:
    """Return the layout name of an open h5py file, or None when no event layout matches."""
    if "events" in h5 and isinstance(h5["events"], h5py.Group):
        g = h5["events"]
        if all(k in g for k in ("x", "y", "t", "p")):
            return "dsec"
        if all(k in g for k in ("xs", "ys", "ts", "ps")):
            return "event_utils"
        return None
    if "davis" in h5 and any(f"davis/{side}/events" in h5 for side in ("left", "right")):
        return "mvsec"
    if "events" in h5:
        ds = h5["events"]
        if ds.ndim == 2 and ds.shape[1] >= 4:
            if "image1" in h5 or ("start" in h5 and "stop" in h5):
                return "mvsec-excerpt"
            if ds.dtype.kind in "ui" and (
                "frame" in h5 or "frame_ts" in h5 or ds.dtype.kind == "u"
            ):
                return "v2e"
            return "table-xytp"
    return None


def _attr_sensor(path: Path, *objs: Any) -> SensorGeometry | None:
    for o in objs:
        a = o.attrs
        if "width" in a and "height" in a:
            return SensorGeometry(
                int_attr(o, "width", path, 1, 65536), int_attr(o, "height", path, 1, 65536)
            )
        if "sensor_resolution" in a:
            r = np.asarray(a["sensor_resolution"]).ravel()
            if r.dtype.kind not in "uif" or len(r) < 2 or not bool(np.all(np.isfinite(r[:2]))):
                msg = f"{path}: attribute 'sensor_resolution' is {r!r}, expected (height, width)"
                raise ReaderError(msg)
            h, w = int(r[0]), int(r[1])  # event_utils stores (height, width)
            if not (1 <= h <= 65536 and 1 <= w <= 65536) or h != r[0] or w != r[1]:
                msg = f"{path}: attribute 'sensor_resolution' is {r[:2]}, expected 1..65536 each"
                raise ReaderError(msg)
            return SensorGeometry(w, h)
    return None


def _bisect(src: _EventSource, value: int) -> int:
    """First row with t >= value (rows are time-ordered), by binary search on single rows."""
    lo, hi = 0, src.n
    if src.index is not None:
        a, b = src.index(value)
        # Trust the index only where it brackets the value (layouts differ in its origin);
        # entries outside [0, n] are damage, and the binary search below needs no index.
        if not 0 <= a <= b <= src.n:
            if not src.extra.get("_index_warned"):
                src.extra["_index_warned"] = True
                warn_reader(
                    f"{src.extra.get('_path', '')}: ms_to_idx is damaged (entries {a}..{b} "
                    f"outside 0..{src.n}); windows are found by binary search on t"
                )
        elif (a == 0 or src.time_at(a - 1) < value) and (b >= src.n or src.time_at(b) >= value):
            lo, hi = a, max(a, b)
    while lo < hi:
        mid = (lo + hi) // 2
        if src.time_at(mid) < value:
            lo = mid + 1
        else:
            hi = mid
    return lo


class ForeignHdf5Recording(Recording):
    """An HDF5 event file in one of the foreign layouts of this module."""

    format = "hdf5"

    def __init__(self, path: str | Path, layout: str | None = None) -> None:
        super().__init__(path)
        try:
            self._h5 = h5py.File(self.path, "r")
        except OSError as err:
            msg = f"{self.path}: not a readable HDF5 file ({err})"
            raise ReaderError(msg) from None
        try:
            check_links(self._h5, self.path)
            self.layout = layout or detect_layout(self._h5)
            if self.layout is None:
                names = ", ".join(sorted(self._h5.keys())[:12]) or "none"
                msg = (
                    f"{self.path}: HDF5 file with no known event layout (top-level names: "
                    f"{names}; expected nrtool, DSEC, v2e, event_utils or MVSEC datasets)"
                )
                raise ReaderError(msg)  # noqa: TRY301 - the handler only closes the file
            self.format = f"hdf5-{self.layout}"
            opener = getattr(self, f"_open_{self.layout.replace('-', '_')}")
            try:
                self._events, self._frames = opener()
            except (ValueError, TypeError, KeyError, IndexError) as err:
                # the checks above name the field; this is the net for the shapes they miss
                msg = f"{self.path}: malformed {self.layout} layout ({err})"
                raise ReaderError(msg) from err
        except BaseException:
            self._h5.close()
            raise
        self._streams: list[StreamInfo] | None = None

    # ------------------------------------------------------------------ layouts
    def _open_dsec(self) -> tuple[list[_EventSource], list[_FrameSource]]:
        h5, g, path = self._h5, self._h5["events"], self.path
        off_ds = g["t_offset"] if "t_offset" in g else h5.get("t_offset")
        t_off = 0
        if off_ds is not None:
            check_dataset(off_ds, path, ndim=(0, 1), kinds="ui")
            off = np.asarray(off_ds[()]).ravel()
            if off.size != 1 or abs(int(off[0])) >= 1 << 62:
                msg = f"{path}: dataset {off_ds.name} is {off}, expected one integer in µs"
                raise ReaderError(msg)
            t_off = int(off[0])
        cols, n = _columns(g, ("x", "y", "t", "p"), path, ("ui", "ui", "ui", "uib"))

        def read(a: int, b: int) -> Cols:
            x, y, t, p = (read_slice(c, slice(a, b), path) for c in cols)
            return (
                x.astype(np.int64),
                y.astype(np.int64),
                t.astype(np.int64) + t_off,
                (p > 0).astype(np.int64),
            )

        ms = g["ms_to_idx"] if "ms_to_idx" in g else h5.get("ms_to_idx")
        index = None
        if ms is not None:
            check_dataset(ms, path)
            if ms.ndim != 1 or ms.dtype.kind not in "ui":
                warn_reader(
                    f"{path}: {ms.name} is damaged ({ms.dtype} {ms.shape}, expected 1-D "
                    "integers); windows are found by binary search on t"
                )
                ms = None
        if ms is not None and len(ms):
            n_ms = len(ms)

            def index(value: int) -> tuple[int, int]:
                k = (value - t_off) // 1000
                if k < 0:
                    return 0, 0
                if k >= n_ms:
                    return int(ms[n_ms - 1]), n
                return int(ms[k]), int(ms[k + 1]) if k + 1 < n_ms else n

        sensor = _attr_sensor(path, h5, g)
        src = _EventSource(
            "events", n, read, lambda i: int(cols[2][i]) + t_off, sensor, index, {"t_offset": t_off}
        )
        src.extra["_path"] = str(path)
        if sensor is None and n:
            src.sensor = self._extent(src, default=SensorGeometry(640, 480))
        return [src], []

    def _open_event_utils(self) -> tuple[list[_EventSource], list[_FrameSource]]:
        h5, g, path = self._h5, self._h5["events"], self.path
        cols, n = _columns(g, ("xs", "ys", "ts", "ps"), path, ("uif", "uif", "uif", "uifb"))

        def read(a: int, b: int) -> Cols:
            x, y, t, p = (read_slice(c, slice(a, b), path) for c in cols)
            return (
                _coord(x),
                _coord(y),
                _seconds_to_us(t, cols[2], path),
                (p > 0).astype(np.int64),
            )

        def time_at(i: int) -> int:
            return int(_seconds_to_us(np.asarray([cols[2][i]]), cols[2], path)[0])

        src = _EventSource("events", n, read, time_at, _attr_sensor(path, h5, g))
        frames: list[_FrameSource] = []
        if "images" in h5:
            ig = h5["images"]
            names = sorted(ig.keys())
            for k in names:
                check_dataset(ig[k], path, ndim=(2, 3), kinds="uif")
            raw = np.asarray([ig[k].attrs.get("timestamp", np.nan) for k in names], np.float64)
            if len(raw) and not bool(np.all(np.abs(raw) < 3.0e13)):
                bad = names[int(np.argmin(np.abs(raw) < 3.0e13))]
                msg = f"{path}: images/{bad} has no finite attribute 'timestamp' (seconds)"
                raise ReaderError(msg)
            ts = s_to_us(raw)
            order = np.argsort(ts, kind="stable")
            n_late = int(np.count_nonzero(ts < np.maximum.accumulate(ts))) if len(ts) else 0
            if n_late:
                warn_reader(f"{path}: {n_late} frames out of time order were re-sorted")
            names = [names[i] for i in order]
            if names:
                frames.append(
                    _FrameSource(
                        "frames",
                        ts[order],
                        lambda a, b: np.stack([np.asarray(ig[k][()]) for k in names[a:b]]),
                        tuple(ig[names[0]].shape),
                    )
                )
        self._default_sensor(src, frames)
        return [src], frames

    def _table(
        self, ds: Any, order: tuple[int, int, int, int], seconds: bool
    ) -> tuple[Callable[[int, int], Cols], Callable[[int], int]]:
        ix, iy, it, ip = order
        path = self.path

        check_dataset(ds, path, ndim=(2,), kinds="uif")
        if ds.shape[1] < 4:
            msg = f"{path}: dataset {ds.name} has shape {ds.shape}, expected (N, 4) rows"
            raise ReaderError(msg)

        def times(v: NDArray[Any]) -> NDArray[np.int64]:
            if seconds:
                return _seconds_to_us(v, ds, path)
            if v.dtype.kind == "f":
                # integer µs stored as floats: refuse what int64 cannot hold (NaN, inf)
                return _seconds_to_us(np.asarray(v, np.float64) / 1e6, ds, path)
            return np.asarray(v).astype(np.int64)

        def read(a: int, b: int) -> Cols:
            rows = read_slice(ds, slice(a, b), path)
            return (
                _coord(rows[:, ix]),
                _coord(rows[:, iy]),
                times(rows[:, it]),
                (rows[:, ip] > 0).astype(np.int64),
            )

        def time_at(i: int) -> int:
            return int(times(np.asarray([ds[i, it]]))[0])

        return read, time_at

    def _open_v2e(self) -> tuple[list[_EventSource], list[_FrameSource]]:
        h5 = self._h5
        ds = h5["events"]
        read, time_at = self._table(ds, (1, 2, 0, 3), seconds=False)
        frames: list[_FrameSource] = []
        if "frame" in h5 and "frame_ts" in h5:
            fd = check_dataset(h5["frame"], self.path, ndim=(3, 4), kinds="uif")
            fts = check_dataset(h5["frame_ts"], self.path, ndim=(1,), kinds="ui")
            ft = np.asarray(fts[()]).astype(np.int64)
            _same_length(fd, fts, self.path)
            frames.append(
                _FrameSource("frames", ft, lambda a, b: np.asarray(fd[a:b]), tuple(fd.shape[1:]))
            )
        src = _EventSource("events", int(ds.shape[0]), read, time_at, _attr_sensor(self.path, h5))
        self._default_sensor(src, frames)
        return [src], frames

    def _open_mvsec_excerpt(self) -> tuple[list[_EventSource], list[_FrameSource]]:
        h5 = self._h5
        ds = h5["events"]
        read, time_at = self._table(ds, (0, 1, 2, 3), seconds=True)
        frames: list[_FrameSource] = []
        imgs = [k for k in ("image1", "image2") if k in h5]
        times = {"image1": "start", "image2": "stop"}
        if imgs and all(times[k] in h5 for k in imgs):
            ft = s_to_us([float(h5[times[k]][()]) for k in imgs])
            frames.append(
                _FrameSource(
                    "frames",
                    ft,
                    lambda a, b: np.stack([np.asarray(h5[k][()]) for k in imgs[a:b]]),
                    tuple(h5[imgs[0]].shape),
                )
            )
        sensor = (
            SensorGeometry(frames[0].shape[1], frames[0].shape[0])
            if frames
            else SensorGeometry(346, 260)
        )
        extra = {k: float(h5[k][()]) for k in ("start", "stop") if k in h5}
        return [
            _EventSource("events", int(ds.shape[0]), read, time_at, sensor, extra=extra)
        ], frames

    def _open_mvsec(self) -> tuple[list[_EventSource], list[_FrameSource]]:
        h5 = self._h5
        evs: list[_EventSource] = []
        frames: list[_FrameSource] = []
        for side in ("left", "right"):
            if f"davis/{side}/events" not in h5:
                continue
            g = h5[f"davis/{side}"]
            ds = g["events"]
            read, time_at = self._table(ds, (0, 1, 2, 3), seconds=True)
            name = "events" if not evs else f"events_{side}"
            sensor = SensorGeometry(346, 260)
            if "image_raw" in g and "image_raw_ts" in g:
                fd = check_dataset(g["image_raw"], self.path, ndim=(3, 4), kinds="uif")
                fts = check_dataset(g["image_raw_ts"], self.path, ndim=(1,), kinds="uif")
                _same_length(fd, fts, self.path)
                ft = _seconds_to_us(np.asarray(fts[()]), fts, self.path)
                frames.append(
                    _FrameSource(
                        "frames" if not frames else f"frames_{side}",
                        ft,
                        _slicer(fd),
                        tuple(fd.shape[1:]),
                    )
                )
                sensor = SensorGeometry(int(fd.shape[2]), int(fd.shape[1]))
            evs.append(
                _EventSource(name, int(ds.shape[0]), read, time_at, sensor, extra={"camera": side})
            )
        return evs, frames

    def _open_table_xytp(self) -> tuple[list[_EventSource], list[_FrameSource]]:
        h5 = self._h5
        ds = check_dataset(h5["events"], self.path, ndim=(2,), kinds="uif")
        if ds.shape[1] < 4:
            msg = f"{self.path}: dataset {ds.name} has shape {ds.shape}, expected (N, 4) rows"
            raise ReaderError(msg)
        head = np.asarray(ds[: min(int(ds.shape[0]), 10_000)], np.float64)
        order: tuple[int, int, int, int] = (0, 1, 2, 3)
        it = 2
        if len(head) > 1 and not bool(np.all(np.diff(head[:, 2]) >= 0)):
            if bool(np.all(np.diff(head[:, 0]) >= 0)):
                order, it = (1, 2, 0, 3), 0
            else:
                msg = f"{self.path}: events table has no non-decreasing time column (0 or 2)"
                raise ReaderError(msg)
        seconds = bool(len(head)) and bool(np.any(head[:, it] != np.floor(head[:, it])))
        read, time_at = self._table(ds, order, seconds)
        src = _EventSource(
            "events",
            int(ds.shape[0]),
            read,
            time_at,
            _attr_sensor(self.path, h5),
            extra={"columns": "txyp" if it == 0 else "xytp", "time_unit": "s" if seconds else "us"},
        )
        if src.sensor is None:
            src.sensor = self._extent(src)
        return [src], []

    def _default_sensor(self, src: _EventSource, frames: list[_FrameSource]) -> None:
        """A source without sensor attributes: the frames' size, else the events' extent."""
        if src.sensor is None:
            src.sensor = (
                SensorGeometry(frames[0].shape[1], frames[0].shape[0])
                if frames
                else self._extent(src)
            )

    def _extent(self, src: _EventSource, default: SensorGeometry | None = None) -> SensorGeometry:
        """Sensor size from the data (a streaming pass) when the file does not state it."""
        mx = my = 0
        for a in range(0, src.n, _READ_ROWS):
            x, y, _, _ = src.read(a, min(src.n, a + _READ_ROWS))
            if len(x):
                mx, my = max(mx, int(x.max())), max(my, int(y.max()))
        if default is not None and mx < default.width and my < default.height:
            return default
        size = SensorGeometry(mx + 1, my + 1)
        warn_reader(f"{self.path}: no sensor size in the file; using {size} from the data")
        return size

    # ------------------------------------------------------------------ Recording
    @property
    def streams(self) -> list[StreamInfo]:
        """Event streams (count and time range from the datasets) and frame streams."""
        if self._streams is None:
            out = []
            for s in self._events:
                out.append(  # noqa: PERF401 - two loops read clearer than one comprehension
                    StreamInfo(
                        s.name,
                        "events",
                        count=s.n,
                        sensor=s.sensor,
                        t_start_us=s.time_at(0) if s.n else None,
                        t_end_us=s.time_at(s.n - 1) if s.n else None,
                        msg_type=self.layout,
                        extra=dict(s.extra),
                    )
                )
            for f in self._frames:
                out.append(  # noqa: PERF401
                    StreamInfo(
                        f.name,
                        "frames",
                        count=len(f.t),
                        sensor=SensorGeometry(int(f.shape[1]), int(f.shape[0])),
                        t_start_us=int(f.t[0]) if len(f.t) else None,
                        t_end_us=int(f.t[-1]) if len(f.t) else None,
                        msg_type=f"{self.layout} uint8",
                    )
                )
            self._streams = out
        return self._streams

    @property
    def metadata(self) -> dict[str, Any]:
        """Layout name and root attributes."""
        attrs = {
            k: (v.item() if isinstance(v, np.generic) else v) for k, v in self._h5.attrs.items()
        }
        return {"layout": self.layout, "attrs": attrs}

    def _iter_events(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[EventArray]:
        src = next(s for s in self._events if s.name == info.name)
        if src.sensor is None:  # pragma: no cover - every layout sets it
            src.sensor = self._extent(src)
        i0 = 0 if start_us is None else _bisect(src, int(start_us))
        i1 = src.n if stop_us is None else max(i0, _bisect(src, int(stop_us)))
        ch = EventChunker(src.sensor, chunk_size, start_us, stop_us, f"{self.path}:{src.name}")
        step = max(1, min(chunk_size, _READ_ROWS))
        for a in range(i0, i1, step):
            x, y, t, p = src.read(a, min(i1, a + step))
            yield from ch.push(x, y, t, p)
        yield from ch.finish()

    def _iter_frames(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[FrameStream]:
        f = next(s for s in self._frames if s.name == info.name)
        sl = window_slice(f.t, start_us, stop_us)
        for a in range(sl.start, sl.stop, chunk_size):
            b = min(a + chunk_size, sl.stop)
            yield to_frames(f.load(a, b), f.t[a:b], self.path)

    def close(self) -> None:
        """Close the HDF5 file."""
        if self._h5.id.valid:
            self._h5.close()


def _coord(v: NDArray[Any]) -> NDArray[np.int64]:
    """Pixel coordinates as int64; NaN and infinities become -1, which the chunker drops."""
    if v.dtype.kind == "f":
        v = np.where(np.isfinite(v) & (np.abs(v) < 1 << 30), v, -1)
    return np.asarray(v).astype(np.int64)


def _same_length(data: Any, t: Any, path: Path) -> None:
    if int(data.shape[0]) != int(t.shape[0]):
        msg = f"{path}: dataset {data.name} has {data.shape[0]} frames, {t.name} has {t.shape[0]}"
        raise ReaderError(msg)


def to_frames(data: NDArray[Any], t: NDArray[np.int64], path: Path) -> FrameStream:
    """Frames (N, H, W[, 3]) of any integer or float dtype as uint8 gray/BGR at times t (µs)."""
    arr = np.asarray(data)
    if arr.dtype == np.uint16:
        arr = arr >> 8
    elif arr.dtype.kind == "f":
        arr = np.clip(np.rint(arr * (255.0 if float(arr.max(initial=0)) <= 1.0 else 1.0)), 0, 255)
    arr = arr.astype(np.uint8, copy=False)
    color: ColorOrder = "gray"
    if arr.ndim == 4:
        arr = arr[..., :3]
        color = "bgr"
    elif arr.ndim != 3:
        msg = f"{path}: frames of shape {arr.shape[1:]} are neither (H, W) nor (H, W, 3)"
        raise ReaderError(msg)
    return FrameStream(np.ascontiguousarray(arr), t, color)
