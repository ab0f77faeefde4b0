"""Reader contract: a :class:`Recording` lists its streams and yields bounded-memory chunks.

Every reader returns a :class:`Recording`. Event streams yield ``Iterator[EventArray]`` chunks and
frame streams ``Iterator[FrameStream]`` chunks, in time order; a time window can be asked for
(``start_us <= t < stop_us``), and readers whose format has an index seek instead of decoding
everything. Metadata is available without reading the payload where the format allows.
"""

from __future__ import annotations

import contextlib
from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, Self

import numpy as np

from nrtool.core.atomic import fsync_path, partial_name, remove_stale_partials_of
from nrtool.core.events import EventArray
from nrtool.core.frames import FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError, WriterError

__all__ = [
    "DEFAULT_CHUNK_EVENTS",
    "DEFAULT_CHUNK_FRAMES",
    "EventWriter",
    "Recording",
    "StreamInfo",
    "StreamKind",
    "recording_start_us",
]

StreamKind = Literal["events", "frames", "imu", "triggers", "other"]

#: Default chunk sizes: bounded memory (≈ 13 MB of events, a few dozen frames).
DEFAULT_CHUNK_EVENTS = 1_000_000
DEFAULT_CHUNK_FRAMES = 32


@dataclass(frozen=True, slots=True)
class StreamInfo:
    """Metadata of one stream (topic) of a recording.

    Attributes:
        name: stream or topic name (``"events"``, ``"/dvs/events"``, …).
        kind: what it carries.
        count: number of events (event streams) or frames (frame streams) or messages; None if
            unknown without a full read.
        sensor: pixel array size, or None.
        t_start_us: first timestamp in µs, or None.
        t_end_us: last timestamp in µs, or None.
        n_on: number of ON events (event streams), or None.
        n_off: number of OFF events (event streams), or None.
        msg_type: the message or data type (e.g. ``"dvs_msgs/msg/EventArray"``), or None.
        extra: any further metadata (camera name, encoding, …).
    """

    name: str
    kind: StreamKind
    count: int | None = None
    sensor: SensorGeometry | None = None
    t_start_us: int | None = None
    t_end_us: int | None = None
    n_on: int | None = None
    n_off: int | None = None
    msg_type: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """Return the ``nrtool inspect --json`` object of this stream."""
        return {
            "name": self.name,
            "kind": self.kind,
            "count": self.count,
            "width": self.sensor.width if self.sensor else None,
            "height": self.sensor.height if self.sensor else None,
            "t_start_us": self.t_start_us,
            "t_end_us": self.t_end_us,
            "n_on": self.n_on,
            "n_off": self.n_off,
            "msg_type": self.msg_type,
        }


