r"""Format detection from magic bytes and structure, without importing reader dependencies.

The suffix is only a hint: content decides (``spec/formats.md``). Returns the registry name of
the reader in :data:`nrtool.io.READERS`:

========================  =============================================================
name                      recognised by
========================  =============================================================
``aedat4``                ``#!AER-DAT4.0`` magic
``aedat3``                ``#!AER-DAT3.x`` version line
``aedat2``                ``#!AER-DAT2.0`` / ``#!AER-DAT1.0`` version line, or a jAER
                          ``#`` header without version line (AEDAT 1.0)
``rosbag1``               ``#ROSBAG V2.0`` magic
``rosbag2``               a directory with ``metadata.yaml`` (``rosbag2_bagfile_information``)
                          or ``.db3``/``.mcap`` bag files; a bare SQLite ``.db3`` file
``mcap``                  the MCAP magic ``\x89MCAP0\r\n``
``hdf5``                  the HDF5 signature (every layout; :func:`nrtool.io.hdf5.open_hdf5`
                          dispatches on the datasets present)
``hdf5-sequence``         a directory of HDF5 window excerpts (MVSEC excerpt layout)
``ecd``                   Event Camera Dataset text: ``events.txt`` lines ``t x y p`` or a
                          folder with ``events*.txt`` / ``images.txt``
``video``                 ISO-BMFF/Matroska/AVI/MPEG magic (or, failing all else, a video
                          suffix)
``image-folder``          a directory of image files, or the esim/vid2e layout: a folder
                          holding ``images/`` (or ``imgs/``) and ``timestamps.txt``
``prophesee-raw``         a ``%`` header naming EVT 2.0 or EVT 3.0 (``% evt 3.0``,
                          ``% format EVT3;height=..;width=..``)
``prophesee-dat``         a ``%`` header of a Prophesee DAT file (``% Data file containing``,
                          ``% Version``, or a ``.dat`` suffix)
========================  =============================================================

Known formats that nrtool does not read are named in the error ("Prophesee EVT 2.1 is not
supported", "AEDAT 3.0 is not supported") rather than reported as unrecognised. Only regular
files are opened: a FIFO, device or socket is refused from its ``stat`` (opening a FIFO for
reading would block until a writer appears).
"""

from __future__ import annotations

import os
import re
import stat
from dataclasses import dataclass, field
from pathlib import Path

from nrtool.errors import ReaderError

__all__ = [
    "AEDAT4_MAGIC",
    "HDF5_MAGIC",
    "MCAP_MAGIC",
    "ROSBAG1_MAGIC",
    "SQLITE_MAGIC",
    "PercentHeader",
    "detect_format",
    "ecd_events_file",
    "esim_images_dir",
    "non_regular_kind",
    "parse_percent_header",
]

HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
AEDAT4_MAGIC = b"#!AER-DAT4.0\r\n"
MCAP_MAGIC = b"\x89MCAP0\r\n"
ROSBAG1_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
_VIDEO_SUFFIXES = {".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg", ".wmv"}
_IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm"}
_HDF5_SUFFIXES = {".h5", ".hdf5", ".hdf", ".he5"}
# ECD text: "t x y p" with t a decimal number of seconds; a header/comment line is allowed.
_ECD_LINE = re.compile(rb"^\s*[0-9]+(\.[0-9]*)?([eE][-+]?[0-9]+)?\s+[0-9]+\s+[0-9]+\s+-?[0-9]+\s*$")
_ECD_EVENT_NAMES = ("events.txt", "events_chunk.txt")
#: esim / rpg_vid2e: ``ROOT/imgs`` (vid2e's ``imgs_dirname``) or ``ROOT/images`` beside
#: ``ROOT/timestamps.txt`` (one time in seconds per frame).
ESIM_IMAGE_DIRS = ("images", "imgs")
#: Prophesee headers are a few hundred bytes; detection reads this much of a ``%`` file.
_PERCENT_HEAD = 64 << 10
#: AEDAT versions that exist but that nrtool reads under another reader or not at all.
_AEDAT_READ = ("1.0", "2.0", "3.1", "4.0")


