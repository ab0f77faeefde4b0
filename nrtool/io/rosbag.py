"""ROS1 bags and ROS2 bags (sqlite3 and MCAP storage), offline, without a ROS install.

``formats.md`` §5–§6. ROS1 bags and ROS2 sqlite3 bags are read through rosbags' ``AnyReader``;
the raw message bytes go to the numpy decoders of :mod:`nrtool.io.messages`. Quirks handled:

- **Stored definitions**: rosbags builds the types from the definitions in the bag; bags that
  store none (ROS2 sqlite bags of version ≤ 5) fall back to nrtool's built-in definitions of the
  event message types on top of ROS2 Humble's standard types.
- **Empty ``storage_identifier`` / ``files: []``** (rosbags refuses such a directory): the
  storage is inferred from the data files' extensions; a sqlite3 bag is then opened through a
  regenerated ``metadata.yaml`` in a private temporary folder (the data file is linked, never
  copied). A bare ``.db3`` with no ``metadata.yaml`` is opened the same way.
- **MCAP storage**: rosbag2's MCAP storage is plain MCAP, so those bags are read by
  :class:`nrtool.io.mcap.McapRecording` (which also parses ``ros2idl`` schemas, which rosbags
  0.11.9 rejects).
- **Truncated ROS1 bags** (no index, or cut inside a chunk): rosbags refuses them; nrtool then
  scans the records sequentially, reads every complete message and warns at the offset where
  the damage starts.
- Unsorted chunks and bags without messages need nothing special (rosbags orders by time).
"""

from __future__ import annotations

import bz2
import contextlib
import re
import shutil
import sqlite3
import struct
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from nrtool.errors import ReaderError
from nrtool.io._chunks import warn_reader
from nrtool.io.base import Recording
from nrtool.io.detect import MCAP_MAGIC, ROSBAG1_MAGIC, SQLITE_MAGIC
from nrtool.io.messages import (
    MessageRecording,
    TopicInfo,
    _layout_matches,
    add_builtin_types,
    new_typestore,
    normalize_msgtype,
    register_schema,
)

__all__ = ["Ros1ScanRecording", "RosbagRecording", "open_rosbag"]

#: ROS1 md5 sums of the message layouts the fast decoders implement (formats.md §7).
KNOWN_MD5 = {
    "dvs_msgs/msg/EventArray": "5e8beee5a6c107e504c2e78903c224b8",
    "prophesee_event_msgs/msg/EventArray": "5e8beee5a6c107e504c2e78903c224b8",
    "event_camera_msgs/msg/EventPacket": "8a6101b351a64529ac77bd8b71074e52",
    "sensor_msgs/msg/Image": "060021388200f6f0f447d0fcd9c64743",
    "sensor_msgs/msg/CompressedImage": "8f7a12909da2c9d3332d540a0977563f",
}


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


#: Largest ``metadata.yaml`` read: real ones are a few kB (a topic takes ~0.5 kB, a split file
#: ~0.2 kB), so 16 MiB is thousands of topics and files; anything larger is not a bag's.
MAX_METADATA_BYTES = 16 << 20


def _read_metadata(meta: Path) -> str:
    """Text of a ``metadata.yaml`` ("" when absent), refusing sizes no bag writes.

    Raises:
        ReaderError: larger than :data:`MAX_METADATA_BYTES`, or unreadable.
    """
    try:
        if not meta.is_file():
            return ""
        size = meta.stat().st_size
        if size > MAX_METADATA_BYTES:
            msg = (
                f"{meta}: {size} bytes is not a rosbag2 metadata.yaml "
                f"(expected at most {MAX_METADATA_BYTES >> 20} MiB)"
            )
            raise ReaderError(msg)
        return meta.read_text(errors="replace")
    except OSError as err:
        msg = f"{meta}: cannot read the bag metadata: {err}"
        raise ReaderError(msg) from err


def _listed_files(text: str) -> list[str]:
    """File names a ``metadata.yaml`` lists under ``relative_file_paths`` (in order)."""
    out: list[str] = []
    for m in re.finditer(
        r"^\s*-\s*['\"]?([^'\"\s]+\.(?:db3|mcap)(?:\.zstd)?)['\"]?\s*$", text, re.MULTILINE
    ):
        name = Path(m.group(1)).name
        if name not in out:
            out.append(name)
    return out


