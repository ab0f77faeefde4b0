"""Prophesee DAT files of CD events, streamed with bounded memory.

**DAT** (Prophesee "DAT File Format"): ``%`` header lines (``% Version 2``, ``% Width 640``,
``% Height 480``), then one byte of event type (0x00 Event2d, 0x0C EventCD; 0x0E external
triggers is refused) and one byte of event size (8), then 8-byte records: uint32 t µs and a
uint32 with x in bits 13..0, y in bits 27..14 and the polarity in bits 31..28 (> 0 is ON).
The uint32 time is unwrapped (+2³² after a backward jump of more than 2³¹ µs). Decoded with
numpy, block by block.
"""

from __future__ import annotations

from collections.abc import Generator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.errors import ReaderError
from nrtool.io.evt import I64, U8, U16
from nrtool.io.prophesee.recording import Fill, PropheseeRecording
from nrtool.io.sniff import sniff_prophesee_dat, with_sniff

__all__ = ["DAT_MAX_SIDE", "PropheseeDatRecording"]

DAT_MAX_SIDE = 16384  # 14-bit addresses

_DAT_RECORD = np.dtype([("t", "<u4"), ("w", "<u4")])
_DAT_TYPES = {0x00: "Event2d", 0x0C: "EventCD"}
_DAT_OTHER_TYPES = {0x0E: "EventExtTrigger (external triggers)", 0x10: "EventOpticalFlow"}


@with_sniff(sniff_prophesee_dat)
class PropheseeDatRecording(PropheseeRecording):
    """A Prophesee DAT file of CD events (module docstring).

    Attributes:
        event_type: the type byte (0x00 Event2d or 0x0C EventCD).

    Raises:
        ReaderError: a type other than CD events, an event size other than 8, or no type bytes.
    """

    format = "prophesee-dat"
    _label = "Prophesee DAT"
    _max_side = DAT_MAX_SIDE

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        pos = self.data_start
        if self.size - pos < 2:
            msg = f"{self.path}: DAT file ends after its header (no event type/size bytes)"
            raise ReaderError(msg)
        with self.path.open("rb") as fh:
            fh.seek(pos)
            typ, size = fh.read(2)
        if typ not in _DAT_TYPES:
            name = _DAT_OTHER_TYPES.get(typ, f"type 0x{typ:02X}")
            msg = f"{self.path}: DAT events of {name} are not supported (nrtool reads CD events)"
            raise ReaderError(msg)
        if size != 8:
            msg = f"{self.path}: DAT event size {size} bytes, expected 8"
            raise ReaderError(msg)
        self.event_type = typ
        self.data_start = pos + 2

    def _encoding_label(self) -> str:
        return f"Prophesee DAT {_DAT_TYPES[self.event_type]}"

    def _fills(
        self,
        capacity: int,
        *,
        triggers: list[NDArray[np.void]] | None = None,
        quiet: bool = False,
    ) -> Generator[tuple[int, Fill], None, None]:
        # unwrap state: [wraps added so far (µs), last raw uint32 time (-1: none yet)]
        st = [0, -1]
        used = 0

        def run(rec: NDArray[np.void], x: U16, y: U16, t: I64, p: U8) -> None:
            t[:] = rec["t"]
            back = np.empty(len(t), np.bool_)
            back[0] = st[1] >= 0 and st[1] - int(t[0]) > (1 << 31)
            np.greater(t[:-1] - t[1:], 1 << 31, out=back[1:])
            last_raw = int(t[-1])
            if bool(back.any()):
                t += np.cumsum(back, dtype=np.int64) << 32
            if st[0]:
                t += st[0]
            st[0], st[1] = int(t[-1]) - last_raw, last_raw
            w = rec["w"]
            np.bitwise_and(w, 0x3FFF, out=x, casting="unsafe")
            y[:] = (w >> 14) & 0x3FFF
            np.not_equal(w >> 28, 0, out=p, casting="unsafe")

        for block in self._blocks(self.data_start, 8):
            recs = block.view(_DAT_RECORD)
            a = 0
            while a < len(recs):
                b = min(len(recs), a + capacity - used % capacity)

                def fill(x: U16, y: U16, t: I64, p: U8, part: Any = recs[a:b]) -> None:
                    run(part, x, y, t, p)

                yield b - a, fill
                used += b - a
                a = b
