"""rosbag2 ``metadata.yaml``: reading it safely, the files it lists, split-bag pieces, writing one.

``formats.md`` §5. A ``metadata.yaml`` is read as text with a size cap (hostile files), and only
the few fields nrtool needs are picked out with regular expressions (rosbags parses the rest).
A data file that a ``metadata.yaml`` beside it lists among several is one *piece* of a split
bag (:func:`bag_piece`, :func:`mark_piece`). :func:`write_metadata` writes a version-4 file for
``.db3`` files that come without a usable one.
"""

from __future__ import annotations

import re
import shutil
import sqlite3
from pathlib import Path
from typing import Any

from nrtool.core.atomic import write_atomic
from nrtool.errors import ReaderError
from nrtool.io._chunks import warn_reader
from nrtool.io.base import Recording
from nrtool.io.ros.recording import MessageRecording

__all__ = [
    "MAX_METADATA_BYTES",
    "bag_piece",
    "listed_files",
    "mark_piece",
    "read_metadata",
    "write_metadata",
]

#: Largest ``metadata.yaml`` read: real ones are a few kB (a topic takes ~0.5 kB, a split file
#: ~0.2 kB), so 16 MiB is thousands of topics and files; anything larger is not a bag's.
MAX_METADATA_BYTES = 16 << 20


def read_metadata(meta: Path) -> str:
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


def listed_files(text: str) -> list[str]:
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
        text = read_metadata(p.parent / "metadata.yaml")
    except ReaderError:
        return None
    names = listed_files(text)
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


def write_metadata(folder: Path, dbs: list[Path]) -> None:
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
    text = "\n".join(lines).encode()
    write_atomic(folder / "metadata.yaml", lambda fh: fh.write(text))