def bag_piece(p: Path) -> tuple[int, int, Path] | None:
    """``(k, n, bag directory)`` when ``p`` is piece k of n of a split ROS 2 bag, else None.

    A data file is a piece when the ``metadata.yaml`` beside it lists it among several files.
    """
    try:
        text = _read_metadata(p.parent / "metadata.yaml")
    except ReaderError:
        return None
    names = _listed_files(text)
    if len(names) < 2 or p.name not in names:
        return None
    return names.index(p.name) + 1, len(names), p.parent


def mark_piece(rec: Recording, p: Path) -> Recording:
    """Tell (warning, metadata, every stream's extra) that ``rec`` is one piece of a bag."""
    piece = bag_piece(p)
    if piece is not None and isinstance(rec, MessageRecording):
        k, n, bag = piece
        rec.piece_note = (
            f"piece {k} of {n} of ROS 2 bag {bag}; this reports that file only, "
            f"inspect {bag} for the whole bag"
        )
        warn_reader(f"{p}: {rec.piece_note}")
    return rec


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


def open_rosbag(path: str | Path) -> Recording:
    """Open a ROS1 bag file, a ROS2 bag directory, its ``metadata.yaml`` or a bare ``.db3``.

    One data file (``.db3``/``.mcap``) of a split ROS 2 bag (its ``metadata.yaml`` lists
    several) is read on its own — its own topics, counts and times — and says which piece of
    which bag it is (a :class:`~nrtool.io.ReaderWarning`, ``metadata["piece"]`` and
    ``extra["bag_piece"]`` of every stream); it never stands for the whole bag.

    Raises:
        ReaderError: not a bag, or a bag that cannot be read at all.
    """
    p = Path(path)
    if p.is_file() and p.name == "metadata.yaml":
        p = p.parent
    if p.is_file():
        with p.open("rb") as fh:
            head = fh.read(16)
        if head.startswith(ROSBAG1_MAGIC):
            try:
                if not ros1_records_fit(p):
                    # rosbags trusts record lengths and would allocate what a damaged or
                    # crafted length says (4 GiB from 4 bytes); the scan stops at the damage.
                    msg = f"{p}: a record length points past the end of the file"
                    raise ReaderError(msg)  # noqa: TRY301 - handled just below, as rosbags'
                return RosbagRecording(p)
            except ReaderError as err:
                # Unindexed or cut bag: read its complete records sequentially.
                scan = Ros1ScanRecording(p)
                if not scan.connection_count:
                    msg = f"{err}; a sequential scan found no readable connection either"
                    raise ReaderError(msg) from None
                return scan
        if head.startswith(SQLITE_MAGIC):
            names = _listed_files(_read_metadata(p.parent / "metadata.yaml"))
            if names == [p.name]:
                return open_rosbag(p.parent)  # the bag's only file: the bag is this file
            # a piece of a split bag, or a bare .db3: this file alone
            return mark_piece(RosbagRecording(p, db3_files=[p]), p)
        if head.startswith(MCAP_MAGIC):
            from nrtool.io.mcap import McapRecording

            return McapRecording(p)  # which marks itself when it is a piece of a bag
        msg = f"{p}: not a ROS bag (expected '#ROSBAG V2.0', an SQLite .db3 or an MCAP file)"
        raise ReaderError(msg)
    if not p.is_dir():
        msg = f"{p}: no such file or directory"
        raise ReaderError(msg)
    meta = p / "metadata.yaml"
    text = _read_metadata(meta)
    m = re.search(r"^\s*storage_identifier:\s*['\"]?([A-Za-z0-9_]*)", text, re.MULTILINE)
    storage = m.group(1) if m else ""
    files = sorted(q for q in p.iterdir() if q.is_file() and q.name != "metadata.yaml")
    listed = [p / r for r in _listed_files(text) if (p / r).is_file()]
    mcaps = [q for q in (listed or files) if q.suffix == ".mcap"]
    dbs = [q for q in (listed or files) if q.suffix == ".db3"]
    if storage == "mcap" or (not storage and mcaps and not dbs):
        from nrtool.io.mcap import McapRecording

        if not mcaps:
            msg = f"{p}: metadata says MCAP storage but the folder has no .mcap file"
            raise ReaderError(msg)
        return McapRecording(p, files=mcaps)
    if storage in ("sqlite3", "") and dbs:
        if not storage or not text:
            return RosbagRecording(p, db3_files=dbs)
        return RosbagRecording(p)
    if storage and storage not in ("sqlite3", "mcap"):
        msg = f"{p}: ROS2 storage {storage!r} is not supported (sqlite3 or mcap)"
        raise ReaderError(msg)
    msg = f"{p}: no .db3 or .mcap data file in the bag directory"
    raise ReaderError(msg)


