"""Defensive checks on HDF5 input: links, dataset shapes and sizes, attributes, damaged reads.

Every HDF5 reader of nrtool goes through these before reading data, so a hostile or damaged
file is one :class:`~nrtool.errors.ReaderError` naming it rather than a crash, a hang or an
allocation of what a tiny compressed file declares. ``hdf5plugin`` is imported here, before
any file is opened, so its filters (Blosc, Blosc2, Zstd, LZ4, bitshuffle, …) are available.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import hdf5plugin  # noqa: F401 - registers the Blosc/Zstd/LZ4 filters DSEC files use
import numpy as np
from numpy.typing import NDArray

from nrtool.errors import ReaderError

__all__ = [
    "MAX_COMPRESSION_RATIO",
    "check_dataset",
    "check_links",
    "damaged_data",
    "int_attr",
    "read_slice",
]

#: Largest ratio of declared to stored bytes a dataset may show. Measured on constant data in
#: 64 k-element chunks: gzip ≈ 990:1, Blosc-LZ4 ≈ 240:1, LZF ≈ 88:1; twice gzip's ratio leaves
#: room for real files and still bounds what a small file can make a reader stream.
MAX_COMPRESSION_RATIO = 2048
#: Declared bytes always allowed on top of the ratio bound (tiny datasets, headers).
_SLACK_BYTES = 1 << 20


def read_slice(ds: Any, sl: Any, path: Path) -> NDArray[Any]:
    """Read ``ds[sl]`` as an array; a damaged read is one ReaderError naming ``path``."""
    with damaged_data(path, f"{ds.name}[{sl}]"):
        return np.asarray(ds[sl])


#: HDF5's words for a filter that is not installed (as opposed to one that fails on bad data)
_MISSING_FILTER = ("can't open directory", "not registered", "required filter", "plugin")


@contextlib.contextmanager
def damaged_data(path: Path, what: str) -> Iterator[None]:
    """Turn an HDF5 read failure inside the block into one :class:`ReaderError` line.

    h5py raises ``OSError`` for unreadable data (damaged compressed chunks: "filter returned
    failure during read", bad B-tree signatures) and ``RuntimeError`` for damaged metadata
    (object headers, link tables); neither names the file. A filter that is not installed gets
    its own message, because its fix is an installation, not a new file.

    Args:
        path: the input file, for the message.
        what: what was being read (``"events 0..65536"``, ``"frames/t"``).
    """
    try:
        yield
    except (OSError, RuntimeError) as err:
        text = str(err).strip()
        first = text.splitlines()[0] if text else type(err).__name__
        if any(m in text.lower() for m in _MISSING_FILTER):
            msg = (
                f"{path}: {what} uses an HDF5 compression filter that is not available to this "
                "HDF5 installation (reinstall nrtool to restore hdf5plugin)"
            )
        else:
            msg = f"{path}: cannot read {what}: damaged HDF5 data ({first})"
        raise ReaderError(msg) from err


def check_links(h5: Any, path: Path) -> None:
    """Refuse HDF5 external links anywhere in an open file.

    An external link makes HDF5 open another file named inside this one; reading it would
    copy another local file's data into nrtool's outputs. Datasets with external storage or
    virtual (VDS) layouts are refused by :func:`check_dataset`.

    Raises:
        ReaderError: naming the file and the link.
    """
    found: list[tuple[str, Any]] = []

    def visit(name: str, link: Any) -> bool | None:
        # an exception raised inside h5py's visitor is mangled; stop and raise outside
        if isinstance(link, h5py.ExternalLink):
            found.append((name, link))
            return True
        return None

    with damaged_data(path, "the link table"):
        h5.visititems_links(visit)
    if found:
        name, link = found[0]
        msg = (
            f"{path}: /{name} is an external link to {link.filename}:{link.path}; "
            "nrtool does not follow links out of an input file"
        )
        raise ReaderError(msg)


def check_dataset(
    ds: Any, path: Path, *, ndim: tuple[int, ...] | None = None, kinds: str = "uifb"
) -> Any:
    """Check one dataset before reading it; return it.

    Refuses what is not a dataset, external storage and virtual datasets (both read bytes
    from other files), a rank or dtype kind other than expected, and a declared size the file
    cannot hold: a chunk never written (it reads as the fill value) or more than
    :data:`MAX_COMPRESSION_RATIO` times the bytes stored.

    Args:
        ds: the h5py object.
        path: the file, for messages.
        ndim: accepted ranks, or None for any.
        kinds: accepted numpy dtype kinds (``"u"`` unsigned, ``"i"`` signed, ``"f"`` float,
            ``"b"`` bool).

    Raises:
        ReaderError: naming the file and the dataset.
    """
    if not isinstance(ds, h5py.Dataset):
        msg = f"{path}: {getattr(ds, 'name', ds)} is not a dataset"
        raise ReaderError(msg)
    name = ds.name
    if ds.is_virtual:
        msg = f"{path}: dataset {name} is a virtual dataset (its data lives in other files)"
        raise ReaderError(msg)
    if ds.external:
        files = ", ".join(sorted({str(e[0]) for e in ds.external}))
        msg = f"{path}: dataset {name} uses HDF5 external storage ({files}); refused"
        raise ReaderError(msg)
    if ndim is not None and ds.ndim not in ndim:
        want = " or ".join(f"{k}-D" for k in ndim)
        msg = f"{path}: dataset {name} has shape {ds.shape}, expected {want}"
        raise ReaderError(msg)
    if ds.dtype.kind not in kinds:
        msg = f"{path}: dataset {name} has dtype {ds.dtype}, expected a numeric column"
        raise ReaderError(msg)
    declared = int(np.prod(ds.shape, dtype=object)) * int(ds.dtype.itemsize)
    if declared == 0:
        return ds
    with damaged_data(path, f"the storage of dataset {name}"):
        stored = int(ds.id.get_storage_size())
        have = int(ds.id.get_num_chunks()) if ds.chunks is not None else 0
    if ds.chunks is not None:
        need = 1
        for size, c in zip(ds.shape, ds.chunks, strict=True):
            need *= -(-int(size) // int(c))
        if have < need:
            msg = (
                f"{path}: dataset {name} declares {ds.shape[0]} rows but only {have} of its "
                f"{need} chunks are written (damaged or crafted file)"
            )
            raise ReaderError(msg)
    elif stored < declared:
        msg = (
            f"{path}: dataset {name} declares {ds.shape[0]} rows ({declared} bytes) but stores "
            f"{stored} bytes (damaged or crafted file)"
        )
        raise ReaderError(msg)
    if declared > MAX_COMPRESSION_RATIO * stored + _SLACK_BYTES:
        msg = (
            f"{path}: dataset {name} declares {ds.shape[0]} rows ({declared} bytes) in "
            f"{stored} stored bytes, more than {MAX_COMPRESSION_RATIO}:1 compression "
            "(damaged or crafted file)"
        )
        raise ReaderError(msg)
    return ds


def int_attr(obj: Any, name: str, path: Path, lo: int, hi: int, default: int | None = None) -> int:
    """An integer attribute within ``[lo, hi]``.

    Raises:
        ReaderError: missing (without ``default``), not an integer, or out of range; the
            message names the file and the attribute.
    """
    if name not in obj.attrs:
        if default is not None:
            return default
        msg = f"{path}: missing attribute {name!r}"
        raise ReaderError(msg)
    raw = obj.attrs[name]
    v = np.asarray(raw)
    if v.shape != () or v.dtype.kind not in "ui":
        msg = f"{path}: attribute {name!r} is {raw!r}, expected an integer"
        raise ReaderError(msg)
    val = int(v)
    if not lo <= val <= hi:
        msg = f"{path}: attribute {name!r} is {val}, expected {lo}..{hi}"
        raise ReaderError(msg)
    return val
