"""nrtool's HDF5 event format (the interchange format of every stage).

Layout (version 1)::

    /events/x  uint16 (n,)   chunked, byte-shuffled and compressed (Blosc-LZ4 by default)
    /events/y  uint16 (n,)
    /events/t  int64  (n,)   µs
    /events/p  uint8  (n,)   1 = ON, 0 = OFF
    /events/ms_to_idx uint64 (m,)  entry k = first index with t - t0 ≥ k ms (DSEC-style index;
                                   left out when it would hold > 8 entries per event)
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
so an interrupted write never leaves a file that looks complete. The writer hands HDF5 a Python
file object (:class:`_Sink`) instead of a path: the first failed write (a full disk) is kept
there and the rest of the file's writes are dropped, so HDF5 never sees an I/O error — on such
errors the HDF5 library prints one ``Exception ignored`` line per cached object and can crash
while closing — and the writer raises the kept ``OSError``, which
:class:`~nrtool.io.base.EventWriter` turns into one line naming the output.
"""

from __future__ import annotations

import contextlib
import io
import json
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import h5py
import hdf5plugin
import numpy as np
from numpy.typing import NDArray

from nrtool.core.atomic import partial_name, remove_stale_partials_of
from nrtool.core.events import EventArray
from nrtool.core.frames import ColorOrder, FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError, WriterError
from nrtool.io._chunks import EventChunker, warn_reader
from nrtool.io.base import (
    DEFAULT_CHUNK_EVENTS,
    DEFAULT_CHUNK_FRAMES,
    EventWriter,
    Recording,
    StreamInfo,
    window_slice,
)
from nrtool.io.hdf5_layouts import check_dataset, check_links, damaged_data, int_attr

