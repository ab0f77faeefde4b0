"""AEDAT readers (1.0/2.0 jAER, 3.1 cAER, 4.0 DV) and writers (AEDAT 4, AEDAT 2), ``formats.md``.

All readers are numpy-vectorised over the file's records and read in bounded blocks; none has a
per-event Python loop. Conventions at the boundary (``formats.md`` §0): int64 µs, top-left
origin, polarity 1 = ON.

One module per job:

- :mod:`~nrtool.io.aedat.header`: the ``#`` text header (AEDAT 1/2/3.1), chip → sensor size,
  the AEDAT 4 infoNode XML (parsed and built);
- :mod:`~nrtool.io.aedat.v2` (reader) and :mod:`~nrtool.io.aedat.v2_write` (test-file writer):
  AEDAT 1.0 / 2.0 (§1–2);
- :mod:`~nrtool.io.aedat.v3`: AEDAT 3.1 (§3);
- :mod:`~nrtool.io.aedat.flatbuffers`: AEDAT 4's FlatBuffers, read and written by hand;
- :mod:`~nrtool.io.aedat.compression`: LZ4/ZSTD packet bodies, with the decompression cap;
- :mod:`~nrtool.io.aedat.v4_container`: the AEDAT 4 IOHeader and packet index;
- :mod:`~nrtool.io.aedat.v4_read`, :mod:`~nrtool.io.aedat.v4_write`: the AEDAT 4 reader and
  writer; :mod:`~nrtool.io.aedat.v4_dv`: the dv-processing reference reader (``aedat4-dv``).

**Frame timestamps** (``formats.md`` §4 pitfall): nrtool stamps every APS frame with its
**start of exposure** — AEDAT 4 ``timestampStartOfExposure`` when the file has it (this equals
dv-processing's ``Frame.timestamp``), else the ``timestamp`` field; AEDAT 3.1
``ts_startexposure``; AEDAT 2 the last reset read (global shutter).
"""

from __future__ import annotations

from nrtool.io.aedat.compression import A4_MAX_PACKET_BYTES
from nrtool.io.aedat.flatbuffers import AEDAT4_EVENT_DTYPE
from nrtool.io.aedat.header import AedatHeader, parse_text_header
from nrtool.io.aedat.v2 import Aedat2Recording
from nrtool.io.aedat.v2_write import write_aedat2
from nrtool.io.aedat.v3 import Aedat3Recording
from nrtool.io.aedat.v4_dv import Aedat4DvRecording
from nrtool.io.aedat.v4_read import Aedat4Recording
from nrtool.io.aedat.v4_write import Aedat4Writer

__all__ = [
    "A4_MAX_PACKET_BYTES",
    "AEDAT4_EVENT_DTYPE",
    "Aedat2Recording",
    "Aedat3Recording",
    "Aedat4DvRecording",
    "Aedat4Recording",
    "Aedat4Writer",
    "AedatHeader",
    "parse_text_header",
    "write_aedat2",
]
