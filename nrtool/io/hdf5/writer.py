"""Writing nrtool's HDF5 format (:mod:`nrtool.io.hdf5.layout`) atomically, with bounded memory."""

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

from nrtool.core.atomic import atomic_path, remove_stale_partials_of
from nrtool.core.events import EventArray
from nrtool.core.frames import FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import WriterError
from nrtool.io.base import DEFAULT_CHUNK_EVENTS, EventWriter
from nrtool.io.hdf5.layout import (
    CHUNK_EVENTS,
    COMPRESSIONS,
    EVENT_COLUMNS,
    FORMAT_NAME,
    FORMAT_VERSION,
    MS_INDEX_MAX_PER_EVENT,
    MS_INDEX_SLACK,
)

__all__ = ["Hdf5EventWriter", "create_h5", "write_events_h5"]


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
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_partials_of(dest)
    except OSError as err:
        msg = f"{dest}: cannot create the {what}: {err.strerror or err}"
        raise WriterError(msg) from err
    # atomic_path fsyncs and renames the partial on a clean exit and removes it on any
    # failure (a full disk, a bad attribute, KeyboardInterrupt)
    with atomic_path(dest) as tmp:
        try:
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
        for name, dt in EVENT_COLUMNS:
            g.create_dataset(
                name,
                shape=(0,),
                maxshape=(None,),
                dtype=dt,
                chunks=(CHUNK_EVENTS,),
                **self._filters,
            )
        g.create_dataset("t_offset", data=np.int64(0))

    def _write_events(self, ev: EventArray) -> None:
        g = self._file()["events"]
        n0, n = self.n_events, len(ev)
        for name, _ in EVENT_COLUMNS:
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
