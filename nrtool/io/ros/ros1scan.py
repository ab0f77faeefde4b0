"""ROS1 bags read record by record, for bags rosbags refuses (no index, cut short, damaged).

``formats.md`` §5. A ROS1 bag is the magic line and a sequence of records (uint32 header
length, header fields ``name=value``, uint32 data length, data); chunks (op 0x05) hold message
(0x02) and connection (0x07) records, bz2- or lz4-compressed or not. :func:`ros1_records_fit`
checks the top-level lengths before rosbags is trusted with a file; :class:`Ros1ScanRecording`
reads every complete message up to the damage.
"""

from __future__ import annotations

import bz2
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import IO, TYPE_CHECKING

from nrtool.errors import ReaderError
from nrtool.io._chunks import warn_reader
from nrtool.io.ros.msgtypes import KNOWN_MD5, normalize_msgtype
from nrtool.io.ros.recording import MessageRecording, RawMessage
from nrtool.io.ros.topics import TopicInfo
from nrtool.io.ros.typestore import (
    add_builtin_types,
    layout_matches,
    new_typestore,
    register_schema,
)
from nrtool.io.sniff import ROSBAG1_MAGIC

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ["Ros1ScanRecording", "ros1_records_fit"]


def ros1_records_fit(path: Path) -> bool:
    """Whether every top-level record of the ROS1 bag ``path`` lies inside the file.

    A record is a uint32 header length, the header, a uint32 data length and the data; this
    walks the lengths only (a seek per record, no payload read), so it costs a few ms even for
    large bags.
    """
    size = path.stat().st_size
    with path.open("rb") as fh:
        pos = len(ROSBAG1_MAGIC)
        while pos < size:
            fh.seek(pos)
            raw = fh.read(4)
            if len(raw) < 4:
                return False
            (hl,) = struct.unpack("<I", raw)
            pos += 4 + hl
            if pos + 4 > size:
                return False
            fh.seek(pos)
            (dl,) = struct.unpack("<I", fh.read(4))
            pos += 4 + dl
            if pos > size:
                return False
    return True


def _fields(buf: bytes, where: int) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    pos = 0
    while pos + 4 <= len(buf):
        (n,) = struct.unpack_from("<I", buf, pos)
        pos += 4
        if n > len(buf) - pos:
            msg = f"record header field at offset {where + pos} runs past its header"
            raise ValueError(msg)
        item = buf[pos : pos + n]
        pos += n
        k, sep, v = item.partition(b"=")
        if not sep:
            msg = f"record header field at offset {where + pos - n} has no '='"
            raise ValueError(msg)
        out[k.decode("ascii", "replace")] = v
    return out


