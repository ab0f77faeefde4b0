"""Reading nrtool's HDF5 format, and :func:`open_hdf5`, the ``hdf5`` reader of every layout."""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.frames import ColorOrder, FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError
from nrtool.io._chunks import EventChunker, warn_reader
from nrtool.io.base import (
    DEFAULT_CHUNK_EVENTS,
    DEFAULT_CHUNK_FRAMES,
    Recording,
    StreamInfo,
    window_slice,
)
from nrtool.io.hdf5.checks import check_dataset, check_links, damaged_data, int_attr
from nrtool.io.hdf5.foreign import ForeignHdf5Recording
from nrtool.io.hdf5.layout import CHUNK_EVENTS, EVENT_COLUMNS, FORMAT_NAME, FORMAT_VERSION
from nrtool.io.sniff import sniff_hdf5, with_sniff

__all__ = [
    "NrtoolHdf5Recording",
    "frames_chunks",
    "is_nrtool_hdf5",
    "open_hdf5",
    "read_events_h5",
    "read_h5_group",
]


def is_nrtool_hdf5(path: str | Path) -> bool:
    """Return True when ``path`` is an HDF5 file in nrtool's layout."""
    try:
        with h5py.File(path, "r") as h5:
            return bool(h5.attrs.get("format") == FORMAT_NAME and "events" in h5)
    except OSError:
        return False


def read_h5_group(
    path: str | Path, *, format_name: str, group: str, what: str
) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
    """Read one of nrtool's side files (a trajectory, an SNN result): its columns and attributes.

    Args:
        path: the HDF5 file.
        format_name: the ``format`` attribute the file must carry.
        group: the group whose datasets are the columns (``"trajectory"``, ``"steps"``).
        what: what the file holds, for messages (``"trajectory"``, ``"SNN result"``).

    Returns:
        ``(columns, attrs)``: every dataset of ``group`` as an array, and the file's attributes
        (bytes decoded to ``str``, JSON left as text for the caller).

    Raises:
        ReaderError: not such a file, the group is missing, or the file is unreadable.
    """
    p = Path(path)
    try:
        with h5py.File(p, "r") as f:
            if f.attrs.get("format") != format_name:
                msg = f"{p}: not an nrtool {what} file (format != {format_name!r})"
                raise ReaderError(msg)
            columns = {k: np.asarray(v[()]) for k, v in f[group].items()}
            attrs = {k: v.decode() if isinstance(v, bytes) else v for k, v in f.attrs.items()}
    except (OSError, KeyError) as err:
        msg = f"{p}: cannot read the {what}: {err}"
        raise ReaderError(msg) from err
    return columns, attrs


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
        for name, _ in EVENT_COLUMNS:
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
                sum(
                    np.count_nonzero(g["p"][i : i + CHUNK_EVENTS * 16])
                    for i in range(0, n, CHUNK_EVENTS * 16)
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
        step = max(1, min(max(chunk_size, CHUNK_EVENTS), DEFAULT_CHUNK_EVENTS))
        for a in range(i0, i1, step):
            b = min(a + step, i1)
            with damaged_data(self.path, f"events {a}..{b}"):
                cols = [np.asarray(g[name][a:b]) for name, _ in EVENT_COLUMNS]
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


@with_sniff(sniff_hdf5)
def open_hdf5(path: str | Path) -> Recording:
    """Open an HDF5 recording: nrtool's layout here, foreign layouts in :mod:`.foreign`.

    DSEC, v2e, event_utils and MVSEC files are recognised by their datasets and read by
    :class:`nrtool.io.hdf5.foreign.ForeignHdf5Recording`.
    """
    if is_nrtool_hdf5(path):
        return NrtoolHdf5Recording(path)
    return ForeignHdf5Recording(path)
