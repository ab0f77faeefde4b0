"""nrtool's HDF5 event format (the interchange format of every stage).

Layout (version 1)::

    /events/x  uint16 (n,)   chunked, byte-shuffled and compressed (Blosc-LZ4 by default)
    /events/y  uint16 (n,)
    /events/t  int64  (n,)   µs
    /events/p  uint8  (n,)   1 = ON, 0 = OFF
    /events/ms_to_idx uint64 (m,)  entry k = first index with t - t0 ≥ k ms (DSEC-style index)
    /frames/data uint8 (N, H, W[, 3])   optional, with attribute ``color``
    /frames/t    int64 (N,) µs
    root attributes: format = "nrtool-events", format_version = 1, width, height,
        time_unit = "us", producer = "nrtool <version>", source, source_sha256,
        polarity = "1=ON,0=OFF", and (emulated data) method and params_json.

The ``events/{x,y,t,p}`` group is what DSEC-style readers (tonic, dsec tools) expect; t is int64
instead of DSEC's uint32 + ``t_offset`` so that absolute µs timestamps survive (a ``t_offset`` of
0 is written for those readers).

Compression: Blosc with LZ4 and byte shuffling by default (the filter DSEC uses, through the
``hdf5plugin`` package, which nrtool depends on and imports before opening any file). It reads
at over 100 M events/s on one core, about 3.5× gzip's 33 M events/s, for a file about 1.4× the
size of gzip's. ``compression="gzip"`` gives files that any HDF5 tool reads without plugins;
``"lzf"`` and ``"none"`` are also available.

Files are written under a temporary name in the destination folder and renamed when complete,
so an interrupted write never leaves a file that looks complete.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import h5py
import hdf5plugin
import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.frames import ColorOrder, FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError, WriterError
from nrtool.io.base import (
    DEFAULT_CHUNK_EVENTS,
    DEFAULT_CHUNK_FRAMES,
    EventWriter,
    Recording,
    StreamInfo,
    window_slice,
)

__all__ = [
    "COMPRESSIONS",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "Hdf5EventWriter",
    "NrtoolHdf5Recording",
    "frames_chunks",
    "is_nrtool_hdf5",
    "open_hdf5",
    "read_events_h5",
    "write_events_h5",
]

FORMAT_NAME = "nrtool-events"
FORMAT_VERSION = 1
_CHUNK = 1 << 16  # events per HDF5 chunk: 64 k events ≈ 0.8 MB, a good gzip/seek trade-off
_COLUMNS: tuple[tuple[str, type[np.generic]], ...] = (
    ("x", np.uint16),
    ("y", np.uint16),
    ("t", np.int64),
    ("p", np.uint8),
)


COMPRESSIONS = ("blosc-lz4", "gzip", "lzf", "none")


def _filter_kwargs(compression: str | None) -> dict[str, Any]:
    """h5py ``create_dataset`` keyword arguments for a compression name."""
    if compression in (None, "none"):
        return {}
    if compression == "blosc-lz4":
        return dict(hdf5plugin.Blosc(cname="lz4", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE))
    if compression in ("gzip", "lzf"):
        return {"compression": compression, "shuffle": True}
    msg = f"compression must be one of {', '.join(COMPRESSIONS)}, got {compression!r}"
    raise WriterError(msg)


def _producer() -> str:
    from nrtool import __version__

    return f"nrtool {__version__}"


def _attr_value(v: Any) -> Any:
    if v is None:
        return "null"
    if isinstance(v, (str, int, float, bool, np.integer, np.floating)):
        return v
    return json.dumps(v, default=str)


class Hdf5EventWriter(EventWriter):
    """Streaming writer: append event (and frame) chunks with bounded memory.

    Use as a context manager. On a clean exit the temporary file is renamed to ``path``; on an
    exception it is removed, and an existing ``path`` is left untouched
    (:class:`~nrtool.io.base.EventWriter`).

    Args:
        path: destination ``.h5`` file.
        sensor: pixel array size of the events.
        attrs: extra root attributes (``source``, ``method``, ``params``…); non-scalars are
            stored as JSON strings.
        compression: ``"blosc-lz4"`` (default), ``"gzip"``, ``"lzf"`` or ``"none"``/None.
        overwrite: replace an existing file; otherwise an existing file is an error.
    """

    format_name = "nrtool HDF5"

    def __init__(
        self,
        path: str | Path,
        sensor: SensorGeometry,
        attrs: Mapping[str, Any] | None = None,
        *,
        compression: str | None = "blosc-lz4",
        overwrite: bool = True,
    ) -> None:
        self._filters = _filter_kwargs(compression)
        super().__init__(path, sensor, overwrite=overwrite)
        self._attrs = dict(attrs or {})
        self._h5: h5py.File | None = None
        self._n_on = 0
        self._t0: int | None = None
        self._ms_index: list[int] = []

    def update_attrs(self, attrs: Mapping[str, Any]) -> None:
        """Add or replace root attributes written at :meth:`close` (e.g. final counts)."""
        self._attrs.update(attrs)

    def _file(self) -> h5py.File:
        if self._h5 is None:
            msg = "Hdf5EventWriter is not open (use it as a context manager)"
            raise RuntimeError(msg)
        return self._h5

    def _open_tmp(self, tmp: Path) -> None:
        self._h5 = h5py.File(tmp, "w")
        g = self._h5.create_group("events")
        for name, dt in _COLUMNS:
            g.create_dataset(
                name, shape=(0,), maxshape=(None,), dtype=dt, chunks=(_CHUNK,), **self._filters
            )
        g.create_dataset("t_offset", data=np.int64(0))

    def _write_events(self, ev: EventArray) -> None:
        g = self._file()["events"]
        n0, n = self.n_events, len(ev)
        for name, _ in _COLUMNS:
            d = g[name]
            d.resize((n0 + n,))
            d[n0:] = getattr(ev, name)
        self._update_ms_index(ev.t, n0)
        self._n_on += ev.n_on

    def _update_ms_index(self, t: NDArray[np.int64], n0: int) -> None:
        if self._t0 is None:
            self._t0 = int(t[0])
        # entry k: first global index with t - t0 >= k ms; extend up to this chunk's last ms.
        k_last = (int(t[-1]) - self._t0) // 1000
        k_first = len(self._ms_index)
        if k_last >= k_first:
            bounds = self._t0 + 1000 * np.arange(k_first, k_last + 1, dtype=np.int64)
            idx = np.searchsorted(t, bounds, side="left") + n0
            self._ms_index.extend(int(i) for i in idx)

    def _write_frames(self, frames: FrameStream) -> None:
        h5 = self._file()
        n0, n = self.n_frames, len(frames)
        if "frames" not in h5:
            g = h5.create_group("frames")
            shape = frames.frames.shape[1:]
            g.create_dataset(
                "data",
                shape=(0, *shape),
                maxshape=(None, *shape),
                dtype=np.uint8,
                chunks=(1, *shape),
                **self._filters,
            )
            g.create_dataset("t", shape=(0,), maxshape=(None,), dtype=np.int64, chunks=(1024,))
            g.attrs["color"] = frames.color
        g = h5["frames"]
        if g["data"].shape[1:] != frames.frames.shape[1:] or g.attrs["color"] != frames.color:
            msg = f"{self.path}: frame block {frames.frames.shape[1:]} {frames.color} differs"
            raise WriterError(msg)
        g["data"].resize((n0 + n, *g["data"].shape[1:]))
        g["data"][n0:] = frames.frames
        g["t"].resize((n0 + n,))
        g["t"][n0:] = frames.t

    def _finish(self) -> None:
        h5 = self._file()
        h5["events"].create_dataset("ms_to_idx", data=np.asarray(self._ms_index, dtype=np.uint64))
        attrs = {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "width": self.sensor.width,
            "height": self.sensor.height,
            "time_unit": "us",
            "polarity": "1=ON,0=OFF",
            "producer": _producer(),
            "n_events": self.n_events,
            "n_on": self._n_on,
            "t0_us": -1 if self._t0 is None else self._t0,
        }
        attrs.update(self._attrs)
        for k, v in attrs.items():
            h5.attrs[k] = _attr_value(v)
        h5.close()
        self._h5 = None

    def _discard(self) -> None:
        if self._h5 is not None:
            self._h5.close()
            self._h5 = None


def write_events_h5(
    path: str | Path,
    events: EventArray,
    frames: FrameStream | None = None,
    attrs: Mapping[str, Any] | None = None,
) -> Path:
    """Write one event array (and optional frames) to nrtool's HDF5 format; return the path."""
    with Hdf5EventWriter(path, events.sensor, attrs) as w:
        for i in range(0, len(events), DEFAULT_CHUNK_EVENTS):
            w.write_events(events[i : i + DEFAULT_CHUNK_EVENTS])
        if frames is not None:
            w.write_frames(frames)
    return Path(path)


