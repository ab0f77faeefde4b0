r"""Content sniffers: one ``sniff(head, path) -> bool`` per built-in reader.

A sniffer answers "is this the reader's format?" from the first bytes of a file (``head``, at
most :data:`HEAD_BYTES`; ``b""`` for a folder) and, where the format needs it, from the folder's
listing or a longer read of the file. It imports no reader dependency (no numpy, h5py, cv2), so
:func:`nrtool.io.detect.detect_format` loads this module and nothing else. A file that is
recognised but unsupported (an unknown AEDAT or ROS bag version, a Prophesee encoding other than
EVT 2.0/3.0) raises :class:`~nrtool.errors.ReaderError` naming what was found.

:data:`BUILTIN_SNIFFERS` lists them in detection order; the first that says yes names the
reader. The order matters where two formats can match the same input:

========================  =============================================================
name                      recognised by
========================  =============================================================
``aedat4``                ``#!AER-DAT4.0`` magic
``aedat4-dv``             the same files (listed after ``aedat4``, so only
                          ``format="aedat4-dv"`` picks it)
``aedat3``                ``#!AER-DAT3.x`` version line
``rosbag1``               ``#ROSBAG V2.0`` magic
``mcap``                  the MCAP magic ``\x89MCAP0\r\n``
``hdf5``                  the HDF5 signature (every layout; :func:`nrtool.io.hdf5.open_hdf5`
                          dispatches on the datasets present)
``rosbag2``               a bare SQLite ``.db3`` file or a ``metadata.yaml``
                          (``rosbag2_bagfile_information``); a directory holding one, or
                          ``.db3`` bag files, or (weakest) a single MCAP file and no other
                          recording layout
``prophesee-raw``         a ``%`` header naming EVT 2.0 or EVT 3.0 (``% evt 3.0``,
                          ``% format EVT3;height=..;width=..``)
``prophesee-dat``         a ``%`` header of a Prophesee DAT file (``% Data file containing``,
                          ``% Version``, or a ``.dat`` suffix)
``aedat2``                ``#!AER-DAT2.0`` / ``#!AER-DAT1.0`` version line, or a jAER
                          ``#`` header without version line (AEDAT 1.0)
``ecd``                   Event Camera Dataset text: lines ``t x y p``; a folder with
                          ``events*.txt`` / ``images.txt``
``hdf5-sequence``         a directory of HDF5 window excerpts (MVSEC excerpt layout)
``image-folder``          a directory of image files, or the esim/vid2e layout: a folder
                          holding ``images/`` (or ``imgs/``) and ``timestamps.txt``
``video``                 ISO-BMFF/Matroska/AVI/MPEG magic, or (failing all else) a video
                          suffix: containers without a fixed signature (MPEG-TS, ASF, …)
========================  =============================================================

Every magic is a byte prefix that no other format starts with, so the order among them does
not matter; what matters is that the loose rules (a jAER ``#`` comment header, ECD text, a
video suffix, a lone MCAP file in a folder) come after the magics they could shadow.
"""

from __future__ import annotations

import os
import re
import stat
from collections.abc import Callable
from pathlib import Path
from typing import Protocol, TypeVar, runtime_checkable

from nrtool.errors import ReaderError
from nrtool.io.prophesee.header import parse_percent_header

__all__ = [
    "AEDAT4_MAGIC",
    "BUILTIN_SNIFFERS",
    "ESIM_IMAGE_DIRS",
    "HDF5_MAGIC",
    "HEAD_BYTES",
    "IMAGE_SUFFIXES",
    "MCAP_MAGIC",
    "ROSBAG1_MAGIC",
    "SQLITE_MAGIC",
    "Sniffer",
    "SniffingReader",
    "ecd_events_file",
    "esim_images_dir",
    "non_regular_kind",
    "read_head",
    "refuse_special_file",
    "sniff_aedat2",
    "sniff_aedat3",
    "sniff_aedat4",
    "sniff_aedat4_dv",
    "sniff_ecd",
    "sniff_hdf5",
    "sniff_hdf5_sequence",
    "sniff_image_folder",
    "sniff_mcap",
    "sniff_prophesee_dat",
    "sniff_prophesee_raw",
    "sniff_rosbag1",
    "sniff_rosbag2",
    "sniff_video",
    "with_sniff",
]

HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
AEDAT4_MAGIC = b"#!AER-DAT4.0\r\n"
MCAP_MAGIC = b"\x89MCAP0\r\n"
ROSBAG1_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
#: bytes of a file that detection reads and hands to every sniffer
HEAD_BYTES = 512
#: Prophesee headers are a few hundred bytes; their sniffers read this much of a ``%`` file.
PERCENT_HEAD_BYTES = 64 << 10
VIDEO_SUFFIXES = frozenset(
    {".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg", ".wmv"}
)
IMAGE_SUFFIXES = frozenset(
    {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm"}
)
HDF5_SUFFIXES = frozenset({".h5", ".hdf5", ".hdf", ".he5"})
#: esim / rpg_vid2e: ``ROOT/imgs`` (vid2e's ``imgs_dirname``) or ``ROOT/images`` beside
#: ``ROOT/timestamps.txt`` (one time in seconds per frame).
ESIM_IMAGE_DIRS = ("images", "imgs")
# ECD text: "t x y p" with t a decimal number of seconds; a header/comment line is allowed.
_ECD_LINE = re.compile(rb"^\s*[0-9]+(\.[0-9]*)?([eE][-+]?[0-9]+)?\s+[0-9]+\s+[0-9]+\s+-?[0-9]+\s*$")
_ECD_EVENT_NAMES = ("events.txt", "events_chunk.txt")
#: AEDAT versions that exist but that nrtool reads under another reader or not at all.
_AEDAT_READ = ("1.0", "2.0", "3.1", "4.0")

#: ``(head, path) -> bool``: ``head`` is the first :data:`HEAD_BYTES` of a file, ``b""`` for a
#: folder.
Sniffer = Callable[[bytes, Path], bool]
_R = TypeVar("_R")


@runtime_checkable
class SniffingReader(Protocol):
    """A reader (``path -> Recording``) that can recognise its own format.

    Entry-point readers with a ``sniff`` attribute take part in
    :func:`~nrtool.io.detect.detect_format`, after every built-in.
    """

    @staticmethod
    def sniff(head: bytes, path: Path) -> bool:
        """True when ``path`` (first bytes ``head``; ``b""`` for a folder) is this format."""
        ...  # pragma: no cover - protocol


def with_sniff(sniffer: Sniffer) -> Callable[[_R], _R]:
    """Decorate a reader class or function to carry ``sniffer`` as its ``sniff`` attribute.

    On a class the attribute is a ``staticmethod``, so ``Reader.sniff is sniffer``.
    """

    def deco(reader: _R) -> _R:
        value = staticmethod(sniffer) if isinstance(reader, type) else sniffer
        setattr(reader, "sniff", value)  # noqa: B010 - any reader object, declared or not
        return reader

    return deco


# ------------------------------------------------------------------ reading a head safely
def non_regular_kind(mode: int) -> str | None:
    """Name the kind of a non-regular file from its ``st_mode`` (None for a regular file)."""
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


def refuse_special_file(path: Path, mode: int) -> None:
    """Raise ReaderError when ``mode`` (``st_mode`` of ``path``) is not a regular file."""
    kind = non_regular_kind(mode)
    if kind is not None:
        msg = (
            f"{path}: not a regular file ({kind}); expected a recording file or directory "
            "(copy a stream to a file first)"
        )
        raise ReaderError(msg)


def read_head(path: Path, n: int = HEAD_BYTES) -> bytes:
    """Return the first ``n`` bytes of the regular file ``path`` (fewer if it is shorter).

    Raises:
        ReaderError: ``path`` cannot be opened, or is a FIFO/device/socket.
    """
    # O_NONBLOCK: should a FIFO replace the file between stat and open, open() returns at
    # once and fstat refuses it, instead of blocking until a writer appears.
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as err:
        msg = f"{path}: cannot read ({err.strerror or err})"
        raise ReaderError(msg) from err
    try:
        refuse_special_file(path, os.fstat(fd).st_mode)
        with os.fdopen(fd, "rb", closefd=False) as fh:
            return fh.read(n)
    except OSError as err:
        msg = f"{path}: cannot read ({err.strerror or err})"
        raise ReaderError(msg) from err
    finally:
        os.close(fd)


# ------------------------------------------------------------------ folder layouts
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
            q.suffix.lower() in IMAGE_SUFFIXES and q.is_file() for q in sub.iterdir()
        ):
            return sub
    return None


def _files(folder: Path) -> list[Path]:
    return [q for q in folder.iterdir() if q.is_file()]


def _is_rosbag2_metadata(path: Path) -> bool:
    try:
        text = path.read_text(errors="replace")[:4096]
    except OSError:
        return False
    return "rosbag2_bagfile_information" in text


