"""Format detection from magic bytes and structure, without importing reader dependencies.

The suffix is only a hint: content decides. Returns the registry name of the reader.
"""

from __future__ import annotations

from pathlib import Path

from nrtool.errors import ReaderError

__all__ = ["HDF5_MAGIC", "detect_format"]

HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
_VIDEO_SUFFIXES = {".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg", ".wmv"}
_IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp"}


def _head(path: Path, n: int = 64) -> bytes:
    with path.open("rb") as fh:
        return fh.read(n)


def _looks_like_video(head: bytes) -> bool:
    # ISO base media (MP4/MOV): 'ftyp' at offset 4; Matroska/WebM: EBML magic; AVI: RIFF....AVI
    return (
        head[4:8] == b"ftyp"
        or head[:4] == b"\x1a\x45\xdf\xa3"
        or (head[:4] == b"RIFF" and head[8:12] == b"AVI ")
        or head[:4] in (b"\x00\x00\x01\xba", b"\x00\x00\x01\xb3")
    )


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
        images = [q for q in p.iterdir() if q.suffix.lower() in _IMAGE_SUFFIXES]
        if images:
            return "image-folder"
        msg = f"{p}: directory with no recognised recording (expected image files)"
        raise ReaderError(msg)
    head = _head(p)
    if not head:
        msg = f"{p}: empty file"
        raise ReaderError(msg)
    if head.startswith(HDF5_MAGIC):
        return "hdf5"
    if _looks_like_video(head) or p.suffix.lower() in _VIDEO_SUFFIXES:
        return "video"
    msg = f"{p}: unrecognised format (first bytes {head[:8]!r})"
    raise ReaderError(msg)
