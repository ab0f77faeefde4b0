"""Recordings in, nrtool's HDF5 out: :func:`open_recording` detects the format and opens it.

Importing this package loads the registry and format detection only (no numpy, no reader
dependency); :class:`Recording`, :class:`StreamInfo`, :class:`ReaderWarning` … are resolved on
first access.

Readers are registered lazily by name in :data:`READERS`; third-party readers join through the
``nrtool.readers`` entry-point group. Each reader is a callable ``path -> Recording``. Format
names are those returned by :func:`detect_format` (see :mod:`nrtool.io.detect`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from nrtool.core.registry import Registry
from nrtool.io.detect import detect_format

if TYPE_CHECKING:
    from nrtool.io._chunks import ReaderWarning
    from nrtool.io.base import Recording, StreamInfo, StreamKind

__all__ = [
    "READERS",
    "ReaderWarning",
    "Recording",
    "StreamInfo",
    "StreamKind",
    "detect_format",
    "open_recording",
]

READERS: Registry[Callable[[Path], Recording]] = Registry("reader", group="nrtool.readers")
READERS.register_lazy("hdf5", "nrtool.io.hdf5.reader:open_hdf5")
READERS.register_lazy("hdf5-sequence", "nrtool.io.hdf5.sequence:MvsecSequenceRecording")
READERS.register_lazy("video", "nrtool.io.video:VideoRecording")
READERS.register_lazy("image-folder", "nrtool.io.video:ImageFolderRecording")
READERS.register_lazy("aedat2", "nrtool.io.aedat:Aedat2Recording")
READERS.register_lazy("aedat3", "nrtool.io.aedat:Aedat3Recording")
READERS.register_lazy("aedat4", "nrtool.io.aedat:Aedat4Recording")
READERS.register_lazy("aedat4-dv", "nrtool.io.aedat:Aedat4DvRecording")
READERS.register_lazy("ecd", "nrtool.io.ecd:EcdRecording")
READERS.register_lazy("rosbag1", "nrtool.io.ros.rosbag:open_rosbag1")
READERS.register_lazy("rosbag2", "nrtool.io.ros.rosbag:open_rosbag2")
READERS.register_lazy("mcap", "nrtool.io.ros.mcap:McapRecording")
READERS.register_lazy("prophesee-raw", "nrtool.io.prophesee.raw:PropheseeRawRecording")
READERS.register_lazy("prophesee-dat", "nrtool.io.prophesee.dat:PropheseeDatRecording")


if not TYPE_CHECKING:  # mypy sees the imports above, not a catch-all __getattr__
    from nrtool.core._lazy import lazy_exports

    # names re-exported lazily: nrtool.io.detect and the registry load without numpy
    __getattr__, __dir__ = lazy_exports(
        __name__,
        {
            "ReaderWarning": "nrtool.io._chunks",
            "Recording": "nrtool.io.base",
            "StreamInfo": "nrtool.io.base",
            "StreamKind": "nrtool.io.base",
        },
    )
    del lazy_exports


def open_recording(path: str | Path, format: str | None = None) -> Recording:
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
