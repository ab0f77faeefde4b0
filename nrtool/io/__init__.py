"""Recordings in, nrtool's HDF5 out: :func:`open_recording` detects the format and opens it.

Readers are registered lazily by name in :data:`READERS`; third-party readers join through the
``nrtool.readers`` entry-point group. Each reader is a callable ``path -> Recording``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from nrtool.core.registry import Registry
from nrtool.io.base import Recording, StreamInfo, StreamKind
from nrtool.io.detect import detect_format

__all__ = ["READERS", "Recording", "StreamInfo", "StreamKind", "detect_format", "open_recording"]

READERS: Registry[Callable[[Path], Recording]] = Registry("reader", group="nrtool.readers")
READERS.register_lazy("hdf5", "nrtool.io.hdf5:open_hdf5")
READERS.register_lazy("video", "nrtool.io.video:VideoRecording")
READERS.register_lazy("image-folder", "nrtool.io.video:ImageFolderRecording")


def open_recording(path: str | Path, format: str | None = None) -> Recording:  # noqa: A002
    """Open any supported recording.

    Args:
        path: a file or directory.
        format: a reader name from :data:`READERS` to skip detection.

    Raises:
        ReaderError: unreadable or unrecognised input (the message names the file).
        UnknownPluginError: ``format`` is not a reader name.
    """
    p = Path(path)
    name = format or detect_format(p)
    return READERS.get(name)(p)
