"""The AEDAT 4 container: IOHeader, declared streams and the packet index (``formats.md`` §4).

:class:`Aedat4File` reads what every AEDAT 4 access needs before any payload: the IOHeader
(compression, FileDataTable position, infoNode), the streams the infoNode declares, and the
packet index, taken from the FileDataTable when it is present and sane, else by walking the
packet headers (an interrupted recording). Sizes read from the file are checked against the
file's size before anything is allocated; a packet decodes under its inflation cap
(:mod:`nrtool.io.aedat.compression`), and a damaged one is reported as a warning naming its
offset, the stream being read up to there.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO

from nrtool.errors import ReaderError
from nrtool.io._chunks import warn_reader
from nrtool.io.aedat.compression import (
    A4_COMPRESSION,
    A4_MAX_PACKET_BYTES,
    A4_PACKET_SLACK,
    decompress,
)
from nrtool.io.aedat.flatbuffers import (
    A4_ELEMENT_SIZE,
    A4Packet,
    CorruptError,
    FlatBufferReader,
    read_data_table,
    read_io_header,
)
from nrtool.io.aedat.header import cannot_read, parse_info_xml
from nrtool.io.sniff import AEDAT4_MAGIC

__all__ = ["Aedat4File", "DecodedPacket"]

#: A decoded packet: its FlatBuffer and the positions of its root table's fields.
DecodedPacket = tuple[FlatBufferReader, list[int]]


class Aedat4File:
    """An open AEDAT 4.0 file: header, stream definitions, packet index and packet decoding.

    Args:
        path: the ``.aedat4`` file (kept open until :meth:`close`).

    Attributes:
        path: the file.
        size: its size in bytes.
        compression: the IOHeader compression code (see ``A4_COMPRESSION``).
        data_table_position: byte offset of the FileDataTable, -1 when the file has none.
        info_xml: the IOHeader's infoNode.
        data_start: byte offset of the first packet.
        defs: the declared streams by stream id.
        index_complete: False once a packet scan stopped at damage or truncation.

    Raises:
        ReaderError: the file cannot be opened, or its header is not AEDAT 4.0.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self._fh: IO[bytes] = self.path.open("rb")
        except OSError as err:
            raise cannot_read(self.path, err) from err
        self.size = self.path.stat().st_size
        try:
            self._read_header()
        except BaseException:
            self._fh.close()
            raise
        self._index: list[A4Packet] | None = None
        self.index_complete = True

    def close(self) -> None:
        """Close the file."""
        self._fh.close()

    def _read_header(self) -> None:
        fh = self._fh
        head = fh.read(18)
        if not head.startswith(AEDAT4_MAGIC):
            msg = f"{self.path}: not AEDAT 4.0 (expected {AEDAT4_MAGIC!r} at offset 0)"
            raise ReaderError(msg)
        if len(head) < 18:
            msg = f"{self.path}: truncated at offset {len(head)}: expected the IOHeader length"
            raise ReaderError(msg)
        n = struct.unpack_from("<I", head, 14)[0]
        if 18 + n > self.size:
            # checked before reading: a length of 0xfffffff0 must not allocate 4 GB
            msg = (
                f"{self.path}: truncated or corrupt IOHeader: {n} bytes declared at offset 14, "
                f"the file has {max(0, self.size - 18)} after it"
            )
            raise ReaderError(msg)
        hb = fh.read(n)
        if len(hb) < n:
            msg = f"{self.path}: truncated IOHeader: {n} bytes expected at 18, {len(hb)} present"
            raise ReaderError(msg)
        try:
            self.compression, self.data_table_position, info = read_io_header(hb)
        except CorruptError as err:
            msg = f"{self.path}: corrupt IOHeader at offset 18 ({err})"
            raise ReaderError(msg) from None
        if self.compression not in A4_COMPRESSION:
            msg = f"{self.path}: unknown compression {self.compression} in the IOHeader"
            raise ReaderError(msg)
        self.data_start = 18 + n
        self.info_xml = info
        self.defs = parse_info_xml(info, self.path)

    # ------------------------------------------------------------------ packet index
    def packets(self) -> list[A4Packet]:
        """Every packet in file order (the FileDataTable's, else a scan's; built once)."""
        if self._index is None:
            table = self._read_table() if self.data_table_position >= 0 else None
            self._index = table if table is not None else self._scan()
        return self._index

    def _read_table(self) -> list[A4Packet] | None:
        pos = self.data_table_position
        if pos < self.data_start or pos >= self.size:
            warn_reader(
                f"{self.path}: FileDataTable expected at offset {pos} but the file ends at "
                f"{self.size} (truncated); scanning the packets instead"
            )
            return None
        self._fh.seek(pos)
        body = self._fh.read(self.size - pos)
        # 48 bytes per entry and at least 9 file bytes per packet: a table inflating beyond
        # ~6x the file cannot be one
        cap = min(A4_MAX_PACKET_BYTES, 6 * self.size + A4_PACKET_SLACK)
        try:
            out = read_data_table(decompress(body, self.compression, cap=cap))
        except CorruptError as err:
            warn_reader(
                f"{self.path}: FileDataTable at offset {pos} is corrupt ({err}); "
                "scanning the packets"
            )
            return None
        for pk in out:
            if pk.offset < self.data_start or pk.offset + pk.size > self.size or pk.size < 0:
                warn_reader(
                    f"{self.path}: FileDataTable entry points outside the file (offset "
                    f"{pk.offset}, size {pk.size}); scanning the packets"
                )
                return None
            d = self.defs.get(pk.stream)
            elem = A4_ELEMENT_SIZE.get(d.type, 1) if d is not None else 1
            n = pk.n or 0
            if n < 0 or n * elem > A4_MAX_PACKET_BYTES or (self.compression == 0 and n > pk.size):
                warn_reader(
                    f"{self.path}: FileDataTable entry at offset {pk.offset} declares {n} "
                    f"elements in a {pk.size}-byte packet, which cannot be; scanning the packets"
                )
                return None
        out.sort(key=lambda p: p.offset)
        return out

    def _scan(self) -> list[A4Packet]:
        """Walk the packet headers from the data start (no data table, or a damaged one)."""
        end = self.data_table_position if self.data_table_position >= self.data_start else self.size
        end = min(end, self.size)
        pos = self.data_start
        out: list[A4Packet] = []
        fh = self._fh
        while pos < end:
            fh.seek(pos)
            hdr = fh.read(8)
            if len(hdr) < 8:
                self.index_complete = False
                warn_reader(
                    f"{self.path}: truncated at offset {pos}: expected an 8-byte packet header, "
                    f"{len(hdr)} bytes left; read up to there"
                )
                break
            sid, size = struct.unpack("<ii", hdr)
            if size <= 0 or sid not in self.defs:
                self.index_complete = False
                warn_reader(
                    f"{self.path}: corrupt packet header at offset {pos} (stream {sid}, size "
                    f"{size}); read up to there"
                )
                break
            if pos + 8 + size > end:
                self.index_complete = False
                warn_reader(
                    f"{self.path}: truncated at offset {pos}: packet of {size} bytes expected, "
                    f"{end - pos - 8} present; read up to there"
                )
                break
            out.append(A4Packet(sid, pos + 8, size))
            pos += 8 + size
        return out

    def decode(self, pk: A4Packet, raw: bytes | None = None) -> DecodedPacket | None:
        """Decompress one packet (or use its ``raw`` decompressed bytes); None when damaged."""
        try:
            if raw is None:
                raw = self._inflate(self.body(pk), pk)
            fb = FlatBufferReader(raw, 4)
            return fb, fb.fields(fb.root())
        except CorruptError as err:
            self.warn_damaged(pk, err)
            return None
        except MemoryError:
            msg = (
                f"{self.path}: out of memory decoding the packet at offset {pk.offset - 8} "
                f"({pk.size} bytes)"
            )
            raise ReaderError(msg) from None

    def decoded(
        self, pks: Iterable[A4Packet]
    ) -> Iterator[tuple[A4Packet, FlatBufferReader, list[int]]]:
        """Decode ``pks`` in turn: ``(packet, FlatBuffer, root fields)`` each.

        Stops at the first packet that does not decode (:meth:`decode` warns about it).
        """
        for pk in pks:
            dec = self.decode(pk)
            if dec is None:
                return
            yield pk, *dec

    def warn_damaged(self, pk: A4Packet, err: Exception) -> None:
        """Warn that ``pk`` is damaged (``err`` says how) and its stream is read up to there."""
        name = self.defs[pk.stream].name if pk.stream in self.defs else pk.stream
        warn_reader(
            f"{self.path}: damaged packet at offset {pk.offset - 8} (stream {name}): {err}; "
            "reading of this stream stops there"
        )

    def body(self, pk: A4Packet) -> bytes:
        """The compressed body of ``pk`` (shorter than ``pk.size`` when the file is)."""
        self._fh.seek(pk.offset)
        return self._fh.read(pk.size)

    def cap(self, pk: A4Packet) -> int:
        """Most bytes packet ``pk`` may inflate to (tighter when the table gives its count)."""
        d = self.defs.get(pk.stream)
        elem = A4_ELEMENT_SIZE.get(d.type) if d is not None else None
        if elem is not None and pk.n is not None and pk.n >= 0:
            return min(A4_MAX_PACKET_BYTES, pk.n * elem + A4_PACKET_SLACK)
        return A4_MAX_PACKET_BYTES

    def _inflate(self, body: bytes, pk: A4Packet) -> bytes:
        if len(body) < pk.size:
            msg = f"only {len(body)} of {pk.size} bytes present"
            raise CorruptError(msg)
        return decompress(body, self.compression, cap=self.cap(pk))

    def count(self, pk: A4Packet) -> int:
        """Element count of a packet from its first decompressed bytes (no full decode)."""
        if pk.n is not None:
            return pk.n
        typ = self.defs[pk.stream].type
        if typ == "FRME":
            return 1
        elem = A4_ELEMENT_SIZE.get(typ)
        try:
            fb = FlatBufferReader(decompress(self.body(pk), self.compression, 256), 4)
            f = fb.fields(fb.root())
            v = f[0] + fb.scalar("<I", f[0]) if f and f[0] else 0
            n = fb.scalar("<I", v) if v else 0
            if elem is None or n * elem <= self.cap(pk):
                return n
        except CorruptError:
            pass
        # The head does not decode or declares more elements than a packet can hold: decode
        # the whole packet (capped) and take the length its vector really has.
        dec = self.decode(pk)
        if dec is None:
            return 0
        fb, f = dec
        try:
            return fb.vector(f, 0, elem or 1)[1]
        except CorruptError as err:
            self.warn_damaged(pk, err)
            return 0