def _write_metadata(folder: Path, dbs: list[Path]) -> None:
    """Write a version-4 ``metadata.yaml`` describing ``dbs`` (linked into ``folder``)."""
    topics: dict[str, dict[str, Any]] = {}
    t0: int | None = None
    t1: int | None = None
    total = 0
    for db in dbs:
        link = folder / db.name
        try:
            link.symlink_to(db.resolve())
        except OSError:
            shutil.copyfile(db, link)  # filesystems without symlinks
        try:
            con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
            try:
                rows = con.execute(
                    "SELECT id, name, type, serialization_format FROM topics"
                ).fetchall()
                counts = {
                    r[0]: r[1:]
                    for r in con.execute(
                        "SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) "
                        "FROM messages GROUP BY topic_id"
                    )
                }
            finally:
                con.close()
        except sqlite3.Error as err:
            msg = f"{db}: not a readable rosbag2 sqlite3 file ({err})"
            raise ReaderError(msg) from None
        for tid, name, typ, fmt in rows:
            n, lo, hi = counts.get(tid, (0, None, None))
            e = topics.setdefault(name, {"type": typ, "fmt": fmt or "cdr", "n": 0})
            e["n"] += int(n)
            total += int(n)
            if lo is not None:
                t0 = int(lo) if t0 is None else min(t0, int(lo))
                t1 = int(hi) if t1 is None else max(t1, int(hi))
    lines = [
        "rosbag2_bagfile_information:",
        "  version: 4",
        "  storage_identifier: sqlite3",
        "  relative_file_paths:",
        *[f"    - {db.name}" for db in dbs],
        "  duration:",
        f"    nanoseconds: {0 if t0 is None or t1 is None else t1 - t0}",
        "  starting_time:",
        f"    nanoseconds_since_epoch: {t0 or 0}",
        f"  message_count: {total}",
        "  topics_with_message_count:" + ("" if topics else " []"),
    ]
    for name, e in topics.items():
        lines += [
            "    - topic_metadata:",
            f'        name: "{name}"',
            f'        type: "{e["type"]}"',
            f'        serialization_format: "{e["fmt"]}"',
            '        offered_qos_profiles: ""',
            f"      message_count: {e['n']}",
        ]
    lines += ['  compression_format: ""', '  compression_mode: ""', ""]
    (folder / "metadata.yaml").write_text("\n".join(lines))