# ------------------------------------------------------------------ AEDAT
def sniff_aedat4(head: bytes, path: Path) -> bool:
    """AEDAT 4.0: the ``#!AER-DAT4.0`` magic."""
    return head.startswith(AEDAT4_MAGIC)


def sniff_aedat4_dv(head: bytes, path: Path) -> bool:
    """AEDAT 4.0 through dv-processing: the same files as :func:`sniff_aedat4`."""
    return sniff_aedat4(head, path)


def sniff_aedat3(head: bytes, path: Path) -> bool:
    """AEDAT 3.x: a ``#!AER-DAT3`` version line (the reader refuses 3.0)."""
    return head.startswith(b"#!AER-DAT3")


def sniff_aedat2(head: bytes, path: Path) -> bool:
    """AEDAT 2.0/1.0: a ``#!AER-DAT2``/``#!AER-DAT1`` line, or a jAER ``#`` header without one.

    Raises:
        ReaderError: a ``#!AER-DAT`` version line of a version nrtool does not read.
    """
    if head.startswith((b"#!AER-DAT2", b"#!AER-DAT1")):
        return True
    if head.startswith(b"#!AER-DAT"):
        version = head[9:20].splitlines()[0].decode(errors="replace").strip() if head[9:] else ""
        version = version or "(none)"
        msg = (
            f"{path}: unsupported AEDAT version {version}: AEDAT {version} is not supported "
            f"(nrtool reads AEDAT {', '.join(_AEDAT_READ)})"
        )
        raise ReaderError(msg)
    # AEDAT 1.0: a jAER '#' header with no version line ("# This is a raw AE data file")
    return head.startswith(b"#") and b"AE" in head[:200] and b"data" in head[:200].lower()


# ------------------------------------------------------------------ ROS bags, MCAP
def sniff_rosbag1(head: bytes, path: Path) -> bool:
    """ROS 1 bag: the ``#ROSBAG V2.0`` magic.

    Raises:
        ReaderError: a ``#ROSBAG`` line of another version.
    """
    if head.startswith(ROSBAG1_MAGIC):
        return True
    if head.startswith(b"#ROSBAG"):
        msg = f"{path}: unsupported ROS bag version {head.splitlines()[0].decode(errors='replace')}"
        raise ReaderError(msg)
    return False


def sniff_mcap(head: bytes, path: Path) -> bool:
    r"""A single MCAP file: the ``\x89MCAP0\r\n`` magic."""
    return head.startswith(MCAP_MAGIC)


def sniff_rosbag2(head: bytes, path: Path) -> bool:
    """ROS 2 bag: a SQLite ``.db3`` file, a ``metadata.yaml``, or a bag directory.

    A directory is a bag when it holds a rosbag2 ``metadata.yaml`` or a SQLite ``.db3`` file;
    failing those, when it holds exactly one MCAP file and no other recording layout (ECD,
    HDF5 excerpts, images), which would otherwise win.
    """
    if head:
        return head.startswith(SQLITE_MAGIC) or (
            path.name == "metadata.yaml" and _is_rosbag2_metadata(path)
        )
    if not path.is_dir():
        return False
    meta = path / "metadata.yaml"
    if meta.is_file() and _is_rosbag2_metadata(meta):
        return True
    files = _files(path)
    if any(q.suffix == ".db3" and read_head(q, 16) == SQLITE_MAGIC for q in files):
        return True
    if sum(read_head(q, 8) == MCAP_MAGIC for q in files) != 1:
        return False
    return not (
        sniff_ecd(head, path) or sniff_hdf5_sequence(head, path) or sniff_image_folder(head, path)
    )


# ------------------------------------------------------------------ HDF5
def sniff_hdf5(head: bytes, path: Path) -> bool:
    """An HDF5 file (any layout): the HDF5 signature."""
    return head.startswith(HDF5_MAGIC)


def sniff_hdf5_sequence(head: bytes, path: Path) -> bool:
    """A directory of HDF5 excerpts: ``.h5``/``.hdf5`` files, every one with the signature."""
    if head or not path.is_dir():
        return False
    h5 = [q for q in _files(path) if q.suffix.lower() in HDF5_SUFFIXES]
    return bool(h5) and all(read_head(q, 8) == HDF5_MAGIC for q in h5)


# ------------------------------------------------------------------ Prophesee
def _percent_header_encoding(head: bytes, path: Path) -> tuple[str | None, bool] | None:
    """``(encoding, is_dat)`` of a ``%`` header, or None when ``head`` holds no such header."""
    if not head.startswith(b"%"):
        return None
    if len(head) >= HEAD_BYTES:
        head = read_head(path, PERCENT_HEAD_BYTES)
    hdr = parse_percent_header(head)
    if not hdr.lines:
        return None
    return hdr.encoding(), hdr.is_dat()


