"""AEDAT 1.0 / 2.0 (jAER) reader, ``formats.md`` §1–2.

Big-endian ``int32 address, int32 timestamp`` records (1.0: ``int16`` address), read in bounded
blocks and decoded with numpy (no per-event Python loop). DVS128 and DAVIS address layouts; the
DAVIS double flip ``x = W-1-x_raw``, ``y = H-1-y_raw`` (and the same for the DVS128, whose origin
is also lower-left). The DVS128 (and Tmpdiff128) polarity bit is inverted as jAER extracts it:
raw 0 = ON, raw 1 = OFF; the DAVIS bit 11 is not (1 = ON). APS samples are assembled into frames
(reset minus signal read, 10 → 8 bit), stamped with the last reset read (global shutter); IMU
words into 7-word samples (a trailing partial sample is dropped). Timestamps are read as uint32
and unwrapped (+2³² per wrap); a jAER timestamp reset (large backward jump to near 0) is a
segment boundary: the next segment is shifted to continue from the last timestamp, with a
warning.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.frames import FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError
from nrtool.io._chunks import EventChunker, EventPiece, FrameBatcher, warn_reader
from nrtool.io.aedat.header import AedatHeader, chip_geometry, open_for_reading, parse_text_header
from nrtool.io.base import Recording, StreamInfo
from nrtool.io.sniff import sniff_aedat2

__all__ = ["Aedat2Recording"]

Ints = NDArray[np.int64]
#: One assembled APS frame: 8-bit image (H, W) and its time (µs, last reset read).
ApsFrame = tuple[NDArray[np.uint8], int]

_BLOCK_RECORDS = 1 << 21  # AEDAT 2 records per read block (16 MB), bounds memory
_RESET_MIN_JUMP_US = 100_000  # a backward step larger than this, to below half, is a reset


class _Unwrapper:
    """Stateful uint32 → int64 µs unwrapping across read blocks (``formats.md`` §2)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.offset = 0
        self.prev_raw: int | None = None
        self.n_resets = 0

    def __call__(self, raw: Ints, byte_offsets: Ints) -> Ints:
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

    def _finish(self) -> ApsFrame | None:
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

    def push(self, x: Ints, y: Ints, rc: Ints, adc: Ints, t: Ints) -> list[ApsFrame]:
        """Add samples (in file order); return the frames completed by them.

        Args:
            x: column of each sample (top-left origin; < 0: outside the frame), shape (n,).
            y: row of each sample, shape (n,).
            rc: read type (0 reset read, 1 signal read), shape (n,).
            adc: 10-bit ADC value, shape (n,).
            t: time, int64 µs, shape (n,).
        """
        out: list[ApsFrame] = []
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

    def flush(self) -> list[ApsFrame]:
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
    sniff = staticmethod(sniff_aedat2)

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        with open_for_reading(self.path) as (fh, self._size):
            rec = 6 if not fh.read(12).startswith(b"#!AER-DAT2") else 8
            self.header: AedatHeader = parse_text_header(fh, self.path, self._size, rec)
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
        geo = chip_geometry(self.header.chip)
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
    def _blocks(self) -> Iterator[tuple[Ints, Ints, Ints]]:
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

    def _classify(self, a: Ints) -> dict[str, NDArray[np.bool_]]:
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

    def _xyp(self, a: Ints) -> tuple[Ints, ...]:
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
        yield from ch.feed(self._dvs_pieces())

    def _dvs_pieces(self) -> Iterator[EventPiece]:
        """The DVS events of each block: (x, y, t µs, p uint8), negative addresses dropped."""
        for a, t, _ in self._blocks():
            d = self._classify(a)["dvs"]
            x, y, p = self._xyp(a[d])
            ok = (x >= 0) & (y >= 0)
            yield x[ok], y[ok], t[d][ok], p[ok].astype(np.uint8)

    def _iter_frames(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[FrameStream]:
        aps = _ApsAssembler(self.sensor, build=True)
        batch = FrameBatcher(chunk_size)

        def take(frs: list[ApsFrame]) -> Iterator[FrameStream]:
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

    def read_imu(self) -> tuple[Ints, NDArray[np.int16]]:
        """Return the complete IMU samples as raw values.

        Returns:
            ``(t, values)``: t int64 µs, shape (n,), the timestamp of each sample's first word;
            values int16, shape (n, 7), columns ax, ay, az, temperature, gx, gy, gz (raw ADC
            counts; jAER's default scale is 8192 LSB/g and 65.5 LSB/(°/s)).
        """
        ts: list[Ints] = []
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


def _imu_starts(types: Ints) -> Ints:
    """Indices of complete 7-word IMU samples (types 0..6 in a row), non-overlapping."""
    n = len(types)
    if n < 7:
        return np.empty(0, np.int64)
    ok = types[: n - 6] == 0
    for k in range(1, 7):
        ok &= types[k : n - 6 + k] == k
    return np.flatnonzero(ok).astype(np.int64)


def _complete_imu(types: Ints) -> tuple[int, Ints]:
    starts = _imu_starts(types)
    if len(starts):
        return len(starts), types[int(starts[-1]) + 7 :]
    return 0, types[max(0, len(types) - 6) :]