class Recording(ABC):
    """An opened recording. Use as a context manager; streams are read lazily.

    Attributes:
        path: the file or directory.
        format: format name (``"nrtool-hdf5"``, ``"aedat4"``, ``"rosbag2"``, …).
    """

    format: str = "unknown"

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    # --- metadata ---------------------------------------------------------------------------
    @property
    @abstractmethod
    def streams(self) -> list[StreamInfo]:
        """All streams of the recording."""

    def streams_of(self, kind: StreamKind) -> list[StreamInfo]:
        """The streams of one kind."""
        return [s for s in self.streams if s.kind == kind]

    def _pick(self, kind: StreamKind, stream: str | None) -> StreamInfo:
        cands = self.streams_of(kind)
        if stream is not None:
            for s in cands:
                if s.name == stream:
                    return s
            names = ", ".join(s.name for s in cands) or "none"
            msg = f"{self.path}: no {kind} stream {stream!r}; {kind} streams: {names}"
            raise ReaderError(msg)
        if not cands:
            msg = f"{self.path}: the recording has no {kind} stream"
            raise ReaderError(msg)
        return cands[0]

    @property
    def metadata(self) -> dict[str, Any]:
        """Format-level metadata (attributes, header fields)."""
        return {}

    # --- payload ----------------------------------------------------------------------------
    def events(
        self,
        stream: str | None = None,
        *,
        start_us: int | None = None,
        stop_us: int | None = None,
        chunk_size: int = DEFAULT_CHUNK_EVENTS,
    ) -> Iterator[EventArray]:
        """Yield events of one stream in time-ordered chunks of at most ``chunk_size``."""
        info = self._pick("events", stream)
        yield from self._iter_events(info, start_us, stop_us, chunk_size)

    def frames(
        self,
        stream: str | None = None,
        *,
        start_us: int | None = None,
        stop_us: int | None = None,
        chunk_size: int = DEFAULT_CHUNK_FRAMES,
    ) -> Iterator[FrameStream]:
        """Yield frames of one stream in chunks of at most ``chunk_size`` frames."""
        info = self._pick("frames", stream)
        yield from self._iter_frames(info, start_us, stop_us, chunk_size)

    def _iter_events(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[EventArray]:
        msg = f"{self.path}: {self.format} reader has no event streams"
        raise ReaderError(msg)

    def _iter_frames(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[FrameStream]:
        msg = f"{self.path}: {self.format} reader has no frame streams"
        raise ReaderError(msg)

    def read_events(
        self, stream: str | None = None, *, start_us: int | None = None, stop_us: int | None = None
    ) -> EventArray:
        """Read a whole event stream (or window) into one array."""
        info = self._pick("events", stream)
        parts = list(self._iter_events(info, start_us, stop_us, DEFAULT_CHUNK_EVENTS))
        if not parts:
            sensor = info.sensor or SensorGeometry(1, 1)
            return EventArray.empty(sensor)
        return parts[0] if len(parts) == 1 else EventArray.concat(parts)

    def read_frames(
        self, stream: str | None = None, *, start_us: int | None = None, stop_us: int | None = None
    ) -> FrameStream:
        """Read a whole frame stream (or window) into one block."""
        info = self._pick("frames", stream)
        parts = list(self._iter_frames(info, start_us, stop_us, DEFAULT_CHUNK_FRAMES))
        if not parts:
            msg = f"{self.path}: frame stream {info.name!r} has no frames in the window"
            raise ReaderError(msg)
        return parts[0] if len(parts) == 1 else FrameStream.concat(parts)

    # --- lifecycle --------------------------------------------------------------------------
    def close(self) -> None:  # noqa: B027 - optional hook, most readers hold nothing open
        """Release file handles."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.path)!r}, streams={len(self.streams)})"


class EventWriter(ABC):
    """Streaming writer of one event stream (and optionally frames), shared by every format.

    The contract every writer keeps: output goes to a temporary name in the destination folder
    and is renamed to ``path`` only by a successful :meth:`close`; :meth:`abort` (or an
    exception inside the ``with`` block) removes it, so an interrupted write never leaves a
    file that looks complete and never destroys an existing ``path``. An ``OSError`` while
    writing (a full disk, a vanished folder) aborts the write and becomes one
    :class:`~nrtool.errors.WriterError` naming ``path``. Opening removes the partial files of
    the same output left by processes that no longer run (a kill leaves them behind); a partial
    of a live process is never touched. Event chunks must be in
    time order and of the writer's sensor. Subclasses implement the format in ``_open_tmp``,
    ``_write_events``, ``_write_frames`` (optional), ``_finish`` and ``_discard``.

    Args:
        path: destination file.
        sensor: pixel array size of the events.
        overwrite: replace an existing file; otherwise an existing file is an error.

    Attributes:
        n_events: events written so far.
        n_frames: frames written so far.
    """

    format_name = "output"

    def __init__(self, path: str | Path, sensor: SensorGeometry, *, overwrite: bool = True) -> None:
        self.path = Path(path)
        self.sensor = sensor
        if self.path.is_dir():
            msg = f"{self.path}: is a directory, expected an output file name"
            raise WriterError(msg)
        if self.path.exists() and not overwrite:
            msg = f"{self.path}: file exists (pass overwrite=True or choose another name)"
            raise WriterError(msg)
        self._tmp = partial_name(self.path)
        self._is_open = False
        self._last_t: int | None = None
        self.n_events = 0
        self.n_frames = 0

    # --- format hooks -------------------------------------------------------------------------
    @abstractmethod
    def _open_tmp(self, tmp: Path) -> None:
        """Create the temporary file ``tmp`` and write any header."""

    @abstractmethod
    def _write_events(self, ev: EventArray) -> None:
        """Append a non-empty, validated, time-ordered chunk."""

    def _write_frames(self, frames: FrameStream) -> None:
        msg = f"{self.path}: this {self.format_name} writer holds no frames"
        raise WriterError(msg)

    @abstractmethod
    def _finish(self) -> None:
        """Write trailers and close the temporary file (it is renamed afterwards)."""

    @abstractmethod
    def _discard(self) -> None:
        """Close the temporary file's handles without finishing it."""

    # --- lifecycle ----------------------------------------------------------------------------
    def open(self) -> None:
        """Remove stale partials of this output, then create the temporary file."""
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            remove_stale_partials_of(self.path)
            self._open_tmp(self._tmp)
        except OSError as err:
            with contextlib.suppress(OSError):
                self._discard()
            self._tmp.unlink(missing_ok=True)
            msg = f"{self.path}: cannot create output: {_os_text(err)}"
            raise WriterError(msg) from err
        self._is_open = True

    def _fail(self, err: OSError, doing: str) -> WriterError:
        """Abort the write after ``err`` and return the one-line error naming the output."""
        self.abort()
        return WriterError(f"{self.path}: cannot write {doing}: {_os_text(err)}")

    def _check_open(self) -> None:
        if not self._is_open:
            msg = f"{type(self).__name__} is not open (use it as a context manager)"
            raise RuntimeError(msg)

    def write_events(self, ev: EventArray) -> None:
        """Append one chunk; chunks must be in time order and of this writer's sensor.

        Raises:
            WriterError: wrong sensor, chunks out of order, or an ``OSError`` while writing
                (the partial file is then removed).
        """
        self._check_open()
        if ev.sensor != self.sensor:
            msg = f"{self.path}: chunk sensor {ev.sensor} differs from the file's {self.sensor}"
            raise WriterError(msg)
        if not len(ev):
            return
        if self._last_t is not None and int(ev.t[0]) < self._last_t:
            msg = f"{self.path}: event chunks out of order (t {int(ev.t[0])} < {self._last_t})"
            raise WriterError(msg)
        try:
            self._write_events(ev)
        except OSError as err:
            raise self._fail(err, "events") from err
        self._last_t = int(ev.t[-1])
        self.n_events += len(ev)

    def write_frames(self, frames: FrameStream) -> None:
        """Append a block of frames (an ``OSError`` aborts the write, as for events)."""
        self._check_open()
        if not len(frames):
            return
        try:
            self._write_frames(frames)
        except OSError as err:
            raise self._fail(err, "frames") from err
        self.n_frames += len(frames)

    def close(self) -> None:
        """Finish the file and atomically rename it into place."""
        self._check_open()
        try:
            self._finish()
            self._is_open = False
            fsync_path(self._tmp)  # data on disk before the name points at it
            self._tmp.replace(self.path)
        except OSError as err:
            raise self._fail(err, "the file") from err

    def abort(self) -> None:
        """Discard the partial file; an existing ``path`` is left untouched.

        Never raises ``OSError``: closing a file on a full disk may fail to flush, which does
        not matter for a file that is deleted anyway.
        """
        try:
            with contextlib.suppress(OSError):
                self._discard()
        finally:
            self._is_open = False
            with contextlib.suppress(OSError):
                self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _os_text(err: OSError) -> str:
    """One line for an ``OSError``: ``[Errno 28] No space left on device`` or its first line."""
    if err.errno is not None and err.strerror:
        return f"[Errno {err.errno}] {err.strerror}"
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


def window_slice(t: np.ndarray[Any, Any], start_us: int | None, stop_us: int | None) -> slice:
    """Index slice of sorted int64 µs timestamps ``t`` within ``[start_us, stop_us)``."""
    i0 = 0 if start_us is None else int(np.searchsorted(t, start_us, side="left"))
    i1 = len(t) if stop_us is None else int(np.searchsorted(t, stop_us, side="left"))
    return slice(i0, max(i0, i1))


def _first_t(rec: Recording, s: StreamInfo) -> int | None:
    """First timestamp of a stream (µs): from its metadata, else from its first chunk."""
    if s.t_start_us is not None:
        return s.t_start_us
    if s.kind == "events":
        ev = next(rec.events(s.name, chunk_size=1), None)
        return int(ev.t[0]) if ev is not None and len(ev) else None
    fr = next(rec.frames(s.name, chunk_size=1), None)
    return int(fr.t[0]) if fr is not None and len(fr) else None


def recording_start_us(rec: Recording) -> int | None:
    """The recording's first timestamp (µs), the origin of every ``--start``/``--stop``.

    It is the earliest first timestamp of the event and frame streams; None when they are empty.
    Streams of other kinds (IMU, poses, triggers) do not move it: a window selects events and
    frames. The origin does not depend on which streams a command reads, so one ``--start``
    selects the same instants in ``convert --stream``, ``convert --no-frames`` and ``emulate``.
    """
    starts = [
        t
        for s in rec.streams
        if s.kind in ("events", "frames") and (t := _first_t(rec, s)) is not None
    ]
    return min(starts) if starts else None
