"""AEDAT readers (1.0/2.0 jAER, 3.1 cAER, 4.0 DV) and an AEDAT 4 writer, from ``spec/formats.md``.

All readers are numpy-vectorised over the file's records and read in bounded blocks; none has a
per-event Python loop. Conventions at the boundary (``formats.md`` §0): int64 µs, top-left
origin, polarity 1 = ON.

- **AEDAT 1.0/2.0** (§1–2): big-endian ``int32 address, int32 timestamp`` (1.0: ``int16``
  address). DVS128 and DAVIS address layouts; the DAVIS double flip ``x = W-1-x_raw``,
  ``y = H-1-y_raw`` (and the same for the DVS128, whose origin is also lower-left). The DVS128
  (and Tmpdiff128) polarity bit is inverted as jAER extracts it: raw 0 = ON, raw 1 = OFF; the
  DAVIS bit 11 is not (1 = ON). APS samples
  are assembled into frames (reset minus signal read, 10 → 8 bit); IMU words into 7-word
  samples (a trailing partial sample is dropped). Timestamps are read as uint32 and unwrapped
  (+2³² per wrap); a jAER timestamp reset (large backward jump to near 0) is a segment boundary:
  the next segment is shifted to continue from the last timestamp, with a warning.
- **AEDAT 3.1** (§3): little-endian event packets (polarity, frame, IMU6/9, special); 64-bit
  time ``(eventTSOverflow << 31) | ts``; invalid events skipped.
- **AEDAT 4.0** (§4): a pure-Python container reader (FlatBuffers decoded by hand, LZ4/ZSTD
  bodies, the 16-byte event struct read as a numpy view). With the ``FileDataTable`` a time
  window only decompresses the packets it overlaps; without one (an interrupted recording) the
  packet headers are scanned. Sizes read from the file are checked against the file's size
  before anything is allocated, and decompression is capped: a packet may inflate to at most
  ``A4_MAX_PACKET_BYTES`` (256 MiB), or to its FileDataTable element count times the element
  size plus 64 kB; a packet past its cap is reported like any damaged packet (a warning, the
  stream read up to there), and an allocation failure becomes a ``ReaderError`` naming the file.

  *Deviation from design.md ("AEDAT 4 through dv-processing"), on purpose:* dv-processing 2.0.4
  refuses a truncated file outright ("FileDataTable set but not present") and its Python API has
  no zero-copy numpy path to build an ``EventStore`` for writing. nrtool therefore reads and
  writes AEDAT 4 itself and uses dv-processing as the independent reference: every test file
  written here is read back by dv-processing (so it opens in DV), the real files are checked
  against it, and ``nrtool bench ingest`` times this reader against dv-processing's own read.
  The dv-processing path is available as the ``aedat4-dv`` reader
  (``open_recording(path, format="aedat4-dv")``).

**Frame timestamps** (``formats.md`` §4 pitfall): nrtool stamps every APS frame with its
**start of exposure** — AEDAT 4 ``timestampStartOfExposure`` when the file has it (this equals
dv-processing's ``Frame.timestamp``), else the ``timestamp`` field; AEDAT 3.1
``ts_startexposure``; AEDAT 2 the last reset read (global shutter).
"""

from __future__ import annotations

import os
import re
import struct
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Literal

import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.frames import ColorOrder, FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError, WriterError
from nrtool.io._chunks import EventChunker, FrameBatcher, warn_reader
from nrtool.io.base import EventWriter, Recording, StreamInfo, StreamKind
from nrtool.io.messages import decode_aedat4_events

__all__ = [
    "A4_MAX_PACKET_BYTES",
    "AEDAT4_EVENT_DTYPE",
    "Aedat2Recording",
    "Aedat3Recording",
    "Aedat4DvRecording",
    "Aedat4Recording",
    "Aedat4Writer",
    "AedatHeader",
    "parse_text_header",
    "write_aedat2",
]

_MAX_HEADER = 64 << 20  # jAER headers reach ~175 kB; anything beyond 64 MB is not a header
_BLOCK_RECORDS = 1 << 21  # AEDAT 2 records per read block (16 MB), bounds memory
_RESET_MIN_JUMP_US = 100_000  # a backward step larger than this, to below half, is a reset


# ================================================================== text header (all versions)
@dataclass
class AedatHeader:
    """The ASCII header of an AEDAT 1/2/3.1 file.

    Attributes:
        version: ``"1.0"``, ``"2.0"``, ``"3.1"`` …
        lines: the header lines without ``#`` and line ending.
        data_start: byte offset of the first data byte.
        chip: the jAER ``AEChip`` class, or None.
        sources: AEDAT 3.1 ``#Source <id>: <device>`` entries.
        start_time_ms: ``System.currentTimeMillis()`` creation time, when present.
    """

    version: str
    lines: list[str]
    data_start: int
    chip: str | None = None
    sources: dict[int, str] = field(default_factory=dict)
    start_time_ms: int | None = None


_TEXT_BYTES = frozenset(range(0x20, 0x7F)) | {0x09, 0x0D, 0x0A}
_END_MARKERS = (b"#!END-HEADER", b"#End Of ASCII Header")


def _is_text(line: bytes) -> bool:
    return all(b in _TEXT_BYTES for b in line)


def parse_text_header(
    fh: IO[bytes], path: Path, size: int, record_size: int | None = None
) -> AedatHeader:
    """Parse the ``#`` header lines of an AEDAT 1/2/3 file.

    The header ends at an end marker (``#!END-HEADER``, ``#End Of ASCII Header``) or at the
    first line that does not start with ``#`` or is not ASCII text. Both CRLF and LF endings are
    accepted. When ``record_size`` is given (AEDAT 1/2) and the data length is not a multiple of
    it, the last header line is taken back as data when that fixes the length: a first data
    byte 0x23 (``#``) must not swallow an event (``formats.md`` §1).

    Raises:
        ReaderError: a header longer than 64 MB (not an AEDAT file).
    """
    fh.seek(0)
    buf = fh.read(min(size, 1 << 20))
    pos = 0
    starts: list[int] = []
    raw: list[bytes] = []
    ended = False
    while pos < size:
        if pos >= len(buf) - 1 and len(buf) < size:
            buf += fh.read(min(size - len(buf), 4 << 20))
        if buf[pos : pos + 1] != b"#":
            break
        nl = buf.find(b"\n", pos)
        while nl < 0 and len(buf) < size:
            if len(buf) > _MAX_HEADER:
                msg = f"{path}: header line at offset {pos} runs past 64 MB; not an AEDAT file"
                raise ReaderError(msg)
            buf += fh.read(min(size - len(buf), 4 << 20))
            nl = buf.find(b"\n", pos)
        end = len(buf) if nl < 0 else nl + 1
        line = buf[pos:end]
        if not _is_text(line) or len(line) > 1 << 20:
            break  # binary data that happens to start with 0x23
        starts.append(pos)
        raw.append(line)
        pos = end
        if line.startswith(_END_MARKERS):
            ended = True
            break
    if record_size and not ended and raw:
        # Back off header lines that are really data (0x23 first data byte, formats.md §1).
        while raw and (size - pos) % record_size != 0:
            cand = starts[-1]
            if (size - cand) % record_size != 0 or raw[-1].startswith(b"#!AER"):
                break
            pos = cand
            starts.pop()
            raw.pop()
    lines = [r.rstrip(b"\r\n").decode("ascii", "replace")[1:] for r in raw]
    version = "1.0"
    if lines and lines[0].startswith("!AER-DAT"):
        version = lines[0][len("!AER-DAT") :].strip()
    hdr = AedatHeader(version=version, lines=lines, data_start=pos)
    for ln in lines:
        s = ln.strip()
        if s.startswith("AEChip:"):
            hdr.chip = s.split(":", 1)[1].strip()
        m = re.match(r"Source (\d+):\s*(.+)", s)
        if m:
            hdr.sources[int(m.group(1))] = m.group(2).strip()
        m = re.search(r"System\.currentTimeMillis\(\)\s+(\d+)", s)
        if m:
            hdr.start_time_ms = int(m.group(1))
    return hdr


def _chip_geometry(name: str | None) -> tuple[str, SensorGeometry] | None:
    """Map a jAER chip class or cAER source name to (address layout, sensor size)."""
    if not name:
        return None
    n = name.lower()
    if "dvs128" in n or "tmpdiff128" in n:
        return "dvs128", SensorGeometry(128, 128)
    if "dvxplorer" in n or "dvxp" in n:
        return "davis", SensorGeometry(640, 480)
    for key, size in (
        ("346", (346, 260)),
        ("240", (240, 180)),
        ("640", (640, 480)),
        ("208", (208, 192)),
        ("128", (128, 128)),
    ):
        if key in n:
            return "davis", SensorGeometry(*size)
    return None


