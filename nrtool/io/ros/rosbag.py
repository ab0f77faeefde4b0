"""ROS1 bags and ROS2 bags (sqlite3 and MCAP storage), offline, without a ROS install.

``formats.md`` §5–§6. ROS1 bags and ROS2 sqlite3 bags are read through rosbags' ``AnyReader``;
the raw message bytes go to the numpy decoders of :mod:`nrtool.io.ros.events` and
:mod:`nrtool.io.ros.images`. Quirks handled:

- **Stored definitions**: rosbags builds the types from the definitions in the bag; bags that
  store none (ROS2 sqlite bags of version ≤ 5) fall back to nrtool's built-in definitions of the
  event message types on top of ROS2 Humble's standard types.
- **Empty ``storage_identifier`` / ``files: []``** (rosbags refuses such a directory): the
  storage is inferred from the data files' extensions; a sqlite3 bag is then opened through a
  regenerated ``metadata.yaml`` in a private temporary folder (the data file is linked, never
  copied). A bare ``.db3`` with no ``metadata.yaml`` is opened the same way.
- **MCAP storage**: rosbag2's MCAP storage is plain MCAP, so those bags are read by
  :class:`nrtool.io.ros.mcap.McapRecording` (which also parses ``ros2idl`` schemas, which
  rosbags 0.11.9 rejects).
- **Truncated ROS1 bags** (no index, or cut inside a chunk): rosbags refuses them; nrtool then
  scans the records sequentially (:class:`~nrtool.io.ros.ros1scan.Ros1ScanRecording`), reads
  every complete message and warns at the offset where the damage starts.
- Unsorted chunks and bags without messages need nothing special (rosbags orders by time).
"""

from __future__ import annotations

import contextlib
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from nrtool.errors import ReaderError
from nrtool.io._chunks import warn_reader
from nrtool.io.base import Recording
from nrtool.io.ros.bagmeta import listed_files, mark_piece, read_metadata, write_metadata
from nrtool.io.ros.mcap import McapRecording
from nrtool.io.ros.msgtypes import KNOWN_MD5, normalize_msgtype
from nrtool.io.ros.recording import MessageRecording, RawMessage
from nrtool.io.ros.ros1scan import Ros1ScanRecording, ros1_records_fit
from nrtool.io.ros.topics import TopicInfo, first_line
from nrtool.io.ros.typestore import add_builtin_types, layout_matches, new_typestore
from nrtool.io.sniff import (
    MCAP_MAGIC,
    ROSBAG1_MAGIC,
    SQLITE_MAGIC,
    sniff_rosbag1,
    sniff_rosbag2,
    with_sniff,
)

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ["RosbagRecording", "open_rosbag", "open_rosbag1", "open_rosbag2"]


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
            names = listed_files(read_metadata(p.parent / "metadata.yaml"))
            if names == [p.name]:
                return open_rosbag(p.parent)  # the bag's only file: the bag is this file
            # a piece of a split bag, or a bare .db3: this file alone
            return mark_piece(RosbagRecording(p, db3_files=[p]), p)
        if head.startswith(MCAP_MAGIC):
            return McapRecording(p)  # which marks itself when it is a piece of a bag
        msg = f"{p}: not a ROS bag (expected '#ROSBAG V2.0', an SQLite .db3 or an MCAP file)"
        raise ReaderError(msg)
    if not p.is_dir():
        msg = f"{p}: no such file or directory"
        raise ReaderError(msg)
    meta = p / "metadata.yaml"
    text = read_metadata(meta)
    m = re.search(r"^\s*storage_identifier:\s*['\"]?([A-Za-z0-9_]*)", text, re.MULTILINE)
    storage = m.group(1) if m else ""
    files = sorted(q for q in p.iterdir() if q.is_file() and q.name != "metadata.yaml")
    listed = [p / r for r in listed_files(text) if (p / r).is_file()]
    mcaps = [q for q in (listed or files) if q.suffix == ".mcap"]
    dbs = [q for q in (listed or files) if q.suffix == ".db3"]
    if storage == "mcap" or (not storage and mcaps and not dbs):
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


@with_sniff(sniff_rosbag1)
def open_rosbag1(path: str | Path) -> Recording:
    """The ``rosbag1`` reader: :func:`open_rosbag`, with ``sniff`` = :func:`sniff_rosbag1`."""
    return open_rosbag(path)


@with_sniff(sniff_rosbag2)
def open_rosbag2(path: str | Path) -> Recording:
    """The ``rosbag2`` reader: :func:`open_rosbag`, with ``sniff`` = :func:`sniff_rosbag2`."""
    return open_rosbag(path)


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
                write_metadata(self._tmp, db3_files)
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
        return ReaderError(f"{self.path}: rosbags cannot open the bag: {first_line(err)}")

    def _cleanup(self) -> None:
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def _typestore(self) -> Typestore:
        ts: Typestore = self._reader.typestore
        return ts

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
                fast = layout_matches(ts, typ)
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
            msg = f"{self.path}: topic {topic}: cannot count its messages: {first_line(err)}"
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
    ) -> Iterator[RawMessage]:
        self._topics()
        conns = self._conns.get(topic, [])
        try:
            for _, ts, raw in self._messages(conns, topic, start_ns, stop_ns):
                yield raw, int(ts)
        except ReaderError:
            raise
        except Exception as err:  # damaged chunk or blob inside an indexed bag
            msg = f"{self.path}: topic {topic}: cannot read a message: {first_line(err)}"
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