class RosbagRecording(MessageRecording):
    """A ROS1 bag or a ROS2 sqlite3 bag read with rosbags' ``AnyReader``.

    Args:
        path: the ``.bag`` file or the ROS2 bag directory.
        db3_files: open these ``.db3`` files through a regenerated ``metadata.yaml`` (empty or
            missing storage identifier, bare ``.db3``).
    """

    format = "rosbag"

    def __init__(self, path: str | Path, db3_files: list[Path] | None = None) -> None:
        super().__init__(path)
        from rosbags.highlevel import AnyReader

        self._tmp: Path | None = None
        target = self.path
        if db3_files:
            self._tmp = Path(tempfile.mkdtemp(prefix="nrtool-bag-"))
            try:
                _write_metadata(self._tmp, db3_files)
            except BaseException:
                shutil.rmtree(self._tmp, ignore_errors=True)
                raise
            target = self._tmp
        # ROS1 bags always store their definitions; ROS2 bags may not, so they get the built-in
        # event types — unless the bag's own definitions differ, then the bag's win.
        is1 = not db3_files and self.path.is_file()
        last: BaseException | None = None
        for store in [None] if is1 else [new_typestore(), new_typestore(builtins=False)]:
            self._reader: Any = AnyReader([target], default_typestore=store)
            try:
                self._reader.open()
                last = None
                break
            except Exception as err:  # rosbags raises unrelated types; all mean "unreadable"
                last = err
                if "different definition" not in str(err):
                    break
        if last is not None:
            self._cleanup()
            raise self._open_error(last) from None
        if not is1:
            add_builtin_types(self._reader.typestore)
        self.is2 = bool(self._reader.is2)
        self.format = "rosbag2" if self.is2 else "rosbag1"
        self._topic_list: list[TopicInfo] | None = None
        self._conns: dict[str, list[Any]] = {}

    def _open_error(self, err: BaseException) -> ReaderError:
        return ReaderError(f"{self.path}: rosbags cannot open the bag: {_first_line(err)}")

    def _cleanup(self) -> None:
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def _typestore(self) -> Any:
        return self._reader.typestore

    def _topics(self) -> list[TopicInfo]:
        if self._topic_list is None:
            ts = self._reader.typestore
            by: dict[str, list[Any]] = {}
            for c in self._reader.connections:
                by.setdefault(c.topic, []).append(c)
            out = []
            for topic, conns in by.items():
                c = conns[0]
                typ = normalize_msgtype(c.msgtype)
                fast = _layout_matches(ts, typ)
                note = ""
                if not self.is2 and c.digest and typ in KNOWN_MD5 and c.digest != KNOWN_MD5[typ]:
                    fast = False
                    note = f"md5 {c.digest} differs from the built-in {KNOWN_MD5[typ]}"
                out.append(
                    TopicInfo(
                        topic,
                        typ,
                        self._count(topic, conns),
                        "cdr" if self.is2 else "ros1",
                        fast,
                        note,
                    )
                )
                self._conns[topic] = conns
            self._topic_list = out
        return self._topic_list

    def _count(self, topic: str, conns: list[Any]) -> int:
        """Message count of a topic: the index's, or the ``.db3`` files' when metadata lies.

        ROS 2 counts come from ``metadata.yaml`` as written; a count that is not a
        non-negative integer, or that the ``.db3`` files are too small to hold (a message row
        takes well over 16 bytes), is recounted with SQL and a warning.
        """
        vals = [k.msgcount for k in conns]
        ok = all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in vals)
        n = sum(vals) if ok else -1
        if not self.is2:
            return n
        stores = self._sqlite_storages()
        if stores is None:
            return n
        size = sum(Path(st.path).stat().st_size for st in stores)
        if ok and n * 16 <= size:
            return n
        real = 0
        try:
            for st in stores:
                ids = [x.id for x in st.connections if x.topic == topic]
                if ids:
                    marks = ",".join("?" * len(ids))
                    q = f"SELECT COUNT(*) FROM messages WHERE topic_id IN ({marks})"
                    real += int(next(iter(st.dbconn.execute(q, ids)))[0])
        except Exception as err:  # apsw raises its own types for a damaged file
            msg = f"{self.path}: topic {topic}: cannot count its messages: {_first_line(err)}"
            raise ReaderError(msg) from None
        said = ", ".join(repr(v) for v in vals) if not ok else str(n)
        warn_reader(
            f"{self.path}: topic {topic}: metadata.yaml says {said} messages, "
            f"the .db3 files hold {real}; using {real}"
        )
        return real

    def _sqlite_storages(self) -> list[Any] | None:
        """The sqlite3 storages (rosbags') of a ROS 2 bag (None for ROS1 or other storages)."""
        if not self.is2 or not self._reader.readers:
            return None
        dr = self._reader.readers[0].storage
        stores = getattr(dr, "storages", None)
        if stores is None or not all(hasattr(st, "dbconn") for st in stores):
            return None
        return list(stores)

    def _raw_messages(
        self, topic: str, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[bytes | memoryview, int]]:
        self._topics()
        conns = self._conns.get(topic, [])
        try:
            for _, ts, raw in self._messages(conns, topic, start_ns, stop_ns):
                yield raw, int(ts)
        except ReaderError:
            raise
        except Exception as err:  # damaged chunk or blob inside an indexed bag
            msg = f"{self.path}: topic {topic}: cannot read a message: {_first_line(err)}"
            raise ReaderError(msg) from None

    def _messages(
        self, conns: list[Any], topic: str, start_ns: int | None, stop_ns: int | None
    ) -> Iterator[tuple[Any, int, bytes]]:
        """Messages via rosbags; for ROS2 sqlite3 bags, from the storages by topic name.

        rosbags' directory reader pairs the topics of ``metadata.yaml`` with those of the
        ``.db3`` files by QoS profile too, and yields nothing when the two spell the profile
        differently (rosbag2's own talker bag); the topic name and type identify it enough.
        """
        dr = self._reader.readers[0].storage if self.is2 and self._reader.readers else None
        stores = getattr(dr, "storages", None)
        if dr is None or not stores or getattr(dr.metadata, "compression_mode", None):
            yield from self._reader.messages(connections=conns, start=start_ns, stop=stop_ns)
            return
        types = {c.msgtype for c in conns}
        for st in stores:
            sc = [x for x in st.connections if x.topic == topic and x.msgtype in types]
            if sc:
                yield from st.messages(sc, start_ns, stop_ns)

    def _log_range(self, topic: str) -> tuple[int, int] | None:
        """Receive-time range [ns] of a topic: ROS1 connection indexes, or SQL on the index.

        ROS1: rosbags keeps every connection's sorted index (time, chunk, offset) in memory.
        ROS2 sqlite3: ``ORDER BY timestamp LIMIT 1`` walks rosbag2's ``timestamp_idx``, so
        neither reads payloads.
        """
        self._topics()
        conns = self._conns.get(topic, [])
        lo: int | None = None
        hi: int | None = None
        try:
            if not self.is2:
                for c in conns:
                    idx = c.owner.indexes.get(c.id) or []
                    if idx:
                        a, b = int(idx[0].time), int(idx[-1].time)
                        lo = a if lo is None else min(lo, a)
                        hi = b if hi is None else max(hi, b)
            else:
                for rd in self._reader.readers:
                    for st in getattr(rd.storage, "storages", [rd.storage]):
                        ids = [x.id for x in st.connections if x.topic == topic]
                        if not ids:
                            continue
                        marks = ",".join("?" * len(ids))
                        q = f"SELECT timestamp FROM messages WHERE topic_id IN ({marks}) "
                        for order in ("ASC", "DESC"):
                            row = next(
                                iter(
                                    st.dbconn.execute(
                                        q + f"ORDER BY timestamp {order} LIMIT 1", ids
                                    )
                                ),
                                None,
                            )
                            if row is None:
                                break
                            v = int(row[0])
                            if order == "ASC":
                                lo = v if lo is None else min(lo, v)
                            else:
                                hi = v if hi is None else max(hi, v)
        except Exception:  # a damaged index: no cheap range, the read will say why
            return None
        return None if lo is None or hi is None else (lo, hi)

    @property
    def metadata(self) -> dict[str, Any]:
        """Start/end time (ns) and message count of the bag."""
        r = self._reader
        try:  # as metadata.yaml says: may be anything in a hostile file
            count = int(r.message_count) if isinstance(r.message_count, int) else None
        except TypeError:
            count = None
        return {
            "start_ns": int(r.start_time),
            "end_ns": int(r.end_time),
            "message_count": count,
            "ros2": self.is2,
            **({"piece": self.piece_note} if self.piece_note else {}),
        }

    def close(self) -> None:
        """Close the reader and remove the temporary metadata folder."""
        with contextlib.suppress(Exception):
            self._reader.close()
        self._cleanup()

    def __del__(self) -> None:
        tmp = getattr(self, "_tmp", None)
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


# ================================================================== truncated ROS1 bags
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
        self._ts: Any = None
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
        self, fh: Any, pos: int, end: int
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

    def _typestore(self) -> Any:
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
                fast = _layout_matches(ts, typ) and (
                    typ not in KNOWN_MD5 or not md5 or md5 == KNOWN_MD5[typ]
                )
                seen[topic] = TopicInfo(topic, typ, self._counts.get(topic, 0), "ros1", fast)
            self._topic_list = list(seen.values())
        return self._topic_list

    def _raw_messages(
        self, topic: str, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[bytes | memoryview, int]]:
        ids = {cid for cid, c in self._conn.items() if c[0] == topic}
        for cid, t, d in self._records():
            if (
                cid in ids
                and (start_ns is None or t >= start_ns)
                and (stop_ns is None or t < stop_ns)
            ):
                yield d, t
