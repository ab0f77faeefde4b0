"""Plain MCAP files (and rosbag2's MCAP storage) through the ``mcap`` library.

``formats.md`` §8. The summary section (schemas, channels, statistics, chunk indexes) gives
topics and counts without a scan, and time windows seek through the chunk indexes; a file
without summary or index (an interrupted recording) is read linearly, and a damaged or cut file
is read up to the damage with a warning naming the offset. Messages of ``ros1`` and ``cdr``
encodings go to the decoders of :mod:`nrtool.io.ros.events` and :mod:`nrtool.io.ros.images`;
schemas are registered from the file (``ros1msg``, ``ros2msg`` and — after light clean-up —
``ros2idl``), built-in definitions fill in what a file lacks. The writer is
:class:`nrtool.io.ros.mcap_writer.McapEventWriter`.

mcap is imported on first use, not with this module.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from nrtool.errors import ReaderError
from nrtool.io._chunks import warn_reader
from nrtool.io.ros.bagmeta import mark_piece
from nrtool.io.ros.msgtypes import Serialization, normalize_msgtype
from nrtool.io.ros.recording import MessageRecording, RawMessage
from nrtool.io.ros.topics import TopicInfo, first_line
from nrtool.io.ros.typestore import (
    add_builtin_types,
    layout_matches,
    new_typestore,
    register_schema,
)
from nrtool.io.sniff import MCAP_MAGIC, sniff_mcap, with_sniff

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ["McapRecording"]


#: Largest plausible compression of Message records inside MCAP chunks (zstd on constant
#: payloads reaches a few hundred to one); summary counts beyond it are not trusted.
_MAX_RECORD_RATIO = 4096


@with_sniff(sniff_mcap)
class McapRecording(MessageRecording):
    """A plain MCAP file, or the ``.mcap`` files of a rosbag2 MCAP-storage bag directory.

    Args:
        path: the file (or the bag directory when ``files`` is given).
        files: the MCAP files to read in order (bag splits).
    """

    format = "mcap"

    def __init__(self, path: str | Path, files: list[Path] | None = None) -> None:
        super().__init__(path)
        self.files = [Path(f) for f in files] if files else [self.path]
        if files:
            self.format = "rosbag2-mcap"
        for f in self.files:
            with f.open("rb") as fh:
                if fh.read(8) != MCAP_MAGIC:
                    msg = f"{f}: not an MCAP file (expected the MCAP magic at offset 0)"
                    raise ReaderError(msg)
        self._summaries: list[Any] = [self._summary(f) for f in self.files]
        if not files:
            mark_piece(self, self.path)  # one file of a split ROS 2 bag says so
        self._topic_list: list[TopicInfo] | None = None
        self._ts: Typestore | None = None
        self._channels: dict[str, list[tuple[int, int]]] = {}  # topic → (file index, channel id)
        self._profile = ""
        #: (file index, channel id) → first, last log time ns, for files read linearly
        self._scan_ranges: dict[tuple[int, int], tuple[int, int]] = {}

    def _summary(self, f: Path) -> Any:
        from mcap.reader import make_reader

        try:
            with f.open("rb") as fh:
                return make_reader(fh).get_summary()
        except Exception:
            return None

    # ------------------------------------------------------------------ scanning
    def _scan(self, k: int) -> Iterator[Any]:
        """Yield the records of file ``k`` linearly (chunks decompressed), stopping at damage."""
        from mcap.stream_reader import StreamReader

        f = self.files[k]
        with f.open("rb") as fh:
            try:
                yield from StreamReader(
                    fh, skip_magic=False, emit_chunks=False, validate_crcs=True
                ).records
            except Exception as err:  # mcap, zstd and lz4 raise their own types for damage
                warn_reader(
                    f"{f}: damaged or truncated near offset {fh.tell()} ({first_line(err)}); "
                    "read up to there"
                )

    def _plausible_counts(self, k: int, stats: Any) -> bool:
        """Whether the summary's message counts can be true of file ``k`` (warned if not).

        A Message record takes at least 31 bytes (opcode, length, channel, sequence and two
        times); chunks compress them, but not beyond :data:`_MAX_RECORD_RATIO` to one. A count
        above that bound (a crafted or damaged summary: 10¹² messages in a 10 kB file) is not
        reported; the messages are counted by a scan.
        """
        try:
            claimed = sum(int(v) for v in stats.channel_message_counts.values())
            claimed = max(claimed, int(stats.message_count))
            size = self.files[k].stat().st_size
        except (OSError, TypeError, ValueError):
            return False
        if claimed < 0 or claimed * 31 > size * _MAX_RECORD_RATIO:
            warn_reader(
                f"{self.files[k]}: the summary claims {claimed} messages, more than "
                f"{size:,} bytes can hold; counting them by a scan"
            )
            return False
        return True

    def _meta(
        self,
    ) -> tuple[dict[tuple[int, int], Any], dict[tuple[int, int], Any], dict[tuple[int, int], int]]:
        """Schemas, channels and per-channel message counts of all files."""
        schemas: dict[tuple[int, int], Any] = {}
        channels: dict[tuple[int, int], Any] = {}
        counts: dict[tuple[int, int], int] = {}
        from mcap.records import Channel, Header, Message, Schema

        for k, s in enumerate(self._summaries):
            stats = getattr(s, "statistics", None) if s is not None else None
            if stats is not None and not self._plausible_counts(k, stats):
                stats = None  # counted by the scan below instead
            if s is not None and stats is not None and s.channels:
                schemas.update({(k, i): v for i, v in s.schemas.items()})
                channels.update({(k, i): v for i, v in s.channels.items()})
                for cid in s.channels:
                    counts[(k, cid)] = int(stats.channel_message_counts.get(cid, 0))
                continue
            for rec in self._scan(k):
                if isinstance(rec, Schema):
                    schemas[(k, rec.id)] = rec
                elif isinstance(rec, Channel):
                    channels[(k, rec.id)] = rec
                    counts.setdefault((k, rec.id), 0)
                elif isinstance(rec, Message):
                    key = (k, rec.channel_id)
                    counts[key] = counts.get(key, 0) + 1
                    t = int(rec.log_time)
                    lo, hi = self._scan_ranges.get(key, (t, t))
                    self._scan_ranges[key] = (min(lo, t), max(hi, t))
                elif isinstance(rec, Header):
                    self._profile = rec.profile
        return schemas, channels, counts

    def _topics(self) -> list[TopicInfo]:
        if self._topic_list is not None:
            return self._topic_list
        schemas, channels, counts = self._meta()
        ts = new_typestore(builtins=False)
        registered: dict[str, bool] = {}
        for sch in schemas.values():
            name = normalize_msgtype(sch.name)
            if name not in registered and sch.data:
                registered[name] = register_schema(
                    ts, sch.name, sch.encoding, sch.data.decode("utf-8", "replace")
                )
        add_builtin_types(ts)
        self._ts = ts
        by: dict[str, TopicInfo] = {}
        for key, ch in sorted(channels.items()):
            sch = schemas.get((key[0], ch.schema_id))
            typ = normalize_msgtype(sch.name) if sch is not None else "unknown"
            enc = ch.message_encoding
            ser: Serialization = "ros1" if enc == "ros1" else "cdr"
            self._channels.setdefault(ch.topic, []).append(key)
            if ch.topic in by:
                info = by[ch.topic]
                info.count = (info.count or 0) + counts.get(key, 0)
                continue
            note = ""
            if sch is not None and sch.data and not registered.get(typ, False):
                note = f"stored {sch.encoding} schema could not be parsed; built-in definition used"
            by[ch.topic] = TopicInfo(
                ch.topic,
                typ if enc in ("ros1", "cdr") else f"{typ} ({enc})",
                counts.get(key, 0),
                ser,
                layout_matches(ts, typ),
                note,
                extra={
                    "message_encoding": enc,
                    "schema_encoding": sch.encoding if sch is not None else None,
                },
            )
        self._topic_list = list(by.values())
        return self._topic_list

    def _typestore(self) -> Typestore | None:
        self._topics()
        return self._ts

    def _raw_messages(
        self, topic: str, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[RawMessage]:
        from mcap.reader import make_reader
        from mcap.records import Message

        self._topics()
        keys = self._channels.get(topic, [])
        for k, f in enumerate(self.files):
            ids = {cid for kk, cid in keys if kk == k}
            if not ids:
                continue
            s = self._summaries[k]
            if s is not None and s.chunk_indexes:
                with f.open("rb") as fh:
                    try:
                        reader = make_reader(fh, validate_crcs=True)
                        for _sch, ch, m in reader.iter_messages(
                            topics=[topic],
                            starting_at=start_ns,
                            ending_before=stop_ns,
                            log_time_order=True,
                        ):
                            if ch.id in ids:
                                yield m.data, int(m.log_time)
                    except Exception as err:  # mcap/zstd/lz4 errors: damaged chunk
                        warn_reader(
                            f"{f}: damaged chunk near offset {fh.tell()} ({first_line(err)}); "
                            "read up to there"
                        )
                continue
            for rec in self._scan(k):
                if isinstance(rec, Message) and rec.channel_id in ids:
                    t = int(rec.log_time)
                    if (start_ns is None or t >= start_ns) and (stop_ns is None or t < stop_ns):
                        yield rec.data, t

    def _log_range(self, topic: str) -> tuple[int, int] | None:
        """Log-time range [ns] of a topic from the message indexes, without decompressing.

        Each chunk index names the offset of the chunk's MessageIndex record per channel (log
        time, offset pairs stored outside the compressed chunk); only the chunks that can hold
        the topic's first or last message are looked at. Files read linearly (no summary) use
        the ranges gathered by that scan; a summary without chunk indexes gives None.
        """
        self._topics()
        lo: int | None = None
        hi: int | None = None
        for k, cid in self._channels.get(topic, []):
            r = self._scan_ranges.get((k, cid))
            if r is None:
                r = self._index_range(k, cid)
            if r is not None:
                lo = r[0] if lo is None else min(lo, r[0])
                hi = r[1] if hi is None else max(hi, r[1])
        return None if lo is None or hi is None else (lo, hi)

    def _index_range(self, k: int, cid: int) -> tuple[int, int] | None:
        s = self._summaries[k]
        if s is None or not s.chunk_indexes:
            return None
        cands = [c for c in s.chunk_indexes if cid in c.message_index_offsets]
        if not cands:
            return None
        f = self.files[k]
        size = f.stat().st_size
        lo: int | None = None
        hi: int | None = None
        with f.open("rb") as fh:
            # chunks by start time for the first message, by end time for the last; stop as
            # soon as no later chunk can beat the best time found
            for c in sorted(cands, key=lambda c: c.message_start_time):
                if lo is not None and c.message_start_time >= lo:
                    break
                t = self._index_times(fh, c.message_index_offsets[cid], size)
                if t is not None:
                    lo = int(t.min()) if lo is None else min(lo, int(t.min()))
            for c in sorted(cands, key=lambda c: -c.message_end_time):
                if hi is not None and c.message_end_time <= hi:
                    break
                t = self._index_times(fh, c.message_index_offsets[cid], size)
                if t is not None:
                    hi = int(t.max()) if hi is None else max(hi, int(t.max()))
        return None if lo is None or hi is None else (lo, hi)

    @staticmethod
    def _index_times(fh: IO[bytes], offset: int, size: int) -> NDArray[np.uint64] | None:
        """Log times of one MessageIndex record (opcode 0x07), None when it is not one."""
        if not 0 <= offset < size - 15:
            return None
        fh.seek(offset)
        head = fh.read(9 + 6)
        if len(head) < 15 or head[0] != 0x07:
            return None
        (rl,) = struct.unpack_from("<I", head, 11)
        if rl % 16 or offset + 15 + rl > size:  # a damaged index: say nothing, the read will
            return None
        body = fh.read(rl)
        t = np.frombuffer(body, "<u8").reshape(-1, 2)[:, 0]
        return t if len(t) else None

    @property
    def metadata(self) -> dict[str, Any]:
        """Profile, library and statistics from the summary (when present)."""
        out: dict[str, Any] = {"files": [str(f) for f in self.files]}
        s = self._summaries[0]
        if s is not None and s.statistics is not None:
            st = s.statistics
            out.update(
                message_count=int(st.message_count),
                start_ns=int(st.message_start_time),
                end_ns=int(st.message_end_time),
                chunk_count=int(st.chunk_count),
            )
        out["has_summary"] = [x is not None for x in self._summaries]
        if self.piece_note:
            out["piece"] = self.piece_note
        return out
