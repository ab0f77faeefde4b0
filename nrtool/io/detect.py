"""Format detection: a loop over the readers' sniffers, without importing any reader.

The suffix is only a hint: content decides (``spec/formats.md``). :func:`detect_format`
refuses special files, reads the first :data:`~nrtool.io.sniff.HEAD_BYTES` of a file (a folder
gets ``b""``), then asks

1. the built-in sniffers of :data:`nrtool.io.sniff.BUILTIN_SNIFFERS`, in their order (the
   module doc of :mod:`nrtool.io.sniff` lists what each recognises);
2. the ``sniff(head, path)`` of every reader registered through the ``nrtool.readers``
   entry point (:class:`~nrtool.io.sniff.SniffingReader`), in name order;

and returns the first reader name that says yes. Known formats that nrtool does not read are
named in the error ("Prophesee EVT 2.1 is not supported", "AEDAT 3.0 is not supported") rather
than reported as unrecognised. Only regular files are opened: a FIFO, device or socket is
refused from its ``stat`` (opening a FIFO for reading would block until a writer appears).
"""

from __future__ import annotations

import stat
from pathlib import Path

from nrtool.errors import ReaderError
from nrtool.io.sniff import BUILTIN_SNIFFERS, read_head, refuse_special_file

__all__ = ["detect_format"]


def _refuse_unsupported(path: Path, head: bytes) -> None:
    """Name the known formats that no reader reads (after every reader has had its say)."""
    if head.startswith(b"Event Stream"):
        msg = (
            f"{path}: the Event Stream (.es) format is not supported; convert it to AEDAT 4 or HDF5"
        )
        raise ReaderError(msg)


def _sniff_plugins(head: bytes, path: Path) -> tuple[str | None, list[str]]:
    """The first entry-point reader whose ``sniff`` says yes, and every reader name."""
    # nrtool.io imports this module for detect_format: the registry is looked up at call time
    from nrtool.io import READERS

    names = READERS.names()  # scans the entry points: only reached when no built-in matched
    for name in names:
        if name in BUILTIN_SNIFFERS:
            continue
        sniff = getattr(READERS.get(name), "sniff", None)
        if callable(sniff) and sniff(head, path):
            return name, names
    return None, names


def detect_format(path: str | Path) -> str:
    """Return the reader name (a key of :data:`nrtool.io.READERS`) for ``path``.

    Raises:
        ReaderError: the path does not exist, is empty or a special file, its format is known
            but not supported, or it is not recognised (the message lists the known formats).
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
    is_dir = stat.S_ISDIR(mode)
    if is_dir:
        head = b""
    else:
        refuse_special_file(p, mode)
        head = read_head(p)
        if not head:
            msg = f"{p}: empty file"
            raise ReaderError(msg)
    for name, sniff in BUILTIN_SNIFFERS.items():
        if sniff(head, p):
            return name
    found, names = _sniff_plugins(head, p)
    if found is not None:
        return found
    known = f"known formats: {', '.join(names)}"
    if is_dir:
        msg = (
            f"{p}: directory with no recognised recording (expected a ROS2 bag with "
            "metadata.yaml, an Event Camera Dataset folder, HDF5 excerpts, image files or an "
            f"esim/vid2e images/ + timestamps.txt sequence; {known})"
        )
        raise ReaderError(msg)
    _refuse_unsupported(p, head)
    msg = f"{p}: unrecognised format (first bytes {head[:8]!r}; {known})"
    raise ReaderError(msg)