def non_regular_kind(mode: int) -> str | None:
    """Name the kind of a non-regular file (None for a regular file)."""
    if stat.S_ISREG(mode):
        return None
    for test, name in (
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a plain file"  # pragma: no cover - doors, whiteouts


def _refuse_special(path: Path, mode: int) -> None:
    kind = non_regular_kind(mode)
    if kind is not None:
        msg = (
            f"{path}: not a regular file ({kind}); expected a recording file or directory "
            "(copy a stream to a file first)"
        )
        raise ReaderError(msg)


def _head(path: Path, n: int = 512) -> bytes:
    # O_NONBLOCK: should a FIFO replace the file between stat and open, open() returns at
    # once and fstat refuses it, instead of blocking until a writer appears.
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as err:
        msg = f"{path}: cannot read ({err.strerror or err})"
        raise ReaderError(msg) from err
    try:
        _refuse_special(path, os.fstat(fd).st_mode)
        with os.fdopen(fd, "rb", closefd=False) as fh:
            return fh.read(n)
    except OSError as err:
        msg = f"{path}: cannot read ({err.strerror or err})"
        raise ReaderError(msg) from err
    finally:
        os.close(fd)


# ------------------------------------------------------------------ Prophesee % headers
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


def _prophesee_format(p: Path, head: bytes) -> str:
    if len(head) >= 512:
        head = _head(p, _PERCENT_HEAD)
    hdr = parse_percent_header(head)
    if not hdr.lines:
        msg = f"{p}: unrecognised format (a '%' line that is not a Prophesee header)"
        raise ReaderError(msg)
    enc = hdr.encoding()
    if enc in ("evt 2.0", "evt 3.0"):
        return "prophesee-raw"
    if enc is not None:
        label = f"EVT {enc[4:]}" if enc.startswith("evt ") else f"RAW format {enc}"
        msg = (
            f"{p}: Prophesee {label} is not supported (nrtool reads Prophesee RAW EVT 2.0 and "
            "EVT 3.0, and DAT); convert it with Metavision (metavision_file_to_hdf5 or a RAW "
            "EVT 2.0/3.0 export)"
        )
        raise ReaderError(msg)
    if hdr.is_dat() or p.suffix.lower() == ".dat":
        return "prophesee-dat"
    if p.suffix.lower() == ".raw":
        msg = (
            f"{p}: Prophesee RAW header names no event encoding (expected '% evt 2.0', "
            "'% evt 3.0' or '% format EVT3;…')"
        )
        raise ReaderError(msg)
    msg = f"{p}: unrecognised format (a '%' header that is neither Prophesee RAW nor DAT)"
    raise ReaderError(msg)


def _looks_like_video(head: bytes) -> bool:
    # ISO base media (MP4/MOV): 'ftyp' at offset 4; Matroska/WebM: EBML magic; AVI: RIFF....AVI
    return (
        head[4:8] == b"ftyp"
        or head[:4] == b"\x1a\x45\xdf\xa3"
        or (head[:4] == b"RIFF" and head[8:12] == b"AVI ")
        or head[:4] in (b"\x00\x00\x01\xba", b"\x00\x00\x01\xb3")
    )


def _looks_like_ecd_text(head: bytes) -> bool:
    lines = [ln for ln in head.split(b"\n")[:-1] if ln.strip()]  # the last piece may be cut
    if not lines:
        return False
    body = [ln for ln in lines if not ln.lstrip().startswith(b"#")]
    # the first data line decides; later lines are the reader's business (it names bad lines)
    return bool(body) and _ECD_LINE.match(body[0]) is not None


def ecd_events_file(folder: Path) -> Path | None:
    """Return the ECD events file of ``folder`` (``events.txt`` or ``events*.txt``), if any."""
    for name in _ECD_EVENT_NAMES:
        if (folder / name).is_file():
            return folder / name
    cands = sorted(q for q in folder.glob("events*.txt") if q.is_file())
    return cands[0] if cands else None


def esim_images_dir(folder: Path) -> Path | None:
    """Return the image folder of an esim/vid2e sequence root, if ``folder`` is one.

    The layout is ``ROOT/images/*.png`` (or ``ROOT/imgs/``, rpg_vid2e's name) with
    ``ROOT/timestamps.txt`` (or vid2e's ``ROOT/fps.txt``) beside it.
    """
    if not any((folder / n).is_file() for n in ("timestamps.txt", "fps.txt")):
        return None
    for name in ESIM_IMAGE_DIRS:
        sub = folder / name
        if sub.is_dir() and any(
            q.suffix.lower() in _IMAGE_SUFFIXES and q.is_file() for q in sub.iterdir()
        ):
            return sub
    return None


def _is_rosbag2_metadata(path: Path) -> bool:
    try:
        text = path.read_text(errors="replace")[:4096]
    except OSError:
        return False
    return "rosbag2_bagfile_information" in text


def _detect_dir(p: Path) -> str:
    meta = p / "metadata.yaml"
    if meta.is_file() and _is_rosbag2_metadata(meta):
        return "rosbag2"
    files = [q for q in p.iterdir() if q.is_file()]
    if any(q.suffix == ".db3" and _head(q, 16) == SQLITE_MAGIC for q in files):
        return "rosbag2"
    if ecd_events_file(p) is not None or (p / "images.txt").is_file():
        return "ecd"
    h5 = [q for q in files if q.suffix.lower() in _HDF5_SUFFIXES]
    if h5 and all(_head(q, 8) == HDF5_MAGIC for q in h5):
        return "hdf5-sequence"
    if any(q.suffix.lower() in _IMAGE_SUFFIXES for q in files):
        return "image-folder"
    if esim_images_dir(p) is not None:
        return "image-folder"
    mcaps = [q for q in files if _head(q, 8) == MCAP_MAGIC]
    if len(mcaps) == 1:
        return "rosbag2"
    msg = (
        f"{p}: directory with no recognised recording (expected a ROS2 bag with metadata.yaml, "
        "an Event Camera Dataset folder, HDF5 excerpts, image files or an esim/vid2e "
        "images/ + timestamps.txt sequence)"
    )
    raise ReaderError(msg)


def detect_format(path: str | Path) -> str:
    """Return the reader name for ``path``.

    Raises:
        ReaderError: the path does not exist, is empty, or its format is not recognised.
    """
    p = Path(path)
    try:
        mode = p.stat().st_mode  # stat, never open: opening a FIFO would block
    except FileNotFoundError:
        msg = f"{p}: no such file or directory"
        raise ReaderError(msg) from None
    except OSError as err:
        msg = f"{p}: cannot read ({err.strerror or err})"
        raise ReaderError(msg) from err
    if stat.S_ISDIR(mode):
        return _detect_dir(p)
    _refuse_special(p, mode)
    head = _head(p)
    if not head:
        msg = f"{p}: empty file"
        raise ReaderError(msg)
    if head.startswith(AEDAT4_MAGIC):
        return "aedat4"
    if head.startswith(b"#!AER-DAT3"):
        return "aedat3"
    if head.startswith((b"#!AER-DAT2", b"#!AER-DAT1")):
        return "aedat2"
    if head.startswith(b"#!AER-DAT"):
        version = head[9:20].splitlines()[0].decode(errors="replace").strip() if head[9:] else ""
        version = version or "(none)"
        msg = (
            f"{p}: unsupported AEDAT version {version}: AEDAT {version} is not supported "
            f"(nrtool reads AEDAT {', '.join(_AEDAT_READ)})"
        )
        raise ReaderError(msg)
    if head.startswith(ROSBAG1_MAGIC):
        return "rosbag1"
    if head.startswith(b"#ROSBAG"):
        msg = f"{p}: unsupported ROS bag version {head.splitlines()[0].decode(errors='replace')}"
        raise ReaderError(msg)
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(SQLITE_MAGIC):
        return "rosbag2"
    if head.startswith(HDF5_MAGIC):
        return "hdf5"
    if p.name == "metadata.yaml" and _is_rosbag2_metadata(p):
        return "rosbag2"
    if head.startswith(b"%"):
        return _prophesee_format(p, head)
    if head.startswith(b"Event Stream"):
        msg = f"{p}: the Event Stream (.es) format is not supported; convert it to AEDAT 4 or HDF5"
        raise ReaderError(msg)
    if _looks_like_video(head):
        return "video"
    if head.startswith(b"#") and b"AE" in head[:200] and b"data" in head[:200].lower():
        # AEDAT 1.0: a jAER '#' header with no version line ("# This is a raw AE data file")
        return "aedat2"
    if _looks_like_ecd_text(head):
        return "ecd"
    if p.suffix.lower() in _VIDEO_SUFFIXES:
        # containers without a fixed signature (MPEG-TS, ASF, …): OpenCV decides
        return "video"
    msg = f"{p}: unrecognised format (first bytes {head[:8]!r})"
    raise ReaderError(msg)
