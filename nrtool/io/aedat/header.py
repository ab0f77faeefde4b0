"""AEDAT headers: the ``#`` text header (1/2/3.1), chip sizes and the AEDAT 4 infoNode XML.

``formats.md`` §1–4. The infoNode is parsed by the AEDAT 4 reader and built by its writer. The
text header ends at an end marker or at the first line that is not
``#``-prefixed ASCII; the AEDAT 4 infoNode declares each stream's id, type identifier
(``EVTS``, ``FRME``, ``IMUS``, ``TRIG``), name, size and camera.
"""

from __future__ import annotations

import contextlib
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError
from nrtool.io.base import StreamKind

__all__ = [
    "A4_STREAM_KINDS",
    "A4StreamDef",
    "AedatHeader",
    "build_info_xml",
    "cannot_read",
    "chip_geometry",
    "open_for_reading",
    "parse_info_xml",
    "parse_text_header",
    "xml_escape",
]

_MAX_HEADER = 64 << 20  # jAER headers reach ~175 kB; anything beyond 64 MB is not a header
_TEXT_BYTES = frozenset(range(0x20, 0x7F)) | {0x09, 0x0D, 0x0A}
_END_MARKERS = (b"#!END-HEADER", b"#End Of ASCII Header")


def cannot_read(path: Path, err: OSError) -> ReaderError:
    """The error for a recording that cannot be opened or read (``PATH: cannot read (…)``)."""
    msg = f"{path}: cannot read ({err})"
    return ReaderError(msg)


@contextlib.contextmanager
def open_for_reading(path: Path) -> Iterator[tuple[IO[bytes], int]]:
    """``path`` opened for binary reading, and its size in bytes.

    Raises:
        ReaderError: an ``OSError`` while opening or reading inside the block.
    """
    try:
        with path.open("rb") as fh:
            yield fh, os.fstat(fh.fileno()).st_size
    except OSError as err:
        raise cannot_read(path, err) from err


# ================================================================== text header (1.0 / 2.0 / 3.1)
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

    Args:
        fh: the file, opened for binary reading (read from offset 0).
        path: its name, for messages.
        size: its size in bytes.
        record_size: bytes per data record (6 for AEDAT 1.0, 8 for 2.0), or None.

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


def chip_geometry(name: str | None) -> tuple[str, SensorGeometry] | None:
    """Map a jAER chip class or cAER source name to (address layout, sensor size).

    Returns:
        ``("dvs128" | "davis", sensor)``, or None for a name (or None) that names no known chip.
    """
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


# ================================================================== AEDAT 4 infoNode XML
#: AEDAT 4 type identifier → nrtool stream kind.
A4_STREAM_KINDS: dict[str, StreamKind] = {
    "EVTS": "events",
    "FRME": "frames",
    "IMUS": "imu",
    "TRIG": "triggers",
}

#: ``typeDescription`` the writer declares per type identifier (as DV writes them).
_A4_DESCRIPTIONS = {
    "EVTS": "Array of events (polarity ON/OFF).",
    "FRME": "Standard frame (8-bit image).",
}


@dataclass
class A4StreamDef:
    """One stream declared in an AEDAT 4 infoNode.

    Attributes:
        id: the stream id packets carry.
        type: the type identifier (``EVTS``, ``FRME``, ``IMUS``, ``TRIG`` …).
        name: ``originalOutputName`` (made unique by appending the id when repeated).
        sensor: ``sizeX`` × ``sizeY``, or None when absent or not integers.
        source: the camera name, or None.
        compression: the stream's declared compression name, or None.
    """

    id: int
    type: str
    name: str
    sensor: SensorGeometry | None
    source: str | None
    compression: str | None


def parse_info_xml(info: str, path: Path) -> dict[int, A4StreamDef]:
    """The streams an AEDAT 4 infoNode declares, by stream id.

    Args:
        info: the IOHeader's infoNode (XML, possibly NUL-terminated).
        path: the file, for messages.

    Raises:
        ReaderError: the infoNode is not XML.
    """
    try:
        root = ET.fromstring(info.rstrip("\x00"))
    except ET.ParseError as err:
        msg = f"{path}: IOHeader infoNode is not valid XML ({err})"
        raise ReaderError(msg) from None
    defs: dict[int, A4StreamDef] = {}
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
        iattrs = {} if inf is None else {a.get("key"): (a.text or "") for a in inf.findall("attr")}
        sensor = None
        if "sizeX" in iattrs and "sizeY" in iattrs:
            try:
                sensor = SensorGeometry(int(iattrs["sizeX"]), int(iattrs["sizeY"]))
            except ValueError:
                sensor = None
        typ = attrs.get("typeIdentifier", "")
        defs[sid] = A4StreamDef(
            sid,
            typ,
            str(attrs.get("originalOutputName") or A4_STREAM_KINDS.get(typ, f"stream{sid}")),
            sensor,
            iattrs.get("source"),
            attrs.get("compression"),
        )
    names = [d.name for d in defs.values()]
    for d in defs.values():
        if names.count(d.name) > 1:
            d.name = f"{d.name}{d.id}"
    return defs


def xml_escape(s: str) -> str:
    """``s`` with ``& < > "`` escaped for an XML text node or attribute."""
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")


def build_info_xml(
    streams: Sequence[tuple[int, str, str, SensorGeometry]], compression: str, camera: str
) -> str:
    """The infoNode DV writes for a recording's streams.

    Args:
        streams: ``(id, name, type identifier, size)`` per stream; the type is ``EVTS`` or
            ``FRME``.
        compression: the compression name (``NONE``, ``LZ4``, ``ZSTD``).
        camera: the ``source`` attribute (escaped here).
    """
    nodes = []
    for sid, name, typ, size in streams:
        p = f"/mainloop/Recorder/outInfo/{sid}/"
        nodes.append(
            f'        <node name="{sid}" path="{p}">\n'
            f'            <attr key="compression" type="string">{compression}</attr>\n'
            f'            <attr key="originalModuleName" type="string">nrtool</attr>\n'
            f'            <attr key="originalOutputName" type="string">{name}</attr>\n'
            f'            <attr key="typeDescription" type="string">'
            f"{_A4_DESCRIPTIONS[typ]}</attr>\n"
            f'            <attr key="typeIdentifier" type="string">{typ}</attr>\n'
            f'            <node name="info" path="{p}info/">\n'
            f'                <attr key="sizeX" type="int">{size.width}</attr>\n'
            f'                <attr key="sizeY" type="int">{size.height}</attr>\n'
            f'                <attr key="source" type="string">'
            f"{xml_escape(camera)}</attr>\n"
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