def is_nrtool_hdf5(path: str | Path) -> bool:
    """Return True when ``path`` is an HDF5 file in nrtool's layout."""
    try:
        with h5py.File(path, "r") as h5:
            return bool(h5.attrs.get("format") == FORMAT_NAME and "events" in h5)
    except OSError:
        return False


def _decode_attr(v: Any) -> Any:
    if isinstance(v, bytes):
        v = v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v


class NrtoolHdf5Recording(Recording):
    """A file in nrtool's HDF5 layout: one event stream ``events``, optional ``frames``."""

    format = "nrtool-hdf5"

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        try:
            self._h5 = h5py.File(self.path, "r")
        except OSError as err:
            msg = f"{self.path}: not a readable HDF5 file ({err})"
            raise ReaderError(msg) from err
        a = self._h5.attrs
        if a.get("format") != FORMAT_NAME or "events" not in self._h5:
            self._h5.close()
            msg = f"{self.path}: not an nrtool HDF5 file (attribute format != {FORMAT_NAME!r})"
            raise ReaderError(msg)
        version = int(a.get("format_version", 0))
        if version > FORMAT_VERSION:
            self._h5.close()
            msg = f"{self.path}: format_version {version} is newer than nrtool's {FORMAT_VERSION}"
            raise ReaderError(msg)
        try:
            self.sensor = SensorGeometry(int(a["width"]), int(a["height"]))
        except KeyError as err:
            self._h5.close()
            msg = f"{self.path}: missing attribute {err.args[0]!r}"
            raise ReaderError(msg) from None
        self._streams: list[StreamInfo] | None = None

    @property
    def metadata(self) -> dict[str, Any]:
        """Root attributes; JSON strings (params) are decoded."""
        out: dict[str, Any] = {}
        for k, v in self._h5.attrs.items():
            val = _decode_attr(v)
            if isinstance(val, str) and val[:1] in "[{":
                with contextlib.suppress(json.JSONDecodeError):
                    val = json.loads(val)
            out[k] = val
        return out

    @property
    def streams(self) -> list[StreamInfo]:
        """``events`` and, when present, ``frames``."""
        if self._streams is None:
            g = self._h5["events"]
            n = int(g["t"].shape[0])
            t = g["t"]
            n_on = self._h5.attrs.get("n_on")
            if n_on is None:
                n_on = int(
                    sum(
                        np.count_nonzero(g["p"][i : i + _CHUNK * 16])
                        for i in range(0, n, _CHUNK * 16)
                    )
                )
            s = [
                StreamInfo(
                    "events",
                    "events",
                    count=n,
                    sensor=self.sensor,
                    t_start_us=int(t[0]) if n else None,
                    t_end_us=int(t[n - 1]) if n else None,
                    n_on=int(n_on),
                    n_off=n - int(n_on),
                    msg_type="nrtool-events",
                )
            ]
            if "frames" in self._h5:
                fg = self._h5["frames"]
                ft = fg["t"]
                nf = int(ft.shape[0])
                shp = fg["data"].shape
                s.append(
                    StreamInfo(
                        "frames",
                        "frames",
                        count=nf,
                        sensor=SensorGeometry(int(shp[2]), int(shp[1])),
                        t_start_us=int(ft[0]) if nf else None,
                        t_end_us=int(ft[nf - 1]) if nf else None,
                        msg_type=f"uint8 {_decode_attr(fg.attrs.get('color', 'bgr'))}",
                    )
                )
            self._streams = s
        return self._streams

    def _event_range(self, start_us: int | None, stop_us: int | None) -> tuple[int, int]:
        g = self._h5["events"]
        n = int(g["t"].shape[0])
        if n == 0:
            return 0, 0
        t = g["t"]

        def locate(bound: int) -> int:
            # Narrow with the ms index, then binary-search a small slice: no full read of t.
            lo, hi = 0, n
            if "ms_to_idx" in g and len(g["ms_to_idx"]):
                idx = g["ms_to_idx"]
                t0 = int(self._h5.attrs.get("t0_us", int(t[0])))
                k = (bound - t0) // 1000
                if k < 0:
                    return 0
                if k < len(idx):
                    lo = int(idx[k])
                    hi = int(idx[k + 1]) if k + 1 < len(idx) else n
                else:
                    lo = int(idx[-1])
            seg = t[lo:hi]
            return lo + int(np.searchsorted(seg, bound, side="left"))

        i0 = 0 if start_us is None else locate(int(start_us))
        i1 = n if stop_us is None else locate(int(stop_us))
        return i0, max(i0, i1)

    def _iter_events(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[EventArray]:
        g = self._h5["events"]
        i0, i1 = self._event_range(start_us, stop_us)
        for a in range(i0, i1, chunk_size):
            b = min(a + chunk_size, i1)
            try:
                cols = [g[name][a:b] for name, _ in _COLUMNS]
            except OSError as err:
                msg = f"{self.path}: cannot read events {a}..{b}: {err}"
                raise ReaderError(msg) from err
            yield EventArray(cols[0], cols[1], cols[2], cols[3], self.sensor)

    def _iter_frames(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[FrameStream]:
        fg = self._h5["frames"]
        t_all = fg["t"][:]
        sl = window_slice(t_all, start_us, stop_us)
        color: ColorOrder = _decode_attr(fg.attrs.get("color", "bgr"))
        for a in range(sl.start, sl.stop, chunk_size):
            b = min(a + chunk_size, sl.stop)
            yield FrameStream(fg["data"][a:b], t_all[a:b], color)

    def close(self) -> None:
        """Close the HDF5 file."""
        if self._h5.id.valid:
            self._h5.close()


def read_events_h5(
    path: str | Path, start_us: int | None = None, stop_us: int | None = None
) -> EventArray:
    """Read the events (optionally a time window) of an nrtool HDF5 file."""
    with NrtoolHdf5Recording(path) as rec:
        return rec.read_events(start_us=start_us, stop_us=stop_us)


def frames_chunks(path: str | Path) -> Iterator[FrameStream]:
    """Yield the frames of an nrtool HDF5 file in chunks."""
    with NrtoolHdf5Recording(path) as rec:
        yield from rec.frames(chunk_size=DEFAULT_CHUNK_FRAMES)


def open_hdf5(path: str | Path) -> Recording:
    """Open an HDF5 recording: nrtool's layout here, foreign layouts in ``hdf5_layouts``.

    DSEC, v2e, event_utils and MVSEC files are recognised by their datasets and read by
    :class:`nrtool.io.hdf5_layouts.ForeignHdf5Recording`.
    """
    if is_nrtool_hdf5(path):
        return NrtoolHdf5Recording(path)
    from nrtool.io.hdf5_layouts import ForeignHdf5Recording

    return ForeignHdf5Recording(path)