def sniff_prophesee_raw(head: bytes, path: Path) -> bool:
    """Prophesee RAW: a ``%`` header naming EVT 2.0 or EVT 3.0.

    Raises:
        ReaderError: the header names another encoding (EVT 2.1, EVT 4.0, HISTO3D, …), or a
            ``.raw`` file's header names none.
    """
    found = _percent_header_encoding(head, path)
    if found is None:
        return False
    enc, is_dat = found
    if enc in ("evt 2.0", "evt 3.0"):
        return True
    if enc is not None:
        label = f"EVT {enc[4:]}" if enc.startswith("evt ") else f"RAW format {enc}"
        msg = (
            f"{path}: Prophesee {label} is not supported (nrtool reads Prophesee RAW EVT 2.0 "
            "and EVT 3.0, and DAT); convert it with Metavision (metavision_file_to_hdf5 or a "
            "RAW EVT 2.0/3.0 export)"
        )
        raise ReaderError(msg)
    if path.suffix.lower() == ".raw" and not is_dat:
        msg = (
            f"{path}: Prophesee RAW header names no event encoding (expected '% evt 2.0', "
            "'% evt 3.0' or '% format EVT3;…')"
        )
        raise ReaderError(msg)
    return False


def sniff_prophesee_dat(head: bytes, path: Path) -> bool:
    """Prophesee DAT: a ``%`` header with no event encoding that is a DAT header or a ``.dat``."""
    found = _percent_header_encoding(head, path)
    if found is None:
        return False
    enc, is_dat = found
    return enc is None and (is_dat or path.suffix.lower() == ".dat")


# ------------------------------------------------------------------ text, images, video
def sniff_ecd(head: bytes, path: Path) -> bool:
    """Event Camera Dataset: ``t x y p`` text, or a folder with ``events*.txt``/``images.txt``.

    In a file, the first line that is not a ``#`` comment decides; later lines are the
    reader's business (it names bad lines).
    """
    if not head:
        return path.is_dir() and (
            ecd_events_file(path) is not None or (path / "images.txt").is_file()
        )
    lines = [ln for ln in head.split(b"\n")[:-1] if ln.strip()]  # the last piece may be cut
    body = [ln for ln in lines if not ln.lstrip().startswith(b"#")]
    return bool(body) and _ECD_LINE.match(body[0]) is not None


def sniff_image_folder(head: bytes, path: Path) -> bool:
    """A directory of image files, or an esim/vid2e root (``images/`` + ``timestamps.txt``)."""
    if head or not path.is_dir():
        return False
    if any(q.suffix.lower() in IMAGE_SUFFIXES for q in _files(path)):
        return True
    return esim_images_dir(path) is not None


def sniff_video(head: bytes, path: Path) -> bool:
    """A video file: ISO-BMFF/Matroska/AVI/MPEG-PS magic, or else a video suffix.

    The suffix rule catches containers without a fixed signature (MPEG-TS, ASF, …); OpenCV
    decides when the file is opened.
    """
    if not head:
        return False
    # ISO base media (MP4/MOV): 'ftyp' at offset 4; Matroska/WebM: EBML magic; AVI: RIFF....AVI
    return (
        head[4:8] == b"ftyp"
        or head[:4] == b"\x1a\x45\xdf\xa3"
        or (head[:4] == b"RIFF" and head[8:12] == b"AVI ")
        or head[:4] in (b"\x00\x00\x01\xba", b"\x00\x00\x01\xb3")
        or path.suffix.lower() in VIDEO_SUFFIXES
    )


#: Built-in reader name → sniffer, in detection order (first match wins; see the module doc).
BUILTIN_SNIFFERS: dict[str, Sniffer] = {
    "aedat4": sniff_aedat4,
    "aedat4-dv": sniff_aedat4_dv,
    "aedat3": sniff_aedat3,
    "rosbag1": sniff_rosbag1,
    "mcap": sniff_mcap,
    "hdf5": sniff_hdf5,
    "rosbag2": sniff_rosbag2,
    "prophesee-raw": sniff_prophesee_raw,
    "prophesee-dat": sniff_prophesee_dat,
    "aedat2": sniff_aedat2,
    "ecd": sniff_ecd,
    "hdf5-sequence": sniff_hdf5_sequence,
    "image-folder": sniff_image_folder,
    "video": sniff_video,
}
