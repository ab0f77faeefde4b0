"""The ASCII ``%`` header of Prophesee RAW and DAT files, parsed from bytes.

Dependency-free (no numpy): :mod:`nrtool.io.sniff` parses it to detect the format, the
recordings (:mod:`nrtool.io.prophesee.recording`) to read the geometry and data offset.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

__all__ = ["PercentHeader", "parse_percent_header"]

_HEADER_TEXT = frozenset(range(0x20, 0x7F)) | {0x09, 0x0D}


@dataclass
class PercentHeader:
    """The ASCII ``%`` header of a Prophesee RAW or DAT file.

    Attributes:
        lines: the header lines without ``%``, leading space and line ending.
        fields: ``keyword -> value`` (keyword lower-cased; the last occurrence wins).
        data_start: byte offset of the first data byte.
        complete: False when the buffer ended inside the header (read more, or the file is
            header only).
    """

    lines: list[str] = field(default_factory=list)
    fields: dict[str, str] = field(default_factory=dict)
    data_start: int = 0
    complete: bool = True

    def encoding(self) -> str | None:
        """The RAW event encoding: ``"evt 2.0"``, ``"evt 3.0"``, ``"evt 2.1"``, … or None.

        ``% evt 3.0`` (Metavision 2.x) or ``% format EVT3;height=..;width=..`` (3.x and later);
        a ``format`` that is not EVT (e.g. ``ECF``, ``HISTO3D``) is returned as written.
        """
        fmt = self.fields.get("format")
        if fmt:
            name = fmt.split(";", 1)[0].strip().upper()
            m = re.fullmatch(r"EVT\s*([0-9])\.?([0-9]?)", name)
            if m:
                return f"evt {m.group(1)}.{m.group(2) or '0'}"
            return name or None
        evt = self.fields.get("evt")
        if evt:
            m = re.fullmatch(r"([0-9])(?:\.([0-9]))?", evt.strip())
            return f"evt {m.group(1)}.{m.group(2) or '0'}" if m else f"evt {evt.strip()}"
        return None

    def format_params(self) -> dict[str, str]:
        """The ``key=value`` parameters of ``% format NAME;key=value;…`` (keys lower-cased)."""
        out: dict[str, str] = {}
        for part in self.fields.get("format", "").split(";")[1:]:
            k, sep, v = part.partition("=")
            if sep:
                out[k.strip().lower()] = v.strip()
        return out

    def is_dat(self) -> bool:
        """True when the header is a DAT header (``Data file containing`` or ``Version``)."""
        return "version" in self.fields or any(
            ln.lower().startswith("data file containing") for ln in self.lines
        )


def parse_percent_header(buf: bytes) -> PercentHeader:
    """Parse the ``%`` lines at the start of ``buf``.

    The header is the run of lines that start with ``%`` and are printable ASCII up to a LF;
    it ends after a ``% end`` line (Metavision 3+) or before the first byte that does not
    start such a line (older files: the data follow the last ``%`` line). A ``%`` line with no
    LF in ``buf`` leaves ``complete`` False.
    """
    hdr = PercentHeader()
    pos = 0
    n = len(buf)
    while pos < n and buf[pos] == 0x25:  # '%'
        nl = buf.find(b"\n", pos, pos + 4096)
        if nl < 0:
            if n - pos < 4096:
                hdr.complete = False
            break
        line = buf[pos + 1 : nl]
        if not all(b in _HEADER_TEXT for b in line):
            break  # binary: a data word that happens to start with 0x25
        text = line.decode("ascii").strip()
        pos = nl + 1
        hdr.lines.append(text)
        key, _, value = text.partition(" ")
        if key:
            hdr.fields[key.lower()] = value.strip()
        if text.lower() == "end":
            break
    hdr.data_start = pos
    return hdr
