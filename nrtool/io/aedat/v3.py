"""AEDAT 3.1 (cAER) reader, ``formats.md`` §3.

Little-endian event packets (28-byte header, then ``eventCapacity`` events of ``eventSize``
bytes): polarity, frame, IMU6/9 and special events, each decoded with numpy over the whole
packet. 64-bit time ``(eventTSOverflow << 31) | ts``; invalid events (valid bit 0) skipped.
Frames are stamped with ``ts_startexposure``. A corrupt or truncated packet header ends the
read there, with a warning naming the offset.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.frames import ColorOrder, FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError
from nrtool.io._chunks import EventChunker, EventPiece, FrameBatcher, warn_reader
from nrtool.io.aedat.header import AedatHeader, chip_geometry, open_for_reading, parse_text_header
from nrtool.io.base import Recording, StreamInfo, StreamKind
from nrtool.io.sniff import sniff_aedat3

__all__ = ["Aedat3Recording"]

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
    sniff = staticmethod(sniff_aedat3)

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        with open_for_reading(self.path) as (fh, self._size):
            self.header: AedatHeader = parse_text_header(fh, self.path, self._size)
            self._packets = self._scan_packets(fh)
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
        geo = chip_geometry(self.header.sources.get(source))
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
        yield from ch.feed(self._polarity_pieces(src))

    def _polarity_pieces(self, src: int) -> Iterator[EventPiece]:
        """The polarity events of source ``src``, packet by packet: (x, y, t µs, p uint8)."""
        with self.path.open("rb") as fh:
            for pk in self._packets:
                if pk.type != _A3_POLARITY or pk.source != src or pk.number == 0:
                    continue
                x, y, p, t = self._polarity(self._body(fh, pk), pk)
                yield x, y, t, p.astype(np.uint8)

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
