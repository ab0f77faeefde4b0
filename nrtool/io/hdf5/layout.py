"""nrtool's HDF5 event format (the interchange format of every stage): names and constants.

Layout (version 1)::

    /events/x  uint16 (n,)   chunked, byte-shuffled and compressed (Blosc-LZ4 by default)
    /events/y  uint16 (n,)
    /events/t  int64  (n,)   µs
    /events/p  uint8  (n,)   1 = ON, 0 = OFF
    /events/ms_to_idx uint64 (m,)  entry k = first index with t - t0 ≥ k ms (DSEC-style index;
                                   left out when it would hold > 8 entries per event)
    /frames/data uint8 (N, H, W[, 3])   optional, with attribute ``color``
    /frames/t    int64 (N,) µs
    root attributes: format = "nrtool-events", format_version = 1, width, height,
        time_unit = "us", producer = "nrtool <version>", source, source_sha256,
        polarity = "1=ON,0=OFF", and (emulated data) method and params_json.

The ``events/{x,y,t,p}`` group is what DSEC-style readers (tonic, dsec tools) expect; t is int64
instead of DSEC's uint32 + ``t_offset`` so that absolute µs timestamps survive (a ``t_offset`` of
0 is written for those readers).

Compression: Blosc with LZ4 and byte shuffling by default (the filter DSEC uses, through the
``hdf5plugin`` package, which nrtool depends on and imports before opening any file). It reads
at over 100 M events/s on one core, about 3.5× gzip's 33 M events/s, for a file about 1.4× the
size of gzip's. ``compression="gzip"`` gives files that any HDF5 tool reads without plugins;
``"lzf"`` and ``"none"`` are also available.

Files are written under a temporary name in the destination folder and renamed when complete,
so an interrupted write never leaves a file that looks complete. The writer hands HDF5 a Python
file object (:class:`_Sink`) instead of a path: the first failed write (a full disk) is kept
there and the rest of the file's writes are dropped, so HDF5 never sees an I/O error — on such
errors the HDF5 library prints one ``Exception ignored`` line per cached object and can crash
while closing — and the writer raises the kept ``OSError``, which
:class:`~nrtool.io.base.EventWriter` turns into one line naming the output.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "CHUNK_EVENTS",
    "COMPRESSIONS",
    "EVENT_COLUMNS",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "MS_INDEX_MAX_PER_EVENT",
    "MS_INDEX_SLACK",
]

FORMAT_NAME = "nrtool-events"
FORMAT_VERSION = 1
CHUNK_EVENTS = 1 << 16  # events per HDF5 chunk: 64 k events ≈ 0.8 MB, a good gzip/seek trade-off
EVENT_COLUMNS: tuple[tuple[str, type[np.generic]], ...] = (
    ("x", np.uint16),
    ("y", np.uint16),
    ("t", np.int64),
    ("p", np.uint8),
)


COMPRESSIONS = ("blosc-lz4", "gzip", "lzf", "none")

#: ``ms_to_idx`` is written only while it has at most this many entries per event (plus
#: :data:`MS_INDEX_SLACK`): 8 × 8 bytes per event at most, so sparse timestamps cannot turn a
#: few events into a huge index; without it readers bisect ``events/t`` (same results).
MS_INDEX_MAX_PER_EVENT = 8
MS_INDEX_SLACK = 1 << 20