__all__ = [
    "COMPRESSIONS",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "Hdf5EventWriter",
    "NrtoolHdf5Recording",
    "create_h5",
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

#: ``ms_to_idx`` is written only while it has at most this many entries per event (plus
#: :data:`MS_INDEX_SLACK`): 8 × 8 bytes per event at most, so sparse timestamps cannot turn a
#: few events into a huge index; without it readers bisect ``events/t`` (same results).
MS_INDEX_MAX_PER_EVENT = 8
MS_INDEX_SLACK = 1 << 20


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


class _Sink(io.RawIOBase):
    """Unbuffered read/write file for h5py's ``fileobj`` driver that keeps its first write error.

    After a failed write (or truncate) every further write is dropped and reported as done, so
    the HDF5 library can close its handles cleanly; :attr:`failed` holds the ``OSError`` for
    the writer to raise.
    """

    def __init__(self, path: Path) -> None:
        super().__init__()
        self._f = path.open("w+b", buffering=0)
        self.failed: OSError | None = None

    def readable(self) -> bool:
        return True

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._f.seek(offset, whence)

    def tell(self) -> int:
        return self._f.tell()

    def readinto(self, buf: Any) -> int:
        n = self._f.readinto(buf)
        return 0 if n is None else n

    def write(self, buf: Any) -> int:
        size = memoryview(buf).nbytes
        if self.failed is None:
            try:
                done = self._f.write(buf)
                # a raw write may be short (signal, quota): finish it before reporting success
                while done is not None and done < size:
                    more = self._f.write(memoryview(buf).cast("B")[done:])
                    done += more or 0
                    if not more:
                        raise OSError(28, "short write")  # noqa: TRY301 - kept below
            except OSError as err:
                self.failed = err
        if self.failed is not None:
            self._f.seek(size, io.SEEK_CUR)
        return size

    def truncate(self, size: int | None = None) -> int:
        if self.failed is None:
            try:
                return self._f.truncate(size)
            except OSError as err:
                self.failed = err
        return self.tell() if size is None else size

    def flush(self) -> None:
        """Nothing to flush: the file is unbuffered."""

    def close(self) -> None:
        try:
            self._f.close()
        finally:
            super().close()


@contextlib.contextmanager
def create_h5(path: str | Path, what: str = "file") -> Iterator[h5py.File]:
    """Create the HDF5 file ``path`` atomically: yield an open ``h5py.File`` on a temporary name.

    The file is written through :class:`_Sink`, so a full disk never reaches the HDF5 library
    (which would print dozens of "Exception ignored" lines and can crash in its destructors);
    it becomes one :class:`~nrtool.errors.WriterError` naming ``path``. The temporary file
    (``.NAME.PID.partial``) is renamed to ``path`` when the block ends without an exception and
    removed otherwise, so an existing ``path`` is replaced only by a complete file.

    Args:
        path: destination file.
        what: what the file holds, for the error message (``"trajectory"``, ``"SNN result"``).

    Raises:
        WriterError: the file or its folder cannot be created or written.
    """
    dest = Path(path)
    tmp = partial_name(dest)
    done = False
    try:
        try:
            dest.parent.mkdir(parents=True, exist_ok=True)
            remove_stale_partials_of(dest)
            sink = _Sink(tmp)
        except OSError as err:
            msg = f"{dest}: cannot create the {what}: {err.strerror or err}"
            raise WriterError(msg) from err
        try:
            h5 = h5py.File(sink, "w")
            try:
                yield h5
            finally:
                try:
                    h5.close()
                except (OSError, RuntimeError):
                    if sink.failed is None:
                        raise
        except (OSError, RuntimeError) as err:
            if sink.failed is None and not isinstance(err, OSError):
                raise
            cause = sink.failed or err
            msg = f"{dest}: cannot write the {what}: {getattr(cause, 'strerror', None) or cause}"
            raise WriterError(msg) from cause
        finally:
            sink.close()
        if sink.failed is not None:
            msg = f"{dest}: cannot write the {what}: {sink.failed.strerror or sink.failed}"
            raise WriterError(msg) from sink.failed
        try:
            tmp.replace(dest)
        except OSError as err:
            msg = f"{dest}: cannot write the {what}: {err.strerror or err}"
            raise WriterError(msg) from err
        done = True
    finally:
        # any failure (a full disk, a bad attribute, KeyboardInterrupt) removes the partial
        if not done:
            tmp.unlink(missing_ok=True)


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
        self._sink: _Sink | None = None
        self._n_on = 0
        self._t0: int | None = None
        # ms_to_idx in numpy pieces; None once it would outgrow the events (sparse time)
        self._ms_parts: list[NDArray[np.int64]] | None = []
        self._ms_len = 0

    def update_attrs(self, attrs: Mapping[str, Any]) -> None:
        """Add or replace root attributes written at :meth:`close` (e.g. final counts)."""
        self._attrs.update(attrs)

    def _file(self) -> h5py.File:
        if self._h5 is None:
            msg = "Hdf5EventWriter is not open (use it as a context manager)"
            raise RuntimeError(msg)
        return self._h5

    def _check_sink(self) -> None:
        """Raise the ``OSError`` of the first failed write, if any."""
        if self._sink is not None and self._sink.failed is not None:
            raise self._sink.failed

    def _open_tmp(self, tmp: Path) -> None:
        self._sink = _Sink(tmp)
        self._h5 = h5py.File(self._sink, "w")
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
            try:
                d.resize((n0 + n,))
                d[n0:] = getattr(ev, name)
            except (OSError, RuntimeError):
                self._check_sink()  # the disk error behind HDF5's, when there is one
                raise
            # stop at the first failed write: later writes would read back dropped chunks
            self._check_sink()
        self._update_ms_index(ev.t, n0)
        self._n_on += ev.n_on

    def _update_ms_index(self, t: NDArray[np.int64], n0: int) -> None:
        if self._t0 is None:
            self._t0 = int(t[0])
        if self._ms_parts is None:
            return
        # entry k: first global index with t - t0 >= k ms; extend up to this chunk's last ms.
        k_last = (int(t[-1]) - self._t0) // 1000
        k_first = self._ms_len
        if k_last < k_first:
            return
        if k_last + 1 > MS_INDEX_MAX_PER_EVENT * (n0 + len(t)) + MS_INDEX_SLACK:
            # Sparse timestamps (a long gap, one stray stamp): a dense per-ms index would be
            # far larger than the events it indexes (5·10⁴ s is 400 MB for 3000 events).
            # It is left out; every reader of nrtool HDF5 then bisects events/t instead.
            self._ms_parts = None
            return
        bounds = self._t0 + 1000 * np.arange(k_first, k_last + 1, dtype=np.int64)
        self._ms_parts.append(np.searchsorted(t, bounds, side="left").astype(np.int64) + n0)
        self._ms_len = k_last + 1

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
        try:
            g["data"].resize((n0 + n, *g["data"].shape[1:]))
            g["data"][n0:] = frames.frames
            self._check_sink()
            g["t"].resize((n0 + n,))
            g["t"][n0:] = frames.t
        except (OSError, RuntimeError):
            self._check_sink()
            raise
        self._check_sink()

    def _finish(self) -> None:
        h5 = self._file()
        if self._ms_parts is not None:
            ms = np.concatenate(self._ms_parts) if self._ms_parts else np.zeros(0, np.int64)
            h5["events"].create_dataset("ms_to_idx", data=ms.astype(np.uint64))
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
        try:
            for k, v in attrs.items():
                h5.attrs[k] = _attr_value(v)
            h5.close()
        except (OSError, RuntimeError):
            self._check_sink()
            raise
        self._h5 = None
        self._check_sink()
        if self._sink is not None:
            self._sink.close()
            self._sink = None

    def _discard(self) -> None:
        # The sink reports every write as done after a failure, so closing cannot hit an I/O
        # error inside HDF5; anything else it raises is irrelevant for a file deleted anyway.
        try:
            if self._h5 is not None:
                with contextlib.suppress(Exception):
                    self._h5.close()
                self._h5 = None
        finally:
            if self._sink is not None:
                self._sink.close()
                self._sink = None


def write_events_h5(
    path: str | Path,
    events: EventArray,
    frames: FrameStream | None = None,
    attrs: Mapping[str, Any] | None = None,
    *,
    compression: str | None = "blosc-lz4",
) -> Path:
    """Write one event array (and optional frames) to nrtool's HDF5 format; return the path.

    ``compression`` names the column filter (:data:`COMPRESSIONS`).
    """
    with Hdf5EventWriter(path, events.sensor, attrs, compression=compression) as w:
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
        try:
            self._check_layout()
        except BaseException:
            self._h5.close()
            raise
        self._streams: list[StreamInfo] | None = None
        self._ms_ok: bool | None = None  # None: the ms index is not checked yet

    def _check_layout(self) -> None:
        """Validate attributes and datasets before any payload is read (ReaderError)."""
        h5, path = self._h5, self.path
        check_links(h5, path)
        a = h5.attrs
        if a.get("format") != FORMAT_NAME or "events" not in h5:
            msg = f"{path}: not an nrtool HDF5 file (attribute format != {FORMAT_NAME!r})"
            raise ReaderError(msg)
        version = int_attr(h5, "format_version", path, 0, 1 << 31, default=0)
        if version > FORMAT_VERSION:
            msg = f"{path}: format_version {version} is newer than nrtool's {FORMAT_VERSION}"
            raise ReaderError(msg)
        self.sensor = SensorGeometry(
            int_attr(h5, "width", path, 1, 65536), int_attr(h5, "height", path, 1, 65536)
        )
        g = h5["events"]
        if not isinstance(g, h5py.Group):
            msg = f"{path}: /events is not a group"
            raise ReaderError(msg)
        n: int | None = None
        for name, _ in _COLUMNS:
            if name not in g:
                msg = f"{path}: missing dataset events/{name}"
                raise ReaderError(msg)
            ds = check_dataset(g[name], path, ndim=(1,), kinds="uib" if name == "p" else "ui")
            if n is None:
                n = int(ds.shape[0])
            elif int(ds.shape[0]) != n:
                msg = f"{path}: dataset events/{name} has {ds.shape[0]} rows, events/x has {n}"
                raise ReaderError(msg)
        if "ms_to_idx" in g:
            check_dataset(g["ms_to_idx"], path)
        self._n = n or 0
        self._n_on: int | None = None
        if "n_on" in a:
            try:
                self._n_on = int_attr(h5, "n_on", path, 0, self._n)
            except ReaderError as err:
                warn_reader(f"{err}; ON events are counted instead")
        if "frames" in h5:
            self._check_frames(h5["frames"])

    def _check_frames(self, fg: Any) -> None:
        path = self.path
        for name in ("data", "t"):
            if not isinstance(fg, h5py.Group) or name not in fg:
                msg = f"{path}: missing dataset frames/{name}"
                raise ReaderError(msg)
        data = check_dataset(fg["data"], path, ndim=(3, 4), kinds="u")
        ft = check_dataset(fg["t"], path, ndim=(1,), kinds="ui")
        if data.ndim == 4 and data.shape[3] != 3:
            msg = f"{path}: dataset frames/data has shape {data.shape}, expected (N, H, W, 3)"
            raise ReaderError(msg)
        if data.dtype != np.uint8:
            msg = f"{path}: dataset frames/data has dtype {data.dtype}, expected uint8"
            raise ReaderError(msg)
        if int(ft.shape[0]) != int(data.shape[0]):
            msg = f"{path}: frames/t has {ft.shape[0]} rows, frames/data {data.shape[0]}"
            raise ReaderError(msg)
        if not (1 <= data.shape[1] <= 65536 and 1 <= data.shape[2] <= 65536):
            msg = f"{path}: dataset frames/data has shape {data.shape}, expected 1..65536"
            raise ReaderError(msg)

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
            with damaged_data(self.path, "events/t, events/p or frames"):
                self._streams = self._read_streams()
        return self._streams

    def _read_streams(self) -> list[StreamInfo]:
        g = self._h5["events"]
        n = self._n
        t = g["t"]
        n_on = self._n_on
        if n_on is None:
            n_on = int(
                sum(np.count_nonzero(g["p"][i : i + _CHUNK * 16]) for i in range(0, n, _CHUNK * 16))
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
        return s

    def _ms_index(self) -> Any:
        """The ``ms_to_idx`` dataset when it is usable, else None (warned once, on first use).

        Checked: 1-D integers, at most one entry per ms of the recording, non-decreasing,
        starting at 0, within ``[0, n]`` and consistent with ``t`` at a few probes.
        """
        g = self._h5["events"]
        if "ms_to_idx" not in g:
            return None
        idx = g["ms_to_idx"]
        if self._ms_ok is None:
            problem = self._ms_problem(idx)
            self._ms_ok = problem is None
            if problem is not None:
                self._warn_ms(problem)
        return idx if self._ms_ok else None

    def _warn_ms(self, problem: str) -> None:
        warn_reader(
            f"{self.path}: events/ms_to_idx is damaged ({problem}); time windows are found by "
            "binary search on events/t"
        )

    def _ms_problem(self, idx: Any) -> str | None:
        n, t = self._n, self._h5["events"]["t"]
        if idx.ndim != 1 or idx.dtype.kind not in "ui" or len(idx) == 0:
            return f"{idx.dtype} {idx.shape}, expected 1-D integers"
        t0 = int(t[0])
        t0_attr = self._h5.attrs.get("t0_us", t0)
        if np.asarray(t0_attr).shape != () or int(t0_attr) != t0:
            return f"t0_us {t0_attr!r} is not the first timestamp {t0}"
        m = len(idx)
        if m > (int(t[n - 1]) - t0) // 1000 + 2:
            return f"{m} entries for a {int(t[n - 1]) - t0} µs recording"
        prev = 0
        for a in range(0, m, 1 << 20):
            block = np.asarray(idx[a : a + (1 << 20)]).astype(np.int64)
            if a == 0 and int(block[0]) != 0:
                return f"entry 0 is {int(block[0])}, expected 0"
            if int(block[0]) < prev or bool(np.any(np.diff(block) < 0)):
                return "entries decrease"
            if int(block.min()) < 0 or int(block.max()) > n:
                return f"entries outside 0..{n}"
            prev = int(block[-1])
        for k in np.unique(np.linspace(0, m - 1, 9).astype(np.int64)):
            i, bound = int(idx[int(k)]), t0 + 1000 * int(k)
            if not ((i == n or int(t[i]) >= bound) and (i == 0 or int(t[i - 1]) < bound)):
                return f"entry {int(k)} = {i} does not match events/t"
        return None

    def _event_range(self, start_us: int | None, stop_us: int | None) -> tuple[int, int]:
        g = self._h5["events"]
        n = self._n
        if n == 0:
            return 0, 0
        t = g["t"]

        def bisect(bound: int, lo: int, hi: int) -> int:
            # single-element reads: ~log2(n) of them, no full read of t
            while lo < hi:
                mid = (lo + hi) // 2
                if int(t[mid]) < bound:
                    lo = mid + 1
                else:
                    hi = mid
            return lo

        def locate(bound: int) -> int:
            # Narrow with the ms index, then binary-search a small slice: no full read of t.
            idx = self._ms_index()
            if idx is None:
                return bisect(bound, 0, n)
            k = (bound - int(t[0])) // 1000
            if k < 0:
                return 0
            if k < len(idx):
                lo = int(idx[k])
                hi = int(idx[k + 1]) if k + 1 < len(idx) else n
            else:
                lo, hi = int(idx[-1]), n
            i = lo + int(np.searchsorted(t[lo:hi], bound, side="left"))
            if (i == 0 or int(t[i - 1]) < bound) and (i == n or int(t[i]) >= bound):
                return i
            # the probes missed a damaged entry: warn, and search without the index from now on
            self._ms_ok = False
            self._warn_ms(f"entry {k} does not match events/t")
            return bisect(bound, 0, n)

        i0 = 0 if start_us is None else locate(int(start_us))
        i1 = n if stop_us is None else locate(int(stop_us))
        return i0, max(i0, i1)

    def _iter_events(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[EventArray]:
        g = self._h5["events"]
        with damaged_data(self.path, "events/t or events/ms_to_idx"):
            i0, i1 = self._event_range(start_us, stop_us)
        # The chunker keeps chunks bounded and time-ordered (re-sorting, with a warning, a file
        # whose t decreases) and applies the window to such files too.
        ch = EventChunker(self.sensor, chunk_size, start_us, stop_us, str(self.path))
        step = max(1, min(max(chunk_size, _CHUNK), DEFAULT_CHUNK_EVENTS))
        for a in range(i0, i1, step):
            b = min(a + step, i1)
            with damaged_data(self.path, f"events {a}..{b}"):
                cols = [np.asarray(g[name][a:b]) for name, _ in _COLUMNS]
            self._check_values(cols, a)
            yield from ch.push(cols[0], cols[1], cols[2], cols[3])
        yield from ch.finish()

    def _check_values(self, cols: list[NDArray[Any]], a: int) -> None:
        """Refuse coordinates outside the sensor, polarities other than 0/1, t beyond int64."""
        x, y, t, p = cols
        if not len(t):
            return
        limits = (("x", x, self.sensor.width), ("y", y, self.sensor.height), ("p", p, 2))
        for name, v, hi in limits:
            if v.dtype == np.bool_:
                continue
            if int(v.max()) >= hi or int(v.min()) < 0:
                i = int(np.argmax((v >= hi) | (v < 0)))
                want = "0 (OFF) or 1 (ON)" if name == "p" else f"inside the {self.sensor} sensor"
                msg = f"{self.path}: events/{name}[{a + i}] = {int(v[i])}, expected {want}"
                raise ReaderError(msg)
        if t.dtype == np.uint64 and int(t.max()) > np.iinfo(np.int64).max:
            i = int(np.argmax(t > np.iinfo(np.int64).max))
            msg = f"{self.path}: events/t[{a + i}] = {int(t[i])} µs does not fit int64"
            raise ReaderError(msg)

    def _iter_frames(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[FrameStream]:
        fg = self._h5["frames"]
        with damaged_data(self.path, "frames/t"):
            t_all = fg["t"][:]
        sl = window_slice(t_all, start_us, stop_us)
        color: ColorOrder = _decode_attr(fg.attrs.get("color", "bgr"))
        for a in range(sl.start, sl.stop, chunk_size):
            b = min(a + chunk_size, sl.stop)
            with damaged_data(self.path, f"frames {a}..{b}"):
                block = fg["data"][a:b]
            yield FrameStream(block, t_all[a:b], color)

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
