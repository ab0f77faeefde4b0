"""HDF5: nrtool's event format (read and write) and the foreign layouts nrtool reads.

- :mod:`~nrtool.io.hdf5.layout`: nrtool's layout (datasets, attributes, compressions);
- :mod:`~nrtool.io.hdf5.writer`: :class:`Hdf5EventWriter`, :func:`write_events_h5`,
  :func:`create_h5` (atomic, full-disk safe);
- :mod:`~nrtool.io.hdf5.reader`: :class:`NrtoolHdf5Recording`, :func:`read_events_h5`, and
  :func:`open_hdf5`, the ``hdf5`` reader, which dispatches on the datasets present;
- :mod:`~nrtool.io.hdf5.foreign`: DSEC, v2e, event_utils, MVSEC and plain ``(N, 4)`` tables;
- :mod:`~nrtool.io.hdf5.sequence`: a folder of MVSEC window excerpts (``hdf5-sequence``);
- :mod:`~nrtool.io.hdf5.checks`: the defensive checks every reader applies.

The package's public API is re-exported here (this is where the other stages import it from).
"""

from nrtool.io.hdf5.foreign import ForeignHdf5Recording
from nrtool.io.hdf5.layout import COMPRESSIONS, FORMAT_NAME, FORMAT_VERSION
from nrtool.io.hdf5.reader import (
    NrtoolHdf5Recording,
    frames_chunks,
    is_nrtool_hdf5,
    open_hdf5,
    read_events_h5,
    read_h5_group,
)
from nrtool.io.hdf5.sequence import MvsecSequenceRecording
from nrtool.io.hdf5.writer import Hdf5EventWriter, create_h5, write_events_h5

__all__ = [
    "COMPRESSIONS",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "ForeignHdf5Recording",
    "Hdf5EventWriter",
    "MvsecSequenceRecording",
    "NrtoolHdf5Recording",
    "create_h5",
    "frames_chunks",
    "is_nrtool_hdf5",
    "open_hdf5",
    "read_events_h5",
    "read_h5_group",
    "write_events_h5",
]
