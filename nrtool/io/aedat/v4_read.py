"""AEDAT 4.0 reader (iniVation DV, dv-processing): events, frames, IMU and triggers (§4).

A pure-Python container reader (FlatBuffers decoded by hand, LZ4/ZSTD bodies, the 16-byte event
struct decoded in one compiled pass straight into the chunk buffer). With the ``FileDataTable``
a time window only decompresses the packets it overlaps; without one (an interrupted
recording) the packet headers are scanned (:class:`~nrtool.io.aedat.v4_container.Aedat4File`).
Decompression is capped: a packet may inflate to at most ``A4_MAX_PACKET_BYTES`` (256 MiB), or
to its FileDataTable element count times the element size plus 64 kB; a packet past its cap is
reported like any damaged packet (a warning, the stream read up to there), and an allocation
failure becomes a ``ReaderError`` naming the file.

Frames are stamped with their start of exposure: ``timestampStartOfExposure`` when the file has
it (this equals dv-processing's ``Frame.timestamp``), else the ``timestamp`` field.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.frames import ColorOrder, FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.io._chunks import EventChunker, FrameBatcher, warn_reader
from nrtool.io.aedat.compression import A4_COMPRESSION
from nrtool.io.aedat.flatbuffers import (
    A4_ELEMENT_SIZE,
    A4_IMU_DTYPE,
    A4_TRIG_DTYPE,
    AEDAT4_EVENT_DTYPE,
    A4Packet,
    CorruptError,
    frame_time,
)
from nrtool.io.aedat.header import A4_STREAM_KINDS, A4StreamDef
from nrtool.io.aedat.v4_container import Aedat4File
from nrtool.io.base import Recording, StreamInfo
from nrtool.io.codecs import decode_aedat4_events
from nrtool.io.sniff import sniff_aedat4

__all__ = ["Aedat4Recording"]

#: ``fill(x, y, t, p)`` of :meth:`EventChunker.push_into`.
_Filler = Callable[
    [NDArray[np.uint16], NDArray[np.uint16], NDArray[np.int64], NDArray[np.uint8]], None
]


class Aedat4Recording(Recording):
    """An AEDAT 4.0 file (iniVation DV, dv-processing): events, frames, IMU and triggers (§4).

    Attributes:
        file: the open container (header, stream definitions, packet index).
        compression: the IOHeader compression code.
        data_table_position: byte offset of the FileDataTable (-1: none).
        info_xml: the IOHeader's infoNode.
    """

    format = "aedat4"
    sniff = staticmethod(sniff_aedat4)

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        self.file = Aedat4File(self.path)
        self.compression = self.file.compression
        self.data_table_position = self.file.data_table_position
        self.info_xml = self.file.info_xml
        self._defs = self.file.defs
        self._streams: list[StreamInfo] | None = None

    # ------------------------------------------------------------------ metadata
    @property
    def streams(self) -> list[StreamInfo]:
        """The declared streams (a declared stream may have no packets)."""
        if self._streams is not None:
            return self._streams
        pks = self.file.packets()
        out: list[StreamInfo] = []
        for sid, d in sorted(self._defs.items()):
            mine = [p for p in pks if p.stream == sid]
            count = sum(self.file.count(p) for p in mine)
            t0 = t1 = None
            if d.type != "FRME" and mine and all(p.t0 is not None for p in mine) and count:
                nz = [p for p in mine if (p.n or 0) > 0] or mine
                t0, t1 = nz[0].t0, nz[-1].t1
            elif mine and d.type in ("EVTS", "FRME", "IMUS", "TRIG"):
                t0, t1 = self._first_last_t(mine, d.type)
            kind = A4_STREAM_KINDS.get(d.type, "other")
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
                        "compression": A4_COMPRESSION[self.compression],
                    },
                )
            )
        self._streams = out
        return out

    def _first_last_t(self, pks: list[A4Packet], typ: str) -> tuple[int | None, int | None]:
        ts: list[int] = []
        for pk in (pks[0], pks[-1]):
            dec = self.file.decode(pk)
            if dec is None:
                continue
            fb, f = dec
            try:
                if typ == "FRME":
                    ts.append(frame_time(fb, f))
                    continue
                start, n = fb.vector(f, 0, A4_ELEMENT_SIZE[typ])
            except CorruptError as err:
                self.file.warn_damaged(pk, err)
                continue
            if n:
                ts += [
                    fb.scalar("<q", start),
                    fb.scalar("<q", start + (n - 1) * A4_ELEMENT_SIZE[typ]),
                ]
        return (min(ts), max(ts)) if ts else (None, None)

    @property
    def metadata(self) -> dict[str, Any]:
        """Header fields: compression, data table position, the raw infoNode XML."""
        return {
            "compression": A4_COMPRESSION[self.compression],
            "data_table_position": self.data_table_position,
            "info_xml": self.info_xml,
            "camera": next((d.source for d in self._defs.values() if d.source), None),
        }

    def _stream_packets(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None
    ) -> Iterator[A4Packet]:
        sid = int(info.extra["stream_id"])
        for pk in self.file.packets():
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
        for pk, fb, f in self.file.decoded(self._stream_packets(info, start_us, stop_us)):
            try:
                start, n = fb.vector(f, 0, item_size)
            except CorruptError as err:
                self.file.warn_damaged(pk, err)
                return
            yield fb.buf, start, n

    def _iter_events(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[EventArray]:
        sensor = info.sensor or self._infer_sensor(info)
        ch = EventChunker(sensor, chunk_size, start_us, stop_us, str(self.path))
        for buf, start, n in self._vectors(info, start_us, stop_us, AEDAT4_EVENT_DTYPE.itemsize):
            if not n:
                continue
            yield from ch.push_into(n, _a4_filler(buf, start, n))
            if ch.past_stop:
                break
        yield from ch.finish()

    def _infer_sensor(self, info: StreamInfo) -> SensorGeometry:
        d = self._defs[int(info.extra["stream_id"])]
        mine = [p for p in self.file.packets() if p.stream == d.id]
        return self._infer_size(d, mine) or SensorGeometry(1, 1)

    def _infer_size(self, d: A4StreamDef, pks: list[A4Packet]) -> SensorGeometry | None:
        """Sensor of a stream without a usable sizeX/sizeY: events' extent or the first frame.

        Returns None when no packet decodes. Warns once, naming the size chosen.
        """
        if d.type == "FRME":
            for _, fb, f in self.file.decoded(pks):
                try:
                    w, h = fb.get(f, 6, "<h", 0), fb.get(f, 7, "<h", 0)
                except CorruptError:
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
        for _, fb, f in self.file.decoded(pks):
            try:
                start, n = fb.vector(f, 0, AEDAT4_EVENT_DTYPE.itemsize)
            except CorruptError:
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
        for pk, fb, f in self.file.decoded(self._stream_packets(info, start_us, stop_us)):
            try:
                t = frame_time(fb, f)
                fmt = fb.get(f, 5, "<b", 0)
                w, h = fb.get(f, 6, "<h", 0), fb.get(f, 7, "<h", 0)
                start, n = fb.vector(f, 10, 1)
            except CorruptError as err:
                self.file.warn_damaged(pk, err)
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
        return self._read_structs("imu", A4_IMU_DTYPE)

    def read_triggers(self) -> NDArray[Any]:
        """Return all triggers: structured, fields t (int64 µs) and type (int8), shape (n,)."""
        return self._read_structs("triggers", A4_TRIG_DTYPE)

    def close(self) -> None:
        """Close the file."""
        self.file.close()


def _a4_filler(buf: bytes, start: int, n: int) -> _Filler:
    def fill(
        x: NDArray[np.uint16], y: NDArray[np.uint16], t: NDArray[np.int64], p: NDArray[np.uint8]
    ) -> None:
        decode_aedat4_events(buf, start, n, out=(x, y, t, p))

    return fill