# ================================================================== AEDAT 1.0 / 2.0
class _Unwrapper:
    """Stateful uint32 → int64 µs unwrapping across read blocks (``formats.md`` §2)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.offset = 0
        self.prev_raw: int | None = None
        self.n_resets = 0

    def __call__(
        self, raw: NDArray[np.int64], byte_offsets: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        if len(raw) == 0:
            return raw
        prev = np.empty_like(raw)
        prev[0] = raw[0] if self.prev_raw is None else self.prev_raw
        prev[1:] = raw[:-1]
        back = raw < prev
        delta = np.zeros_like(raw)
        if bool(back.any()):
            wrap = back & (prev >= (3 << 30)) & (raw < (1 << 30))
            reset = back & ~wrap & (prev - raw > _RESET_MIN_JUMP_US) & (raw < prev // 2)
            delta[wrap] = 1 << 32
            if bool(reset.any()):
                # A timestamp reset starts a new segment: continue from the last timestamp.
                delta[reset] = (prev - raw)[reset]
                first = int(np.argmax(reset))
                self.n_resets += int(np.count_nonzero(reset))
                warn_reader(
                    f"{self.path}: timestamp reset at byte {int(byte_offsets[first])} "
                    f"(raw {int(prev[first])} -> {int(raw[first])} µs); "
                    "treated as a segment boundary, later timestamps continue from the last one"
                )
        off = self.offset + np.cumsum(delta)
        self.offset = int(off[-1])
        self.prev_raw = int(raw[-1])
        return raw + off


class _ApsAssembler:
    """Assemble DAVIS APS samples into frames: one reset pass then one signal pass."""

    def __init__(self, sensor: SensorGeometry, build: bool) -> None:
        self.sensor = sensor
        self.build = build
        self._reset = np.zeros(sensor.shape, np.int32)
        self._signal = np.zeros(sensor.shape, np.int32)
        self._n_reset = 0
        self._n_signal = 0
        self._t_exposure = 0
        self._prev_rc = -1
        self.n_frames = 0
        self.t_first: int | None = None
        self.t_last: int | None = None

    def _finish(self) -> tuple[NDArray[np.uint8], int] | None:
        done = self._n_signal > 0 and self._n_signal >= self._n_reset
        out = None
        if done:
            self.n_frames += 1
            self.t_first = self._t_exposure if self.t_first is None else self.t_first
            self.t_last = self._t_exposure
            if self.build:
                img = np.clip(self._reset - self._signal, 0, 1023) >> 2
                out = (img.astype(np.uint8), self._t_exposure)
        if self.build:
            self._reset[:] = 0
            self._signal[:] = 0
        self._n_reset = self._n_signal = 0
        return out

    def push(
        self,
        x: NDArray[np.int64],
        y: NDArray[np.int64],
        rc: NDArray[np.int64],
        adc: NDArray[np.int64],
        t: NDArray[np.int64],
    ) -> list[tuple[NDArray[np.uint8], int]]:
        """Add samples (in file order); return the frames completed by them."""
        out: list[tuple[NDArray[np.uint8], int]] = []
        if len(rc) == 0:
            return out
        prev = np.empty_like(rc)
        prev[0] = self._prev_rc
        prev[1:] = rc[:-1]
        bounds = np.flatnonzero((rc == 0) & (prev == 1))
        edges = [0, *bounds.tolist(), len(rc)]
        for k in range(len(edges) - 1):  # loop over frames, not pixels
            if k > 0:
                fr = self._finish()
                if fr is not None:
                    out.append(fr)
            a, b = edges[k], edges[k + 1]
            seg_rc = rc[a:b]
            r = seg_rc == 0
            s = seg_rc == 1
            nr = int(np.count_nonzero(r))
            ns = int(np.count_nonzero(s))
            if nr:
                self._t_exposure = int(t[a:b][r][-1])  # global shutter: last reset read
            if self.build:
                ok = (x[a:b] >= 0) & (y[a:b] >= 0)
                rr, ss = r & ok, s & ok
                self._reset[y[a:b][rr], x[a:b][rr]] = adc[a:b][rr]
                self._signal[y[a:b][ss], x[a:b][ss]] = adc[a:b][ss]
            self._n_reset += nr
            self._n_signal += ns
        self._prev_rc = int(rc[-1])
        return out

    def flush(self) -> list[tuple[NDArray[np.uint8], int]]:
        """Complete the last frame if both passes are complete."""
        if self._n_signal and self._n_signal < self._n_reset:
            self._n_reset = self._n_signal = 0
            return []
        fr = self._finish()
        return [] if fr is None else [fr]


@dataclass
class _Aedat2Stats:
    n_dvs: int = 0
    n_on: int = 0
    t_first: int | None = None
    t_last: int | None = None
    n_special: int = 0
    n_aps: int = 0
    n_frames: int = 0
    n_imu_words: int = 0
    n_imu: int = 0
    t_frames: list[int] = field(default_factory=list)


class Aedat2Recording(Recording):
    """A jAER AEDAT 1.0 or 2.0 file (DVS128 or DAVIS address layouts).

    Streams: ``events``; ``frames`` (DAVIS APS) and ``imu`` when the file has them;
    ``triggers`` (special/external events) when present.
    """

    format = "aedat2"

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        try:
            self._size = self.path.stat().st_size
            with self.path.open("rb") as fh:
                rec = 6 if not fh.read(12).startswith(b"#!AER-DAT2") else 8
                self.header = parse_text_header(fh, self.path, self._size, rec)
        except OSError as err:
            msg = f"{self.path}: cannot read ({err})"
            raise ReaderError(msg) from err
        if self.header.version.startswith("1"):
            rec = 6
        elif self.header.version.startswith("2"):
            rec = 8
        else:
            msg = f"{self.path}: AEDAT version {self.header.version} is not 1.0 or 2.0"
            raise ReaderError(msg)
        self._rec = rec
        body = self._size - self.header.data_start
        self._n_records = body // rec
        self._trailing = body % rec
        self._dtype = np.dtype([("a", ">u2" if rec == 6 else ">u4"), ("t", ">u4")])
        geo = _chip_geometry(self.header.chip)
        if geo is None:
            geo = self._infer_layout()
        self.layout, self.sensor = geo
        self._stats: _Aedat2Stats | None = None
        self._warned_trailing = False

    # ------------------------------------------------------------------ layout
    def _infer_layout(self) -> tuple[str, SensorGeometry]:
        n = min(self._n_records, 100_000)
        if n == 0 or self._rec == 6:
            return "dvs128", SensorGeometry(128, 128)
        a = np.fromfile(self.path, self._dtype, count=n, offset=self.header.data_start)["a"]
        if int(a.max()) < 1 << 16:
            return "dvs128", SensorGeometry(128, 128)
        dvs = a[(a & 0x80000400) == 0].astype(np.int64)
        xr = int(((dvs >> 12) & 0x3FF).max()) if len(dvs) else 0
        yr = int(((dvs >> 22) & 0x1FF).max()) if len(dvs) else 0
        for w, h in ((240, 180), (346, 260), (640, 480)):
            if xr < w and yr < h:
                size = SensorGeometry(w, h)
                break
        else:
            size = SensorGeometry(xr + 1, yr + 1)
        warn_reader(
            f"{self.path}: no known AEChip in the header ({self.header.chip!r}); "
            f"assuming a DAVIS address layout of {size} from the data"
        )
        return "davis", size

    # ------------------------------------------------------------------ blocks
    def _blocks(self) -> Iterator[tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]]:
        """Yield (address, unwrapped t µs, byte offset) per block of records."""
        if self._trailing and not self._warned_trailing:
            self._warned_trailing = True
            cut = self.header.data_start + self._n_records * self._rec
            warn_reader(
                f"{self.path}: truncated: {self._trailing} trailing bytes at offset {cut} do not "
                f"form a {self._rec}-byte record; read up to there"
            )
        unwrap = _Unwrapper(self.path)
        with self.path.open("rb") as fh:
            for i in range(0, self._n_records, _BLOCK_RECORDS):
                n = min(_BLOCK_RECORDS, self._n_records - i)
                off = self.header.data_start + i * self._rec
                fh.seek(off)
                arr = np.fromfile(fh, self._dtype, count=n)
                a = arr["a"].astype(np.int64)
                offs = off + self._rec * np.arange(len(a), dtype=np.int64)
                t = unwrap(arr["t"].astype(np.int64), offs)
                yield a, t, offs

    def _classify(self, a: NDArray[np.int64]) -> dict[str, NDArray[np.bool_]]:
        if self.layout == "dvs128":
            ext = (a & 0x8000) != 0
            return {"dvs": ~ext, "special": ext}
        bit31 = (a & 0x80000000) != 0
        imu = (a & 0x80000C00) == 0x80000C00
        return {
            "dvs": ~bit31 & ((a & 0x400) == 0),
            "special": ~bit31 & ((a & 0x400) != 0),
            "aps": bit31 & ~imu,
            "imu": imu,
        }

    def _xyp(self, a: NDArray[np.int64]) -> tuple[NDArray[np.int64], ...]:
        w, h = self.sensor.width, self.sensor.height
        if self.layout == "dvs128":
            # jAER's DVS128/Tmpdiff128 extractors invert the raw bit (``fliptype``): raw 0 is
            # ON, raw 1 is OFF (formats.md §2). DAVIS chips (bit 11) are not inverted.
            xr, yr, p = (a >> 1) & 0x7F, (a >> 8) & 0x7F, 1 - (a & 1)
        else:
            xr, yr, p = (a >> 12) & 0x3FF, (a >> 22) & 0x1FF, (a >> 11) & 1
        # Lower-left origin and jAER's mirrored x → top-left image coordinates (formats.md §2).
        return (w - 1) - xr, (h - 1) - yr, p

    # ------------------------------------------------------------------ metadata
    def _scan(self) -> _Aedat2Stats:
        if self._stats is not None:
            return self._stats
        st = _Aedat2Stats()
        aps = _ApsAssembler(self.sensor, build=False)
        imu_carry = np.empty(0, np.int64)
        for a, t, _ in self._blocks():
            cls = self._classify(a)
            d = cls["dvs"]
            ad = a[d]
            if len(ad):
                x, y, p = self._xyp(ad)
                ok = (x >= 0) & (y >= 0)
                st.n_dvs += int(np.count_nonzero(ok))
                st.n_on += int(np.count_nonzero(p[ok]))
                td = t[d][ok]
                if len(td):
                    st.t_first = int(td[0]) if st.t_first is None else st.t_first
                    st.t_last = int(td[-1])
            st.n_special += int(np.count_nonzero(cls["special"]))
            if "aps" in cls:
                m = cls["aps"]
                st.n_aps += int(np.count_nonzero(m))
                am = a[m]
                aps.push(am, am, (am >> 10) & 3, am, t[m])
                imu_types = (a[cls["imu"]] >> 28) & 7
                st.n_imu_words += len(imu_types)
                imu_carry = np.concatenate([imu_carry, imu_types])
                n_full, imu_carry = _complete_imu(imu_carry)
                st.n_imu += n_full
        aps.flush()
        st.n_frames = aps.n_frames
        st.t_frames = [] if aps.t_first is None else [aps.t_first, int(aps.t_last or 0)]
        self._stats = st
        return st

    @property
    def streams(self) -> list[StreamInfo]:
        """``events`` plus ``frames``/``imu``/``triggers`` when the file holds them."""
        st = self._scan()
        extra = {"chip": self.header.chip, "version": self.header.version, "layout": self.layout}
        out = [
            StreamInfo(
                "events",
                "events",
                count=st.n_dvs,
                sensor=self.sensor,
                t_start_us=st.t_first,
                t_end_us=st.t_last,
                n_on=st.n_on,
                n_off=st.n_dvs - st.n_on,
                msg_type=f"AEDAT{self.header.version} {self.layout}",
                extra=extra,
            )
        ]
        if st.n_frames:
            out.append(
                StreamInfo(
                    "frames",
                    "frames",
                    count=st.n_frames,
                    sensor=self.sensor,
                    t_start_us=st.t_frames[0] if st.t_frames else None,
                    t_end_us=st.t_frames[1] if st.t_frames else None,
                    msg_type="APS (reset - signal)",
                )
            )
        if st.n_imu_words:
            out.append(StreamInfo("imu", "imu", count=st.n_imu, msg_type="IMU6 (7 words)"))
        if st.n_special:
            out.append(
                StreamInfo(
                    "triggers", "triggers", count=st.n_special, msg_type="special/external events"
                )
            )
        return out

    @property
    def metadata(self) -> dict[str, Any]:
        """Header fields."""
        return {
            "version": self.header.version,
            "chip": self.header.chip,
            "header_lines": len(self.header.lines),
            "data_start": self.header.data_start,
            "start_time_ms": self.header.start_time_ms,
        }

    # ------------------------------------------------------------------ payload
    def _iter_events(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[EventArray]:
        ch = EventChunker(self.sensor, chunk_size, start_us, stop_us, str(self.path))
        for a, t, _ in self._blocks():
            d = self._classify(a)["dvs"]
            x, y, p = self._xyp(a[d])
            ok = (x >= 0) & (y >= 0)
            yield from ch.push(x[ok], y[ok], t[d][ok], p[ok].astype(np.uint8))
            if ch.past_stop:
                break
        yield from ch.finish()

    def _iter_frames(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[FrameStream]:
        aps = _ApsAssembler(self.sensor, build=True)
        batch = FrameBatcher(chunk_size)

        def take(frs: list[tuple[NDArray[np.uint8], int]]) -> Iterator[FrameStream]:
            for img, ts in frs:
                if (start_us is None or ts >= start_us) and (stop_us is None or ts < stop_us):
                    yield from batch.push(img, ts, "gray")

        for a, t, _ in self._blocks():
            m = self._classify(a).get("aps")
            if m is None or not bool(m.any()):
                continue
            am = a[m]
            x, y, _ = self._xyp(am)
            yield from take(aps.push(x, y, (am >> 10) & 3, am & 0x3FF, t[m]))
        yield from take(aps.flush())
        yield from batch.finish()

    def read_imu(self) -> tuple[NDArray[np.int64], NDArray[np.int16]]:
        """Return the complete IMU samples as raw values.

        Returns:
            ``(t, values)``: t int64 µs, shape (n,), the timestamp of each sample's first word;
            values int16, shape (n, 7), columns ax, ay, az, temperature, gx, gy, gz (raw ADC
            counts; jAER's default scale is 8192 LSB/g and 65.5 LSB/(°/s)).
        """
        ts: list[NDArray[np.int64]] = []
        vals: list[NDArray[np.int16]] = []
        carry_a = np.empty(0, np.int64)
        carry_t = np.empty(0, np.int64)
        for a, t, _ in self._blocks():
            m = self._classify(a).get("imu")
            if m is None:
                break
            ca = np.concatenate([carry_a, a[m]])
            ct = np.concatenate([carry_t, t[m]])
            types = (ca >> 28) & 7
            starts = _imu_starts(types)
            if len(starts):
                idx = starts[:, None] + np.arange(7)
                raw = ((ca[idx] >> 12) & 0xFFFF).astype(np.uint16).view(np.int16)
                vals.append(raw)
                ts.append(ct[starts])
                rest = int(starts[-1]) + 7
            else:
                rest = max(0, len(ca) - 6)
            carry_a, carry_t = ca[rest:], ct[rest:]
        if len(carry_a):
            warn_reader(
                f"{self.path}: {len(carry_a)} trailing IMU words do not form a complete "
                "7-word sample (truncated file); dropped"
            )
        if not ts:
            return np.empty(0, np.int64), np.empty((0, 7), np.int16)
        return np.concatenate(ts), np.concatenate(vals)


def _imu_starts(types: NDArray[np.int64]) -> NDArray[np.int64]:
    """Indices of complete 7-word IMU samples (types 0..6 in a row), non-overlapping."""
    n = len(types)
    if n < 7:
        return np.empty(0, np.int64)
    ok = types[: n - 6] == 0
    for k in range(1, 7):
        ok &= types[k : n - 6 + k] == k
    return np.flatnonzero(ok).astype(np.int64)


def _complete_imu(types: NDArray[np.int64]) -> tuple[int, NDArray[np.int64]]:
    starts = _imu_starts(types)
    if len(starts):
        return len(starts), types[int(starts[-1]) + 7 :]
    return 0, types[max(0, len(types) - 6) :]


def write_aedat2(
    path: str | Path,
    events: EventArray,
    *,
    chip: str = "eu.seebetter.ini.chips.davis.DAVIS240C",
    aps_frames: list[tuple[int, NDArray[np.uint16], NDArray[np.uint16]]] | None = None,
    imu: list[tuple[int, NDArray[np.int16]]] | None = None,
    line_ending: bytes = b"\r\n",
) -> Path:
    """Write a jAER AEDAT 2.0 file per ``formats.md`` §2 (DAVIS or DVS128 layout).

    Used to produce test recordings (no reference writer exists on PyPI). Words are written in
    timestamp order; APS samples and IMU words are merged in at their timestamps.

    Args:
        path: output file (written to a temporary name and renamed).
        events: DVS events in top-left coordinates; the sensor must match the chip.
        chip: the ``# AEChip:`` class written into the header (selects layout and geometry).
        aps_frames: ``(t_us, reset, signal)`` per frame: the reset-read pass is stamped ``t_us``
            and the signal pass ``t_us + 1000``; reset/signal are uint16 (H, W) 10-bit ADC values.
        imu: ``(t_us, values)`` per sample, values int16 shape (7,) (ax, ay, az, temp, gx, gy, gz).
        line_ending: CRLF (jAER) or LF (as in tonic's sample header).
    """
    geo = _chip_geometry(chip)
    if geo is None:
        msg = f"unknown chip {chip!r}"
        raise ValueError(msg)
    layout, sensor = geo
    if sensor != events.sensor:
        msg = f"events of {events.sensor} do not match chip {chip} ({sensor})"
        raise ValueError(msg)
    w, h = sensor.width, sensor.height
    xr = (w - 1) - events.x.astype(np.int64)
    yr = (h - 1) - events.y.astype(np.int64)
    p = events.p.astype(np.int64)
    # DVS128: the raw polarity bit is inverted (raw 0 = ON, formats.md §2); DAVIS: 1 = ON.
    addr = yr << 8 | xr << 1 | (1 - p) if layout == "dvs128" else yr << 22 | xr << 12 | p << 11
    words_a = [addr]
    words_t = [events.t]
    for t0, reset, signal in aps_frames or []:
        yy, xx = np.mgrid[0:h, 0:w]
        base = (((h - 1) - yy.ravel()).astype(np.int64) << 22) | (
            ((w - 1) - xx.ravel()).astype(np.int64) << 12
        )
        base |= 1 << 31
        words_a += [base | reset.ravel().astype(np.int64), base | (1 << 10) | signal.ravel()]
        words_t += [np.full(w * h, t0, np.int64), np.full(w * h, t0 + 1000, np.int64)]
    for t0, vals in imu or []:
        v = np.asarray(vals, np.int16).astype(np.uint16).astype(np.int64)
        words_a.append((1 << 31) | (np.arange(7) << 28) | (v << 12) | 0xC00)
        words_t.append(np.full(7, t0, np.int64))
    a = np.concatenate(words_a)
    t = np.concatenate(words_t)
    order = np.argsort(t, kind="stable")
    rec = np.empty(len(a), np.dtype([("a", ">u4"), ("t", ">u4")]))
    rec["a"] = a[order].astype(np.uint32)
    rec["t"] = (t[order] & 0xFFFFFFFF).astype(np.uint32)
    nl = line_ending
    header = (
        b"#!AER-DAT2.0"
        + nl
        + b"# This is a raw AE data file - do not edit"
        + nl
        + b"# Data format is int32 address, int32 timestamp (8 bytes total), "
        b"repeated for each event"
        + nl
        + b"# Timestamps tick is 1 us"
        + nl
        + b"# AEChip: "
        + chip.encode()
        + nl
        + b"# End of Preferences for this AEChip"
        + nl
    )
    return _atomic_write(Path(path), [header, rec.tobytes()])


def _atomic_write(path: Path, parts: list[bytes]) -> Path:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        with tmp.open("wb") as fh:
            for b in parts:
                fh.write(b)
        tmp.replace(path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        msg = f"{path}: cannot write ({err})"
        raise WriterError(msg) from err
    return path


# ================================================================== AEDAT 3.1
_A3_HDR = np.dtype(
    [
        ("type", "<i2"),
        ("source", "<i2"),
        ("size", "<i4"),
        ("tsoff", "<i4"),
        ("overflow", "<i4"),
        ("capacity", "<i4"),
        ("number", "<i4"),
        ("valid", "<i4"),
    ]
)
_A3_POLARITY, _A3_FRAME, _A3_IMU6, _A3_IMU9, _A3_SPECIAL = 1, 2, 3, 4, 0
_A3_MIN_SIZE = {0: 8, 1: 8, 2: 36, 3: 36, 4: 48}
_A3_KIND: dict[int, StreamKind] = {
    _A3_POLARITY: "events",
    _A3_FRAME: "frames",
    _A3_IMU6: "imu",
    _A3_IMU9: "imu",
    _A3_SPECIAL: "triggers",
}
_A3_TRIGGER_TYPES = (2, 3, 4, 6, 7, 8, 9, 10, 11, 12, 13)


@dataclass(frozen=True)
class _A3Packet:
    offset: int  # byte offset of the packet header
    type: int
    source: int
    size: int
    tsoff: int
    overflow: int
    capacity: int
    number: int


class Aedat3Recording(Recording):
    """A cAER AEDAT 3.1 file: polarity, frame, IMU6/9 and special event packets (§3).

    Streams: ``events`` (polarity), ``frames``, ``imu`` and ``triggers`` (external-input
    special events) of the first source; further sources get ``@<id>`` suffixes.
    """

    format = "aedat3"

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        try:
            self._size = self.path.stat().st_size
            with self.path.open("rb") as fh:
                self.header = parse_text_header(fh, self.path, self._size)
                self._packets = self._scan_packets(fh)
        except OSError as err:
            msg = f"{self.path}: cannot read ({err})"
            raise ReaderError(msg) from err
        if not self.header.version.startswith("3"):
            msg = f"{self.path}: AEDAT version {self.header.version} is not 3.x"
            raise ReaderError(msg)
        if self.header.lines and not any(ln.startswith("!END-HEADER") for ln in self.header.lines):
            warn_reader(f"{self.path}: AEDAT 3 header has no #!END-HEADER line")
        self._sensors: dict[int, SensorGeometry] = {}
        self._streams: list[StreamInfo] | None = None

    def _scan_packets(self, fh: IO[bytes]) -> list[_A3Packet]:
        pos = self.header.data_start
        out: list[_A3Packet] = []
        fh.seek(pos)
        while pos < self._size:
            raw = fh.read(28)
            if len(raw) < 28:
                warn_reader(
                    f"{self.path}: truncated: packet header at offset {pos} has only "
                    f"{len(raw)} of 28 bytes; read up to there"
                )
                break
            h = np.frombuffer(raw, _A3_HDR)[0]
            typ, size, cap, num = (
                int(h["type"]),
                int(h["size"]),
                int(h["capacity"]),
                int(h["number"]),
            )
            if (
                typ < 0
                or size <= 0
                or cap < 0
                or num < 0
                or num > cap
                or size < _A3_MIN_SIZE.get(typ, 4)
                or not 0 <= int(h["tsoff"]) <= size - 4
            ):
                warn_reader(
                    f"{self.path}: corrupt packet header at offset {pos} (type {typ}, "
                    f"eventSize {size}, capacity {cap}, number {num}); read up to there"
                )
                break
            body = size * cap
            if pos + 28 + body > self._size:
                warn_reader(
                    f"{self.path}: truncated: packet at offset {pos} needs {body} body bytes, "
                    f"the file ends after {self._size - pos - 28}; read up to there"
                )
                break
            out.append(
                _A3Packet(
                    pos, typ, int(h["source"]), size, int(h["tsoff"]), int(h["overflow"]), cap, num
                )
            )
            pos += 28 + body
            fh.seek(pos)
        return out

    def _body(self, fh: IO[bytes], pk: _A3Packet) -> NDArray[np.uint8]:
        fh.seek(pk.offset + 28)
        return np.frombuffer(fh.read(pk.size * pk.number), np.uint8)

    def _sensor_of(self, source: int) -> SensorGeometry:
        if source in self._sensors:
            return self._sensors[source]
        geo = _chip_geometry(self.header.sources.get(source))
        if geo is not None:
            sensor = geo[1]
        else:
            mx = my = 0
            with self.path.open("rb") as fh:
                for pk in self._packets:
                    if pk.type == _A3_POLARITY and pk.source == source and pk.number:
                        d = self._body(fh, pk).view("<u4")[0::2]
                        mx = max(mx, int((d >> 17).max()))
                        my = max(my, int(((d >> 2) & 0x7FFF).max()))
            sensor = SensorGeometry(mx + 1, my + 1)
            warn_reader(
                f"{self.path}: unknown source {self.header.sources.get(source)!r}; "
                f"sensor size {sensor} taken from the largest coordinates"
            )
        self._sensors[source] = sensor
        return sensor

    def _name(self, base: str, source: int, first: int) -> str:
        return base if source == first else f"{base}@{source}"

    def _polarity(self, body: NDArray[np.uint8], pk: _A3Packet) -> tuple[NDArray[np.int64], ...]:
        rec = body.reshape(pk.number, pk.size)
        data = rec[:, :4].copy().view("<u4").ravel().astype(np.int64)
        ts = rec[:, pk.tsoff : pk.tsoff + 4].copy().view("<i4").ravel().astype(np.int64)
        ok = (data & 1) == 1
        data, ts = data[ok], ts[ok]
        t = (np.int64(pk.overflow) << 31) | ts
        return data >> 17, (data >> 2) & 0x7FFF, (data >> 1) & 1, t

    @property
    def streams(self) -> list[StreamInfo]:
        """One stream per packet type (and source) present."""
        if self._streams is not None:
            return self._streams
        first = min((pk.source for pk in self._packets), default=1)
        agg: dict[tuple[StreamKind, int], dict[str, Any]] = {}
        with self.path.open("rb") as fh:
            for pk in self._packets:
                kind = _A3_KIND.get(pk.type)
                if kind is None:
                    continue
                a = agg.setdefault((kind, pk.source), {"count": 0, "on": 0, "t0": None, "t1": None})
                body = self._body(fh, pk)
                if pk.type == _A3_POLARITY:
                    _, _, p, t = self._polarity(body, pk)
                    a["count"] += len(t)
                    a["on"] += int(np.count_nonzero(p))
                    if len(t):
                        a["t0"] = int(t[0]) if a["t0"] is None else a["t0"]
                        a["t1"] = int(t[-1])
                elif pk.type == _A3_SPECIAL:
                    d = body.reshape(pk.number, pk.size)[:, :4].copy().view("<u4").ravel()
                    typ = (d >> 1) & 0x7F
                    a["count"] += int(
                        np.count_nonzero(((d & 1) == 1) & np.isin(typ, _A3_TRIGGER_TYPES))
                    )
                else:
                    d = body.reshape(pk.number, pk.size)[:, :4].copy().view("<u4").ravel()
                    a["count"] += int(np.count_nonzero(d & 1))
        out: list[StreamInfo] = []
        for (kind, src), a in sorted(agg.items(), key=lambda kv: (kv[0][1], kv[0][0])):
            if kind == "triggers" and a["count"] == 0:
                continue
            name = self._name(kind, src, first)
            dev = self.header.sources.get(src)
            if kind == "events":
                out.append(
                    StreamInfo(
                        name,
                        "events",
                        count=a["count"],
                        sensor=self._sensor_of(src),
                        t_start_us=a["t0"],
                        t_end_us=a["t1"],
                        n_on=a["on"],
                        n_off=a["count"] - a["on"],
                        msg_type="AEDAT3.1 polarity",
                        extra={"source": dev, "source_id": src},
                    )
                )
            else:
                out.append(
                    StreamInfo(
                        name,
                        kind,
                        count=a["count"],
                        msg_type=f"AEDAT3.1 {kind}",
                        extra={"source": dev, "source_id": src},
                    )
                )
        self._streams = out
        return out

    def _source_of(self, info: StreamInfo) -> int:
        return int(info.extra.get("source_id", 1))

    def _iter_events(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[EventArray]:
        src = self._source_of(info)
        ch = EventChunker(self._sensor_of(src), chunk_size, start_us, stop_us, str(self.path))
        with self.path.open("rb") as fh:
            for pk in self._packets:
                if pk.type != _A3_POLARITY or pk.source != src or pk.number == 0:
                    continue
                x, y, p, t = self._polarity(self._body(fh, pk), pk)
                yield from ch.push(x, y, t, p.astype(np.uint8))
                if ch.past_stop:
                    break
        yield from ch.finish()

    def _iter_frames(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[FrameStream]:
        src = self._source_of(info)
        batch = FrameBatcher(chunk_size)
        with self.path.open("rb") as fh:
            for pk in self._packets:
                if pk.type != _A3_FRAME or pk.source != src or pk.number == 0:
                    continue
                rec = self._body(fh, pk).reshape(pk.number, pk.size)
                for r in rec:  # one frame per event: loop over frames, not pixels
                    info_w, _sof, _eof, soe, _eoe, lx, ly = (int(v) for v in r[:28].view("<i4"))
                    if not info_w & 1:
                        continue
                    chans = (info_w >> 1) & 7
                    t = (pk.overflow << 31) | soe
                    if (start_us is not None and t < start_us) or (
                        stop_us is not None and t >= stop_us
                    ):
                        continue
                    npx = lx * ly * chans
                    if lx <= 0 or ly <= 0 or 36 + 2 * npx > pk.size:
                        warn_reader(
                            f"{self.path}: frame at offset {pk.offset} has a bad size {lx}x{ly}"
                        )
                        continue
                    px = (r[36 : 36 + 2 * npx].view("<u2") >> 8).astype(np.uint8)
                    c: ColorOrder = "gray" if chans == 1 else "rgb"
                    img = px.reshape(ly, lx) if chans == 1 else px.reshape(ly, lx, chans)[..., :3]
                    yield from batch.push(img, t, c)
        yield from batch.finish()


# ================================================================== AEDAT 4.0: FlatBuffers
AEDAT4_EVENT_DTYPE = np.dtype(
    {
        "names": ["t", "x", "y", "p"],
        "formats": ["<i8", "<i2", "<i2", "u1"],
        "offsets": [0, 8, 10, 12],
        "itemsize": 16,
    }
)
_A4_IMU_DTYPE = np.dtype(
    {
        "names": ["t", "temperature", "ax", "ay", "az", "gx", "gy", "gz", "mx", "my", "mz"],
        "formats": ["<i8"] + ["<f4"] * 10,
        "offsets": [0, 8, 12, 16, 20, 24, 28, 32, 36, 40, 44],
        "itemsize": 48,
    }
)
_A4_TRIG_DTYPE = np.dtype(
    {"names": ["t", "type"], "formats": ["<i8", "i1"], "offsets": [0, 8], "itemsize": 16}
)
_A4_COMPRESSION = {0: "NONE", 1: "LZ4", 2: "LZ4_HIGH", 3: "ZSTD", 4: "ZSTD_HIGH"}
_A4_KIND: dict[str, StreamKind] = {
    "EVTS": "events",
    "FRME": "frames",
    "IMUS": "imu",
    "TRIG": "triggers",
}


class _CorruptError(Exception):
    """Internal: a FlatBuffer or compressed body does not decode (message says why)."""


class _FB:
    """Minimal bounds-checked FlatBuffer reader (little-endian) over ``buf[base:]``."""

    def __init__(self, buf: bytes, base: int = 0) -> None:
        self.buf = buf
        self.base = base
        self.n = len(buf)

    def _u(self, fmt: str, pos: int) -> int:
        size = struct.calcsize(fmt)
        if pos < 0 or pos + size > self.n:
            msg = f"FlatBuffer offset {pos} out of range ({self.n} bytes)"
            raise _CorruptError(msg)
        v: int = struct.unpack_from(fmt, self.buf, pos)[0]
        return v

    def root(self) -> int:
        return self.base + self._u("<I", self.base)

    def ident(self) -> bytes:
        return bytes(self.buf[self.base + 4 : self.base + 8])

    def fields(self, table: int) -> list[int]:
        """Absolute position of each field of ``table`` (0 = absent)."""
        vt = table - self._u("<i", table)
        vsize = self._u("<H", vt)
        if vsize < 4 or vsize % 2:
            msg = f"bad FlatBuffer vtable size {vsize} at {vt}"
            raise _CorruptError(msg)
        offs = [self._u("<H", vt + 4 + 2 * i) for i in range((vsize - 4) // 2)]
        return [table + o if o else 0 for o in offs]

    def get(self, fields: list[int], i: int, fmt: str, default: int) -> int:
        return default if i >= len(fields) or not fields[i] else self._u(fmt, fields[i])

    def vector(self, fields: list[int], i: int, elem: int) -> tuple[int, int]:
        """(start of elements, length) of vector field ``i`` with ``elem``-byte elements."""
        if i >= len(fields) or not fields[i]:
            return 0, 0
        v = fields[i] + self._u("<I", fields[i])
        n = self._u("<I", v)
        if v + 4 + n * elem > self.n:
            msg = f"FlatBuffer vector of {n}x{elem} bytes at {v} overruns the {self.n}-byte buffer"
            raise _CorruptError(msg)
        return v + 4, n

    def string(self, fields: list[int], i: int) -> str:
        start, n = self.vector(fields, i, 1)
        return bytes(self.buf[start : start + n]).decode("utf-8", "replace")


#: Largest decompressed AEDAT 4 packet (or FileDataTable) nrtool accepts: 256 MiB. DV writes
#: event packets of a few thousand events and one frame per packet (a 4096x2160 RGBA frame is
#: 34 MiB), so anything larger is a damaged or hostile file (a 73 kB ZSTD packet of RLE blocks
#: inflates to gigabytes). Packets whose element count is known from the FileDataTable get a
#: tighter cap (count x element size + slack).
A4_MAX_PACKET_BYTES = 256 << 20
_A4_PACKET_SLACK = 64 << 10  # FlatBuffer overhead allowed on top of count x element size
_INFLATE_STEP = 16 << 20  # decompress in steps of this size, so the cap bounds memory
_A4_ELEMENT_SIZE = {"EVTS": 16, "IMUS": 48, "TRIG": 16}


class _TooLargeError(_CorruptError):
    """Internal: a compressed body inflates past its cap (a decompression bomb)."""


def _decompress(
    body: bytes, compression: int, max_length: int = -1, cap: int = A4_MAX_PACKET_BYTES
) -> bytes:
    """Decompress an AEDAT 4 packet body.

    Args:
        body: the compressed bytes.
        compression: IOHeader compression code (0 none, 1/2 LZ4, 3/4 ZSTD).
        max_length: return only the first ``max_length`` bytes (-1: all of it).
        cap: with ``max_length`` -1, the most bytes the body may inflate to.

    Raises:
        _TooLargeError: the body inflates past ``cap`` bytes (decoding stops there).
        _CorruptError: the body does not decompress.
    """
    limit = max_length if max_length >= 0 else cap + 1
    if compression == 0:
        if max_length < 0 and len(body) > cap:
            msg = f"packet of {len(body)} bytes exceeds the {cap}-byte limit"
            raise _TooLargeError(msg)
        return body if max_length < 0 else body[:max_length]
    if compression not in (1, 2, 3, 4):
        msg = f"unknown compression {compression}"
        raise _CorruptError(msg)
    name = _A4_COMPRESSION[compression]
    out = bytearray()
    truncated = False
    try:
        if compression in (1, 2):
            import lz4.frame  # type: ignore[import-untyped]

            d = lz4.frame.LZ4FrameDecompressor()
            data = body
            while len(out) < limit:
                part: bytes = d.decompress(data, max_length=min(_INFLATE_STEP, limit - len(out)))
                data = b""
                out += part
                if d.eof:
                    break
                if not part:
                    truncated = bool(d.needs_input)
                    break
        else:
            import zstandard

            with zstandard.ZstdDecompressor().stream_reader(body) as r:
                while len(out) < limit:
                    chunk: bytes = r.read(min(_INFLATE_STEP, limit - len(out)))
                    if not chunk:
                        break
                    out += chunk
    except MemoryError:
        msg = f"{name} data needs more memory than is available to decompress"
        raise _TooLargeError(msg) from None
    except Exception as err:  # lz4/zstd raise their own error types; all mean "corrupt"
        msg = f"{name} data does not decompress ({err})"
        raise _CorruptError(msg) from err
    if max_length < 0 and len(out) > cap:
        msg = (
            f"{name} data of {len(body)} bytes inflates to more than {cap} bytes, more than "
            "a packet can hold (decompression bomb?)"
        )
        raise _TooLargeError(msg)
    if truncated and max_length < 0:
        msg = f"{name} frame is truncated ({len(out)} bytes decoded)"
        raise _CorruptError(msg)
    return bytes(out)


@dataclass
class _A4Packet:
    stream: int
    offset: int  # byte offset of the packet body (after the 8-byte header)
    size: int
    n: int | None = None
    t0: int | None = None
    t1: int | None = None


@dataclass
class _A4Stream:
    id: int
    type: str
    name: str
    sensor: SensorGeometry | None
    source: str | None
    compression: str | None


class Aedat4Recording(Recording):
    """An AEDAT 4.0 file (iniVation DV, dv-processing): events, frames, IMU and triggers (§4)."""

    format = "aedat4"

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        try:
            self._fh: IO[bytes] = self.path.open("rb")
        except OSError as err:
            msg = f"{self.path}: cannot read ({err})"
            raise ReaderError(msg) from err
        self._size = self.path.stat().st_size
        try:
            self._read_header()
        except BaseException:
            self._fh.close()
            raise
        self._index: list[_A4Packet] | None = None
        self._index_complete = True
        self._streams: list[StreamInfo] | None = None

    # ------------------------------------------------------------------ header
    def _read_header(self) -> None:
        fh = self._fh
        head = fh.read(18)
        if not head.startswith(AEDAT4_MAGIC_BYTES):
            msg = f"{self.path}: not AEDAT 4.0 (expected {AEDAT4_MAGIC_BYTES!r} at offset 0)"
            raise ReaderError(msg)
        if len(head) < 18:
            msg = f"{self.path}: truncated at offset {len(head)}: expected the IOHeader length"
            raise ReaderError(msg)
        n = struct.unpack_from("<I", head, 14)[0]
        if 18 + n > self._size:
            # checked before reading: a length of 0xfffffff0 must not allocate 4 GB
            msg = (
                f"{self.path}: truncated or corrupt IOHeader: {n} bytes declared at offset 14, "
                f"the file has {max(0, self._size - 18)} after it"
            )
            raise ReaderError(msg)
        hb = fh.read(n)
        if len(hb) < n:
            msg = f"{self.path}: truncated IOHeader: {n} bytes expected at 18, {len(hb)} present"
            raise ReaderError(msg)
        try:
            fb = _FB(hb)
            f = fb.fields(fb.root())
            self.compression = fb.get(f, 0, "<i", 0)
            self.data_table_position = fb.get(f, 1, "<q", -1)
            info = fb.string(f, 2)
        except _CorruptError as err:
            msg = f"{self.path}: corrupt IOHeader at offset 18 ({err})"
            raise ReaderError(msg) from None
        if self.compression not in _A4_COMPRESSION:
            msg = f"{self.path}: unknown compression {self.compression} in the IOHeader"
            raise ReaderError(msg)
        self._data_start = 18 + n
        self.info_xml = info
        self._defs = self._parse_info(info)

    def _parse_info(self, info: str) -> dict[int, _A4Stream]:
        try:
            root = ET.fromstring(info.rstrip("\x00"))
        except ET.ParseError as err:
            msg = f"{self.path}: IOHeader infoNode is not valid XML ({err})"
            raise ReaderError(msg) from None
        defs: dict[int, _A4Stream] = {}
        out_info = next((n for n in root.iter("node") if n.get("name") == "outInfo"), None)
        if out_info is None:
            return defs
        for node in out_info.findall("node"):
            try:
                sid = int(node.get("name", ""))
            except ValueError:
                continue
            attrs = {a.get("key"): (a.text or "") for a in node.findall("attr")}
            inf = node.find("node[@name='info']")
            iattrs = (
                {} if inf is None else {a.get("key"): (a.text or "") for a in inf.findall("attr")}
            )
            sensor = None
            if "sizeX" in iattrs and "sizeY" in iattrs:
                try:
                    sensor = SensorGeometry(int(iattrs["sizeX"]), int(iattrs["sizeY"]))
                except ValueError:
                    sensor = None
            typ = attrs.get("typeIdentifier", "")
            defs[sid] = _A4Stream(
                sid,
                typ,
                str(attrs.get("originalOutputName") or _A4_KIND.get(typ, f"stream{sid}")),
                sensor,
                iattrs.get("source"),
                attrs.get("compression"),
            )
        names = [d.name for d in defs.values()]
        for d in defs.values():
            if names.count(d.name) > 1:
                d.name = f"{d.name}{d.id}"
        return defs

    # ------------------------------------------------------------------ packet index
    def _packets(self) -> list[_A4Packet]:
        if self._index is None:
            table = self._read_table() if self.data_table_position >= 0 else None
            self._index = table if table is not None else self._scan()
        return self._index

    def _read_table(self) -> list[_A4Packet] | None:
        pos = self.data_table_position
        if pos < self._data_start or pos >= self._size:
            warn_reader(
                f"{self.path}: FileDataTable expected at offset {pos} but the file ends at "
                f"{self._size} (truncated); scanning the packets instead"
            )
            return None
        self._fh.seek(pos)
        body = self._fh.read(self._size - pos)
        # 48 bytes per entry and at least 9 file bytes per packet: a table inflating beyond
        # ~6x the file cannot be one
        cap = min(A4_MAX_PACKET_BYTES, 6 * self._size + _A4_PACKET_SLACK)
        try:
            raw = _decompress(body, self.compression, cap=cap)
            fb = _FB(raw, 4)
            if fb.ident() != b"FTAB":
                msg = f"identifier {fb.ident()!r} is not b'FTAB'"
                raise _CorruptError(msg)  # noqa: TRY301 - handled below with the others
            f = fb.fields(fb.root())
            start, n = fb.vector(f, 0, 4)
            out: list[_A4Packet] = []
            for k in range(n):
                e = start + 4 * k
                tab = e + fb._u("<I", e)
                ef = fb.fields(tab)
                sid = fb.get(ef, 1, "<i", 0) if len(ef) > 1 and ef[1] else 0
                size = fb._u("<i", ef[1] + 4) if len(ef) > 1 and ef[1] else 0
                out.append(
                    _A4Packet(
                        sid,
                        fb.get(ef, 0, "<q", 0),
                        size,
                        fb.get(ef, 2, "<q", 0),
                        fb.get(ef, 3, "<q", 0),
                        fb.get(ef, 4, "<q", 0),
                    )
                )
        except _CorruptError as err:
            warn_reader(
                f"{self.path}: FileDataTable at offset {pos} is corrupt ({err}); "
                "scanning the packets"
            )
            return None
        for pk in out:
            if pk.offset < self._data_start or pk.offset + pk.size > self._size or pk.size < 0:
                warn_reader(
                    f"{self.path}: FileDataTable entry points outside the file (offset "
                    f"{pk.offset}, size {pk.size}); scanning the packets"
                )
                return None
            d = self._defs.get(pk.stream)
            elem = _A4_ELEMENT_SIZE.get(d.type, 1) if d is not None else 1
            n = pk.n or 0
            if n < 0 or n * elem > A4_MAX_PACKET_BYTES or (self.compression == 0 and n > pk.size):
                warn_reader(
                    f"{self.path}: FileDataTable entry at offset {pk.offset} declares {n} "
                    f"elements in a {pk.size}-byte packet, which cannot be; scanning the packets"
                )
                return None
        out.sort(key=lambda p: p.offset)
        return out

    def _scan(self) -> list[_A4Packet]:
        """Walk the packet headers from the data start (no data table, or a damaged one)."""
        end = (
            self.data_table_position if self.data_table_position >= self._data_start else self._size
        )
        end = min(end, self._size)
        pos = self._data_start
        out: list[_A4Packet] = []
        fh = self._fh
        while pos < end:
            fh.seek(pos)
            hdr = fh.read(8)
            if len(hdr) < 8:
                self._index_complete = False
                warn_reader(
                    f"{self.path}: truncated at offset {pos}: expected an 8-byte packet header, "
                    f"{len(hdr)} bytes left; read up to there"
                )
                break
            sid, size = struct.unpack("<ii", hdr)
            if size <= 0 or sid not in self._defs:
                self._index_complete = False
                warn_reader(
                    f"{self.path}: corrupt packet header at offset {pos} (stream {sid}, size "
                    f"{size}); read up to there"
                )
                break
            if pos + 8 + size > end:
                self._index_complete = False
                warn_reader(
                    f"{self.path}: truncated at offset {pos}: packet of {size} bytes expected, "
                    f"{end - pos - 8} present; read up to there"
                )
                break
            out.append(_A4Packet(sid, pos + 8, size))
            pos += 8 + size
        return out

    def _decode(self, pk: _A4Packet, raw: bytes | None = None) -> tuple[_FB, list[int]] | None:
        """Decompress one packet (or use its ``raw`` decompressed bytes); None when damaged."""
        try:
            if raw is None:
                raw = self._inflate(self._body(pk), pk)
            fb = _FB(raw, 4)
            return fb, fb.fields(fb.root())
        except _CorruptError as err:
            self._warn_damaged(pk, err)
            return None
        except MemoryError:
            msg = (
                f"{self.path}: out of memory decoding the packet at offset {pk.offset - 8} "
                f"({pk.size} bytes)"
            )
            raise ReaderError(msg) from None

    def _warn_damaged(self, pk: _A4Packet, err: Exception) -> None:
        name = self._defs[pk.stream].name if pk.stream in self._defs else pk.stream
        warn_reader(
            f"{self.path}: damaged packet at offset {pk.offset - 8} (stream {name}): {err}; "
            "reading of this stream stops there"
        )

    def _body(self, pk: _A4Packet) -> bytes:
        self._fh.seek(pk.offset)
        return self._fh.read(pk.size)

    def _cap(self, pk: _A4Packet) -> int:
        """Most bytes packet ``pk`` may inflate to (tighter when the table gives its count)."""
        d = self._defs.get(pk.stream)
        elem = _A4_ELEMENT_SIZE.get(d.type) if d is not None else None
        if elem is not None and pk.n is not None and pk.n >= 0:
            return min(A4_MAX_PACKET_BYTES, pk.n * elem + _A4_PACKET_SLACK)
        return A4_MAX_PACKET_BYTES

    def _inflate(self, body: bytes, pk: _A4Packet) -> bytes:
        if len(body) < pk.size:
            msg = f"only {len(body)} of {pk.size} bytes present"
            raise _CorruptError(msg)
        return _decompress(body, self.compression, cap=self._cap(pk))

    def _count(self, pk: _A4Packet) -> int:
        """Element count of a packet from its first decompressed bytes (no full decode)."""
        if pk.n is not None:
            return pk.n
        typ = self._defs[pk.stream].type
        if typ == "FRME":
            return 1
        elem = _A4_ELEMENT_SIZE.get(typ)
        try:
            fb = _FB(_decompress(self._body(pk), self.compression, 256), 4)
            f = fb.fields(fb.root())
            v = f[0] + fb._u("<I", f[0]) if f and f[0] else 0
            n = fb._u("<I", v) if v else 0
            if elem is None or n * elem <= self._cap(pk):
                return n
        except _CorruptError:
            pass
        # The head does not decode or declares more elements than a packet can hold: decode
        # the whole packet (capped) and take the length its vector really has.
        dec = self._decode(pk)
        if dec is None:
            return 0
        fb, f = dec
        try:
            return fb.vector(f, 0, elem or 1)[1]
        except _CorruptError as err:
            self._warn_damaged(pk, err)
            return 0

    # ------------------------------------------------------------------ metadata
    @property
    def streams(self) -> list[StreamInfo]:
        """The declared streams (a declared stream may have no packets)."""
        if self._streams is not None:
            return self._streams
        pks = self._packets()
        out: list[StreamInfo] = []
        for sid, d in sorted(self._defs.items()):
            mine = [p for p in pks if p.stream == sid]
            count = sum(self._count(p) for p in mine)
            t0 = t1 = None
            if d.type != "FRME" and mine and all(p.t0 is not None for p in mine) and count:
                nz = [p for p in mine if (p.n or 0) > 0] or mine
                t0, t1 = nz[0].t0, nz[-1].t1
            elif mine and d.type in ("EVTS", "FRME", "IMUS", "TRIG"):
                t0, t1 = self._first_last_t(mine, d.type)
            kind = _A4_KIND.get(d.type, "other")
            sensor = d.sensor if kind in ("events", "frames") else None
            if sensor is None and kind in ("events", "frames") and mine:
                # no usable sizeX/sizeY: infer it once here, so inspect and convert agree
                sensor = self._infer_size(d, mine)
            out.append(
                StreamInfo(
                    d.name,
                    kind,
                    count=count,
                    sensor=sensor,
                    t_start_us=t0,
                    t_end_us=t1,
                    msg_type=d.type,
                    extra={
                        "stream_id": sid,
                        "source": d.source,
                        "packets": len(mine),
                        "compression": _A4_COMPRESSION[self.compression],
                    },
                )
            )
        self._streams = out
        return out

    def _first_last_t(self, pks: list[_A4Packet], typ: str) -> tuple[int | None, int | None]:
        ts: list[int] = []
        for pk in (pks[0], pks[-1]):
            dec = self._decode(pk)
            if dec is None:
                continue
            fb, f = dec
            try:
                if typ == "FRME":
                    ts.append(_frame_time(fb, f))
                    continue
                start, n = fb.vector(f, 0, {"EVTS": 16, "IMUS": 48, "TRIG": 16}[typ])
            except _CorruptError as err:
                self._warn_damaged(pk, err)
                continue
            if n:
                ts += [
                    fb._u("<q", start),
                    fb._u("<q", start + (n - 1) * (16 if typ != "IMUS" else 48)),
                ]
        return (min(ts), max(ts)) if ts else (None, None)

    @property
    def metadata(self) -> dict[str, Any]:
        """Header fields: compression, data table position, the raw infoNode XML."""
        return {
            "compression": _A4_COMPRESSION[self.compression],
            "data_table_position": self.data_table_position,
            "info_xml": self.info_xml,
            "camera": next((d.source for d in self._defs.values() if d.source), None),
        }

    def _stream_packets(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None
    ) -> Iterator[_A4Packet]:
        sid = int(info.extra["stream_id"])
        for pk in self._packets():
            if pk.stream != sid:
                continue
            if pk.t0 is not None and pk.t1 is not None and (pk.n or 0) > 0:
                if stop_us is not None and pk.t0 >= stop_us:
                    break
                if start_us is not None and pk.t1 < start_us:
                    continue
            yield pk

    # ------------------------------------------------------------------ payload
    def _vectors(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, item_size: int
    ) -> Iterator[tuple[bytes, int, int]]:
        """Yield ``(buffer, offset, count)`` of each packet's element vector (field 0).

        Reading stops, with a warning naming the offset, at the first damaged packet.
        """
        for pk in self._stream_packets(info, start_us, stop_us):
            dec = self._decode(pk)
            if dec is None:
                return
            fb, f = dec
            try:
                start, n = fb.vector(f, 0, item_size)
            except _CorruptError as err:
                self._warn_damaged(pk, err)
                return
            yield fb.buf, start, n

    def _iter_events(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[EventArray]:
        sensor = info.sensor or self._infer_sensor(info)
        ch = EventChunker(sensor, chunk_size, start_us, stop_us, str(self.path))
        for buf, start, n in self._vectors(info, start_us, stop_us, 16):
            if not n:
                continue
            yield from ch.push_into(n, _a4_filler(buf, start, n))
            if ch.past_stop:
                break
        yield from ch.finish()

    def _infer_sensor(self, info: StreamInfo) -> SensorGeometry:
        d = self._defs[int(info.extra["stream_id"])]
        mine = [p for p in self._packets() if p.stream == d.id]
        return self._infer_size(d, mine) or SensorGeometry(1, 1)

    def _infer_size(self, d: _A4Stream, pks: list[_A4Packet]) -> SensorGeometry | None:
        """Sensor of a stream without a usable sizeX/sizeY: events' extent or the first frame.

        Returns None when no packet decodes. Warns once, naming the size chosen.
        """
        if d.type == "FRME":
            for pk in pks:
                dec = self._decode(pk)
                if dec is None:
                    return None
                fb, f = dec
                try:
                    w, h = fb.get(f, 6, "<h", 0), fb.get(f, 7, "<h", 0)
                except _CorruptError:
                    return None
                if w > 0 and h > 0:
                    size = SensorGeometry(w, h)
                    warn_reader(
                        f"{self.path}: stream {d.name} declares no usable sizeX/sizeY; using "
                        f"{size} from its first frame"
                    )
                    return size
            return None
        if d.type != "EVTS":
            return None
        mx = my = -1
        for pk in pks:
            dec = self._decode(pk)
            if dec is None:
                break
            fb, f = dec
            try:
                start, n = fb.vector(f, 0, 16)
            except _CorruptError:
                break
            if n:
                ev = np.frombuffer(fb.buf, AEDAT4_EVENT_DTYPE, count=n, offset=start)
                x, y = ev["x"].astype(np.int64), ev["y"].astype(np.int64)
                mx, my = max(mx, int(x.max())), max(my, int(y.max()))
        if mx < 0 or my < 0:
            return None
        size = SensorGeometry(min(mx + 1, 32768), min(my + 1, 32768))
        warn_reader(
            f"{self.path}: stream {d.name} declares no usable sizeX/sizeY; using {size}, "
            "the extent of its events (inspect and convert use the same)"
        )
        return size

    def _iter_frames(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[FrameStream]:
        batch = FrameBatcher(chunk_size)
        for pk in self._stream_packets(info, start_us, stop_us):
            dec = self._decode(pk)
            if dec is None:
                break
            fb, f = dec
            try:
                t = _frame_time(fb, f)
                fmt = fb.get(f, 5, "<b", 0)
                w, h = fb.get(f, 6, "<h", 0), fb.get(f, 7, "<h", 0)
                start, n = fb.vector(f, 10, 1)
            except _CorruptError as err:
                self._warn_damaged(pk, err)
                break
            if (start_us is not None and t < start_us) or (stop_us is not None and t >= stop_us):
                continue
            chans = {0: 1, 16: 3, 24: 4}.get(fmt)
            if chans is None or w <= 0 or h <= 0 or n != w * h * chans:
                warn_reader(
                    f"{self.path}: frame packet at offset {pk.offset - 8} has format {fmt}, "
                    f"size {w}x{h} and {n} pixel bytes; skipped"
                )
                continue
            px = np.frombuffer(fb.buf, np.uint8, count=n, offset=start)
            c: ColorOrder = "gray" if chans == 1 else "bgr"
            img = px.reshape(h, w) if chans == 1 else px.reshape(h, w, chans)[..., :3]
            yield from batch.push(img, t, c)
        yield from batch.finish()

    def _read_structs(self, kind: str, dtype: np.dtype[Any]) -> NDArray[Any]:
        info = next((s for s in self.streams if s.kind == kind), None)
        if info is None:
            return np.empty(0, dtype)
        parts = []
        for buf, start, n in self._vectors(info, None, None, dtype.itemsize):
            parts.append(np.frombuffer(buf, dtype, count=n, offset=start).copy())
        return np.concatenate(parts) if parts else np.empty(0, dtype)

    def read_imu(self) -> NDArray[Any]:
        """Return all IMU samples.

        Returns:
            Structured array, shape (n,): fields t (int64 µs), temperature (°C), ax..az (g),
            gx..gz (°/s), mx..mz.
        """
        return self._read_structs("imu", _A4_IMU_DTYPE)

    def read_triggers(self) -> NDArray[Any]:
        """Return all triggers: structured, fields t (int64 µs) and type (int8), shape (n,)."""
        return self._read_structs("triggers", _A4_TRIG_DTYPE)

    def close(self) -> None:
        """Close the file."""
        self._fh.close()


def _a4_filler(buf: bytes, start: int, n: int) -> Any:
    def fill(
        x: NDArray[np.uint16], y: NDArray[np.uint16], t: NDArray[np.int64], p: NDArray[np.uint8]
    ) -> None:
        decode_aedat4_events(buf, start, n, out=(x, y, t, p))

    return fill


def _frame_time(fb: _FB, f: list[int]) -> int:
    # Start of exposure when the (older) schema has it, else the timestamp (dv-processing's
    # Frame.timestamp follows the same rule).
    soe = fb.get(f, 3, "<q", 0)
    return soe if soe else fb.get(f, 0, "<q", 0)


AEDAT4_MAGIC_BYTES = b"#!AER-DAT4.0\r\n"


# ================================================================== AEDAT 4.0 writer
def _pad8(b: bytes) -> bytes:
    return b + b"\x00" * (-len(b) % 8)


def _fb_event_packet(ev: NDArray[Any]) -> bytes:
    """Size-prefixed ``EVTS`` FlatBuffer of a structured event array (AEDAT4_EVENT_DTYPE)."""
    n = len(ev)
    head = struct.pack(
        "<II4sHHH2xiII",
        0,
        16,
        b"EVTS",  # size (patched), root offset, identifier
        6,
        8,
        4,  # vtable: size 6, table size 8, field 0 at +4
        8,  # table at 20: soffset back to the vtable at 12
        4,  # field 0: vector at 24 + 4 = 28
        n,  # vector length at 28, elements at 32 (8-aligned)
    )
    body = _pad8(head + ev.tobytes())
    return struct.pack("<I", len(body) - 4) + body[4:]


def _fb_frame(t_us: int, img: NDArray[np.uint8], fmt: int, exposure_us: int) -> bytes:
    """Size-prefixed ``FRME`` FlatBuffer of one frame (fields 0, 5, 6, 7, 10, 11, 12)."""
    h, w = img.shape[:2]
    vt = struct.pack("<15H", 30, 32, 4, 0, 0, 0, 0, 28, 24, 26, 0, 0, 20, 12, 29)
    head = struct.pack("<II4s", 0, 40, b"FRME") + vt + b"\x00\x00"  # table at 44
    table = struct.pack("<iqqIhhbb2x", 32, t_us, exposure_us, 12, w, h, fmt, 1)
    pix = np.ascontiguousarray(img).tobytes()
    body = _pad8(head + table + struct.pack("<I", len(pix)) + pix)
    return struct.pack("<I", len(body) - 4) + body[4:]


def _fb_data_table(entries: list[_A4Packet]) -> bytes:
    """Size-prefixed ``FTAB`` FlatBuffer (FileDataDefinition tables share one vtable)."""
    n = len(entries)
    head = struct.pack("<II4sHHH2xiI", 0, 16, b"FTAB", 6, 8, 4, 8, 20)  # root table at 20
    evt = struct.pack("<7H2x", 14, 44, 4, 36, 12, 20, 28)  # entry vtable at 28 (+pad to 44)
    vec_pos = 44
    e0 = vec_pos + 4 + 4 * n
    if e0 % 8 != 4:
        e0 += 4
    offs = b"".join(struct.pack("<I", e0 + 48 * k - (vec_pos + 4 + 4 * k)) for k in range(n))
    pad = b"\x00" * (e0 - (vec_pos + 4 + 4 * n))
    tabs = b"".join(
        struct.pack(
            "<iqqqqii4x",
            e0 + 48 * k - 28,
            p.offset,
            p.n or 0,
            p.t0 or 0,
            p.t1 or 0,
            p.stream,
            p.size,
        )
        for k, p in enumerate(entries)
    )
    body = _pad8(head + evt + struct.pack("<I", n) + offs + pad + tabs)
    return struct.pack("<I", len(body) - 4) + body[4:]


def _fb_ioheader(compression: int, table_pos: int, info: str) -> tuple[bytes, int]:
    """Length-prefixed ``IOHE`` FlatBuffer and the byte offset of its dataTablePosition."""
    s = info.encode()
    head = struct.pack("<II4s5H6x", 0, 24, b"IOHE", 10, 20, 12, 4, 16)
    table = struct.pack("<iqiI", 16, table_pos, compression, 4)  # table at 28
    body = _pad8(head + table + struct.pack("<I", len(s)) + s + b"\x00")
    return struct.pack("<I", len(body) - 4) + body[4:], 32


_A4_DESCRIPTIONS = {
    "EVTS": "Array of events (polarity ON/OFF).",
    "FRME": "Standard frame (8-bit image).",
}


class Aedat4Writer(EventWriter):
    """Streaming AEDAT 4.0 writer: events (and optionally frames) of one camera.

    Files open in DV and dv-processing (tests read every written file back with
    dv-processing). Events go into packets of at most ``packet_events``; each frame is one
    packet; a ``FileDataTable`` is written at the end so readers can seek by time. Written to a
    temporary name and renamed on :meth:`close`.

    Args:
        path: output ``.aedat4`` file.
        sensor: event resolution (written as the true ``sizeX``/``sizeY``).
        frame_size: declare a frame stream of this size (None: events only).
        compression: ``"lz4"`` (DV's default), ``"zstd"`` or ``"none"``.
        camera_name: the ``source`` attribute (DV shows it as the camera name).
        packet_events: events per packet.
    """

    def __init__(
        self,
        path: str | Path,
        sensor: SensorGeometry,
        *,
        frame_size: SensorGeometry | None = None,
        compression: Literal["lz4", "zstd", "none"] = "lz4",
        camera_name: str = "nrtool",
        packet_events: int = 20_000,
    ) -> None:
        codes = {"none": 0, "lz4": 1, "zstd": 3}
        if compression not in codes:
            msg = f"AEDAT 4 compression must be one of {sorted(codes)}, got {compression!r}"
            raise WriterError(msg)
        super().__init__(path, sensor)
        self.frame_size = frame_size
        self._comp = codes[compression]
        self._camera = camera_name
        self._packet_events = max(1, int(packet_events))
        self._fh: IO[bytes] | None = None
        self._entries: list[_A4Packet] = []
        self._patch_at = 0
        self._exposure_us = 0

    def _info_xml(self) -> str:
        comp = _A4_COMPRESSION[self._comp]
        streams = [(0, "events", "EVTS", self.sensor)]
        if self.frame_size is not None:
            streams.append((1, "frames", "FRME", self.frame_size))
        nodes = []
        for sid, name, typ, size in streams:
            p = f"/mainloop/Recorder/outInfo/{sid}/"
            nodes.append(
                f'        <node name="{sid}" path="{p}">\n'
                f'            <attr key="compression" type="string">{comp}</attr>\n'
                f'            <attr key="originalModuleName" type="string">nrtool</attr>\n'
                f'            <attr key="originalOutputName" type="string">{name}</attr>\n'
                f'            <attr key="typeDescription" type="string">'
                f"{_A4_DESCRIPTIONS[typ]}</attr>\n"
                f'            <attr key="typeIdentifier" type="string">{typ}</attr>\n'
                f'            <node name="info" path="{p}info/">\n'
                f'                <attr key="sizeX" type="int">{size.width}</attr>\n'
                f'                <attr key="sizeY" type="int">{size.height}</attr>\n'
                f'                <attr key="source" type="string">'
                f"{_xml_escape(self._camera)}</attr>\n"
                f'                <attr key="tsOffset" type="long">0</attr>\n'
                f"            </node>\n"
                f"        </node>\n"
            )
        return (
            '<dv version="2.0">\n'
            '    <node name="outInfo" path="/mainloop/Recorder/outInfo/">\n'
            + "".join(nodes)
            + "    </node>\n</dv>\n"
        )

    def _open_tmp(self, tmp: Path) -> None:
        self._fh = tmp.open("wb")
        hdr, off = _fb_ioheader(self._comp, -1, self._info_xml())
        self._patch_at = 14 + off
        self._fh.write(AEDAT4_MAGIC_BYTES + hdr)

    def _file(self) -> IO[bytes]:
        if self._fh is None:
            msg = "Aedat4Writer is not open (use it as a context manager)"
            raise RuntimeError(msg)
        return self._fh

    def _compress(self, raw: bytes) -> bytes:
        if self._comp == 1:
            import lz4.frame

            out: bytes = lz4.frame.compress(raw)
            return out
        if self._comp == 3:
            import zstandard

            z: bytes = zstandard.ZstdCompressor().compress(raw)
            return z
        return raw

    def _packet(self, sid: int, raw: bytes, n: int, t0: int, t1: int) -> None:
        fh = self._file()
        body = self._compress(raw)
        pos = fh.tell()
        fh.write(struct.pack("<ii", sid, len(body)))
        fh.write(body)
        self._entries.append(_A4Packet(sid, pos + 8, len(body), n, t0, t1))

    def _write_events(self, ev: EventArray) -> None:
        for a in range(0, len(ev), self._packet_events):
            part = ev[a : a + self._packet_events]
            arr = np.zeros(len(part), AEDAT4_EVENT_DTYPE)
            arr["t"], arr["x"], arr["y"], arr["p"] = part.t, part.x, part.y, part.p
            self._packet(0, _fb_event_packet(arr), len(part), int(part.t[0]), int(part.t[-1]))

    def write_frames(self, frames: FrameStream, exposure_us: int = 0) -> None:
        """Append frames (gray or colour; colour is stored BGR as DV expects).

        Args:
            frames: frames of ``frame_size``.
            exposure_us: exposure duration stored with each frame (µs).
        """
        self._exposure_us = int(exposure_us)
        super().write_frames(frames)

    def _write_frames(self, frames: FrameStream) -> None:
        if self.frame_size is None:
            msg = f"{self.path}: the writer was opened without a frame stream (pass frame_size)"
            raise WriterError(msg)
        if frames.geometry != self.frame_size:
            msg = f"{self.path}: frames of {frames.geometry} differ from {self.frame_size}"
            raise WriterError(msg)
        fs = frames if frames.color in ("gray", "bgr") else frames.to_bgr()
        fmt = 0 if fs.color == "gray" else 16
        for img, t in zip(fs.frames, fs.t, strict=True):
            self._packet(1, _fb_frame(int(t), img, fmt, self._exposure_us), 1, int(t), int(t))

    def _finish(self) -> None:
        # the data table lets readers seek by time; its offset is patched into the header
        fh = self._file()
        pos = fh.tell()
        fh.write(self._compress(_fb_data_table(self._entries)))
        fh.seek(self._patch_at)
        fh.write(struct.pack("<q", pos))
        fh.close()
        self._fh = None

    def _discard(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def _xml_escape(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")


# ================================================================== AEDAT 4.0 via dv-processing
class Aedat4DvRecording(Recording):
    """AEDAT 4.0 read through dv-processing (the reference path; ``format="aedat4-dv"``).

    Only the event and frame streams of a mono-camera recording; counts come from a full read.
    It refuses truncated files (dv-processing's own behaviour), which nrtool's
    :class:`Aedat4Recording` reads up to the damage.
    """

    format = "aedat4-dv"

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        self._rec = self._open()
        self._streams: list[StreamInfo] | None = None

    def _open(self) -> Any:
        import dv_processing as dv

        try:
            return dv.io.MonoCameraRecording(str(self.path))
        except RuntimeError as err:
            first = str(err).splitlines()[0] if str(err) else type(err).__name__
            msg = f"{self.path}: dv-processing cannot open it: {first}"
            raise ReaderError(msg) from None

    @property
    def streams(self) -> list[StreamInfo]:
        """Events and frames, when dv-processing reports them."""
        if self._streams is None:
            out = []
            r = self._rec
            if r.isEventStreamAvailable():
                w, h = r.getEventResolution()
                out.append(
                    StreamInfo(
                        "events",
                        "events",
                        sensor=SensorGeometry(int(w), int(h)),
                        msg_type="EVTS",
                        extra={"camera": r.getCameraName()},
                    )
                )
            if r.isFrameStreamAvailable():
                w, h = r.getFrameResolution()
                out.append(
                    StreamInfo(
                        "frames", "frames", sensor=SensorGeometry(int(w), int(h)), msg_type="FRME"
                    )
                )
            self._streams = out
        return self._streams

    def _iter_events(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[EventArray]:
        rec = self._open()
        sensor = info.sensor or SensorGeometry(1, 1)
        ch = EventChunker(sensor, chunk_size, start_us, stop_us, str(self.path))
        if start_us is not None or stop_us is not None:
            lo, hi = rec.getTimeRange()
            batches: Iterable[Any] = [rec.getEventsTimeRange(start_us or lo, stop_us or hi + 1)]
        else:
            batches = iter(rec.getNextEventBatch, None)
        for b in batches:
            if b is None:
                continue
            a = b.numpy()
            yield from ch.push(
                a["x"].astype(np.uint16),
                a["y"].astype(np.uint16),
                np.ascontiguousarray(a["timestamp"]),
                a["polarity"].astype(np.uint8),
            )
        yield from ch.finish()

    def _iter_frames(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[FrameStream]:
        rec = self._open()
        batch = FrameBatcher(chunk_size)
        for fr in iter(rec.getNextFrame, None):
            t = int(fr.timestamp)
            if (start_us is not None and t < start_us) or (stop_us is not None and t >= stop_us):
                continue
            img = np.asarray(fr.image)
            c: ColorOrder = "gray" if img.ndim == 2 else "bgr"
            img = img if img.ndim == 2 else img[..., :3]
            yield from batch.push(img, t, c)
        yield from batch.finish()