class Ros1ScanRecording(MessageRecording):
    """A ROS1 bag read record by record, for bags rosbags refuses (no index, cut short).

    Every complete message up to the damage is read; a warning names the offset where the
    damage starts.
    """

    format = "rosbag1"

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        self._size = self.path.stat().st_size
        self._conn: dict[int, tuple[str, str, str, str]] = {}  # id → topic, type, md5, msgdef
        self._counts: dict[str, int] = {}
        self._ranges: dict[str, tuple[int, int]] = {}  # topic → first, last log time ns
        self._damage: str | None = None
        self._ts: Typestore | None = None
        damage = self._collect()
        if damage is not None:
            warn_reader(damage)
        self._topic_list: list[TopicInfo] | None = None

    def _collect(self) -> str | None:
        """Scan every record once (connections, counts); return where the damage starts."""
        for _ in self._records(collect=True):
            pass
        return self._damage

    @property
    def connection_count(self) -> int:
        """Connections found by the scan."""
        return len(self._conn)

    def _records(self, collect: bool = False) -> Iterator[tuple[int, int, bytes]]:
        """Yield (connection id, time ns, data) of every complete message, in file order."""
        with self.path.open("rb") as fh:
            if fh.read(13) != ROSBAG1_MAGIC:
                msg = f"{self.path}: not a ROS1 bag (expected {ROSBAG1_MAGIC!r} at offset 0)"
                raise ReaderError(msg)
            pos = 13
            while pos < self._size:
                rec = self._read_record(fh, pos, self._size)
                if rec is None:
                    break
                hdr, data, nxt = rec
                op = hdr.get("op", b"\x00")[:1]
                if op == b"\x05":
                    yield from self._chunk(hdr, data, pos, collect)
                elif op == b"\x07":
                    self._add_conn(hdr, data, collect)
                elif op == b"\x02":
                    yield from self._message(hdr, data, collect)
                pos = nxt

    def _read_record(
        self, fh: IO[bytes], pos: int, end: int
    ) -> tuple[dict[str, bytes], bytes, int] | None:
        fh.seek(pos)
        raw = fh.read(4)
        if len(raw) < 4:
            self._damage = f"{self.path}: truncated at offset {pos}: record header length missing"
            return None
        (hl,) = struct.unpack("<I", raw)
        if pos + 8 + hl > end:
            self._damage = (
                f"{self.path}: truncated at offset {pos}: a record header of {hl} bytes is cut; "
                "read up to there"
            )
            return None
        hb = fh.read(hl)
        try:
            hdr = _fields(hb, pos + 4)
        except ValueError as err:
            self._damage = f"{self.path}: corrupt record at offset {pos}: {err}; read up to there"
            return None
        (dl,) = struct.unpack("<I", fh.read(4))
        if pos + 8 + hl + dl > end:
            op = hdr.get("op", b"?")[:1].hex()
            self._damage = (
                f"{self.path}: truncated at offset {pos}: record (op 0x{op}) needs "
                f"{8 + hl + dl} bytes, {end - pos} present; read up to there"
            )
            if op == "05" and hdr.get("compression", b"none") == b"none":
                # An uncompressed chunk cut short: its complete records are still readable.
                return hdr, fh.read(end - pos - 8 - hl), end
            return None
        return hdr, fh.read(dl), pos + 8 + hl + dl

    def _chunk(
        self, hdr: dict[str, bytes], data: bytes, pos: int, collect: bool
    ) -> Iterator[tuple[int, int, bytes]]:
        comp = hdr.get("compression", b"none").decode()
        try:
            if comp == "bz2":
                data = bz2.decompress(data)
            elif comp == "lz4":
                import lz4.frame  # type: ignore[import-untyped]

                data = lz4.frame.decompress(data)
            elif comp != "none":
                msg = f"unknown chunk compression {comp!r}"
                raise ValueError(msg)  # noqa: TRY301 - reported like a corrupt chunk
        except (OSError, ValueError, RuntimeError) as err:
            self._damage = (
                f"{self.path}: corrupt {comp} chunk at offset {pos} ({err}); read up to there"
            )
            return
        p = 0
        while p + 8 <= len(data):
            (hl,) = struct.unpack_from("<I", data, p)
            if p + 8 + hl > len(data):
                break
            try:
                h = _fields(data[p + 4 : p + 4 + hl], pos)
            except ValueError:
                break
            (dl,) = struct.unpack_from("<I", data, p + 4 + hl)
            if p + 8 + hl + dl > len(data):
                break
            body = data[p + 8 + hl : p + 8 + hl + dl]
            op = h.get("op", b"\x00")[:1]
            if op == b"\x07":
                self._add_conn(h, body, collect)
            elif op == b"\x02":
                yield from self._message(h, body, collect)
            p += 8 + hl + dl

    def _add_conn(self, hdr: dict[str, bytes], data: bytes, collect: bool) -> None:
        if not collect or "conn" not in hdr:
            return
        cid = struct.unpack("<I", hdr["conn"][:4])[0]
        try:
            f = _fields(data, 0)
        except ValueError:
            f = {}
        topic = (f.get("topic") or hdr.get("topic", b"")).decode("utf-8", "replace")
        self._conn[cid] = (
            topic,
            normalize_msgtype(f.get("type", b"").decode()),
            f.get("md5sum", b"").decode(),
            f.get("message_definition", b"").decode("utf-8", "replace"),
        )

    def _message(
        self, hdr: dict[str, bytes], data: bytes, collect: bool
    ) -> Iterator[tuple[int, int, bytes]]:
        if "conn" not in hdr or "time" not in hdr:
            return
        cid = struct.unpack("<I", hdr["conn"][:4])[0]
        sec, nsec = struct.unpack("<II", hdr["time"][:8])
        t = sec * 1_000_000_000 + nsec
        if collect and cid in self._conn:
            topic = self._conn[cid][0]
            self._counts[topic] = self._counts.get(topic, 0) + 1
            lo, hi = self._ranges.get(topic, (t, t))
            self._ranges[topic] = (min(lo, t), max(hi, t))
        yield cid, t, data

    def _log_range(self, topic: str) -> tuple[int, int] | None:
        """Receive-time range [ns] of a topic, gathered by the opening scan."""
        return self._ranges.get(topic)

    def _typestore(self) -> Typestore:
        if self._ts is None:
            ts = new_typestore(builtins=False)
            for _topic, typ, _md5, mdef in self._conn.values():
                if mdef:
                    register_schema(ts, typ, "ros1msg", mdef)
            add_builtin_types(ts)
            self._ts = ts
        return self._ts

    def _topics(self) -> list[TopicInfo]:
        if self._topic_list is None:
            ts = self._typestore()
            seen: dict[str, TopicInfo] = {}
            for _cid, (topic, typ, md5, _mdef) in sorted(self._conn.items()):
                if topic in seen:
                    continue
                fast = layout_matches(ts, typ) and (
                    typ not in KNOWN_MD5 or not md5 or md5 == KNOWN_MD5[typ]
                )
                seen[topic] = TopicInfo(topic, typ, self._counts.get(topic, 0), "ros1", fast)
            self._topic_list = list(seen.values())
        return self._topic_list

    def _raw_messages(
        self, topic: str, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[RawMessage]:
        ids = {cid for cid, c in self._conn.items() if c[0] == topic}
        for cid, t, d in self._records():
            if (
                cid in ids
                and (start_ns is None or t >= start_ns)
                and (stop_ns is None or t < stop_ns)
            ):
                yield d, t
