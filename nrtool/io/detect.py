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
``image-folder``          a directory of image files
========================  =============================================================
"""

from __future__ import annotations

import re
from pathlib import Path

from nrtool.errors import ReaderError

__all__ = [
    "AEDAT4_MAGIC",
    "HDF5_MAGIC",
    "MCAP_MAGIC",
    "ROSBAG1_MAGIC",
    "SQLITE_MAGIC",
    "detect_format",
    "ecd_events_file",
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


def _head(path: Path, n: int = 512) -> bytes:
    try:
        with path.open("rb") as fh:
            return fh.read(n)
    except OSError as err:
        msg = f"{path}: cannot read ({err.strerror or err})"
        raise ReaderError(msg) from err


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
    mcaps = [q for q in files if _head(q, 8) == MCAP_MAGIC]
    if len(mcaps) == 1:
        return "rosbag2"
    msg = (
        f"{p}: directory with no recognised recording (expected a ROS2 bag with metadata.yaml, "
        "an Event Camera Dataset folder, HDF5 excerpts or image files)"
    )
    raise ReaderError(msg)


def detect_format(path: str | Path) -> str:
    """Return the reader name for ``path``.

    Raises:
        ReaderError: the path does not exist, is empty, or its format is not recognised.
    """
    p = Path(path)
    if not p.exists():
        msg = f"{p}: no such file or directory"
        raise ReaderError(msg)
    if p.is_dir():
        return _detect_dir(p)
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
        msg = f"{p}: unsupported AEDAT version {head[:14].splitlines()[0].decode(errors='replace')}"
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
