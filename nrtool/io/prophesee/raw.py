"""Prophesee RAW files (EVT 2.0 and EVT 3.0), streamed with bounded memory.

**RAW** (``.raw``): an ASCII header of ``%`` lines — ``% evt 2.0`` / ``% evt 3.0`` (Metavision
2.x) or ``% format EVT3;height=720;width=1280`` (3.x and later, which also ends the header with
``% end``), the serial number, the plugin (camera) name — followed by the sensor's raw words,
little-endian, decoded by the state machines of :mod:`nrtool.io.evt`.

The file is read in blocks (:data:`~nrtool.io.prophesee.recording.BLOCK_BYTES`): memory is
bounded by the block and the chunk size, never by the file. A whole-stream read decodes each
block in one pass straight into the chunk buffer (:mod:`nrtool.io.prophesee.onepass`), and the
same pass proves the chunk time-ordered and inside the sensor, so it is built without
re-validation; a chunk it cannot prove is dropped-outside / re-sorted / clamped exactly as the
shared :class:`~nrtool.io._chunks.EventChunker` does (same chunks, same warnings). A time
window goes through the chunker itself, which also stops reading past the window. Events
before the first TIME_HIGH have no time base and are dropped; words of reserved types are
skipped; a trailing partial word is ignored. Each repair is one
:class:`~nrtool.io._chunks.ReaderWarning`.
"""

from __future__ import annotations

from collections.abc import Generator, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError
from nrtool.io._chunks import warn_reader
from nrtool.io.base import StreamInfo
from nrtool.io.evt import EVT_ENCODINGS, I64, U8, U16, evt_kernels, new_evt_state, trigger_array
from nrtool.io.prophesee.onepass import FAST_STATE_LEN, fast_kernel
from nrtool.io.prophesee.recording import EVT_MAX_SIDE, Fill, PropheseeRecording
from nrtool.io.sniff import sniff_prophesee_raw, with_sniff

__all__ = ["TRIGGER_BUFFER", "PropheseeRawRecording"]

TRIGGER_BUFFER = 1 << 14  # triggers per decode call


def _trusted_events(x: U16, y: U16, t: I64, p: U8, sensor: SensorGeometry) -> EventArray:
    """An :class:`EventArray` of columns the one-pass kernel proved valid, not re-validated.

    The kernel wrote the dtypes, p in {0, 1}, x < width, y < height and t non-decreasing
    (also across chunks), so :meth:`EventArray.trusted` skips the constructor's checks (one
    pass over t and three over x, y, p per chunk).
    """
    return EventArray.trusted(x, y, t, p, sensor)


def _repair_chunk(
    x: U16, y: U16, t: I64, p: U8, last_t: int | None
) -> tuple[U16, U16, I64, U8, int, int]:
    """The chunker's repairs of one chunk (:meth:`EventChunker._emit`), exactly.

    A stable sort when the chunk is out of time order, then clamping the events behind the
    previous chunk's last time ``last_t``. Returns the columns and the events re-sorted and
    clamped (the chunker's counts).
    """
    n_sorted = n_clamped = 0
    if len(t) > 1 and bool(np.any(t[1:] < t[:-1])):
        n_sorted = int(np.count_nonzero(t < np.maximum.accumulate(t)))
        order = np.argsort(t, kind="stable")
        x, y, t, p = x[order], y[order], t[order], p[order]
    if last_t is not None and len(t) and int(t[0]) < last_t:
        n_clamped = int(np.count_nonzero(t < last_t))
        np.maximum(t, last_t, out=t)
    return x, y, t, p, n_sorted, n_clamped


@with_sniff(sniff_prophesee_raw)
class PropheseeRawRecording(PropheseeRecording):
    """A Prophesee RAW file, EVT 2.0 or EVT 3.0 (module docstring).

    Attributes:
        encoding: ``"evt 2.0"`` or ``"evt 3.0"``.

    Raises:
        ReaderError: no ``%`` header, or an encoding other than EVT 2.0 / 3.0 (named).
    """

    format = "prophesee-raw"
    _label = "Prophesee RAW"
    _max_side = EVT_MAX_SIDE

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        enc = self.header.encoding()
        if enc not in EVT_ENCODINGS:
            what = (
                "names no event encoding"
                if enc is None
                else f"is {enc.upper() if enc.startswith('evt') else enc}, which is not supported"
            )
            msg = f"{self.path}: Prophesee RAW {what} (nrtool reads EVT 2.0 and EVT 3.0)"
            raise ReaderError(msg)
        self.encoding: str = enc
        #: what ``inspect`` calls the trigger stream
        self.trigger_msg_type = f"{enc.upper()} EXT_TRIGGER"  # e.g. "EVT 2.0 EXT_TRIGGER"

    def _encoding_label(self) -> str:
        return f"Prophesee RAW {self.encoding.upper()}"

    def _iter_events(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[EventArray]:
        if start_us is None and stop_us is None:
            yield from self._iter_all(info, chunk_size)
        else:  # a window: the chunker applies it and stops reading past ``stop_us``
            yield from super()._iter_events(info, start_us, stop_us, chunk_size)

    def _iter_all(self, info: StreamInfo, chunk_size: int) -> Iterator[EventArray]:
        """The whole stream in one pass of the one-pass kernel (see the kernels' comment).

        The chunks, the warnings and the repairs are those of the chunker path: chunks of
        exactly ``chunk_size`` events (the last may be shorter), events outside the sensor
        dropped, a chunk the kernel flagged re-sorted and clamped as
        :meth:`EventChunker._emit` does (:func:`_repair_chunk`); an unflagged chunk is proven
        valid and built without re-validation (:func:`_trusted_events`).
        """
        if chunk_size < 1:
            msg = f"chunk_size must be >= 1, got {chunk_size}"
            raise ValueError(msg)
        enc = self.encoding
        fast = fast_kernel(enc)
        sensor = self.sensor
        width, height = sensor.width, sensor.height
        spec = EVT_ENCODINGS[enc]
        prev, flag = spec.state_len, spec.state_len + 1  # fast state: previous t, flag
        st = np.zeros(FAST_STATE_LEN[enc], np.int64)
        pad = spec.per_word - 1  # a vector that starts below chunk_size may end past it
        dtype = spec.word
        tt, tv, tid = (
            np.empty(TRIGGER_BUFFER, np.int64),
            np.empty(TRIGGER_BUFFER, np.uint8),
            np.empty(TRIGGER_BUFFER, np.uint8),
        )
        trig: list[NDArray[np.void]] = []
        last_t: int | None = None
        n_sorted = n_clamped = n_dropped = 0
        n_words = 0

        def alloc() -> tuple[U16, U16, I64, U8]:
            c = chunk_size + pad
            return (
                np.empty(c, np.uint16),
                np.empty(c, np.uint16),
                np.empty(c, np.int64),
                np.empty(c, np.uint8),
            )

        def emit(cols: tuple[U16, U16, I64, U8], count: int, flagged: bool) -> EventArray:
            nonlocal last_t, n_sorted, n_clamped
            x, y, t, p = cols[0][:count], cols[1][:count], cols[2][:count], cols[3][:count]
            if count < chunk_size // 4:
                # a short last chunk: copy it so the full-size buffer is not kept alive
                x, y, t, p = x.copy(), y.copy(), t.copy(), p.copy()
            if flagged:
                x, y, t, p, ns, nc = _repair_chunk(x, y, t, p, last_t)
                n_sorted += ns
                n_clamped += nc
                ev = EventArray(x, y, t, p, sensor)  # validated: the repair is the chunker's
            else:
                ev = _trusted_events(x, y, t, p, sensor)
            if count:
                last_t = int(t[-1])
            return ev

        buf = alloc()
        k = 0
        for block in self._blocks(self.data_start, dtype.itemsize):
            words = block.view(dtype)
            n_words += len(words)
            i = 0
            while i < len(words):
                k0 = k
                i, k, m, xm, ym = fast(words, i, st, *buf, k, chunk_size, tt, tv, tid)
                if m:
                    trig.append(trigger_array(tt[:m], tv[:m], tid[:m]))
                if xm >= width or ym >= height:
                    # drop the events outside the sensor, as the chunker does with each piece
                    keep = (buf[0][k0:k] < width) & (buf[1][k0:k] < height)
                    kept = int(np.count_nonzero(keep))
                    for col in buf:
                        col[k0 : k0 + kept] = col[k0:k][keep]
                    n_dropped += k - k0 - kept
                    k = k0 + kept
                if k >= chunk_size:
                    full, buf = buf, alloc()
                    carry = k - chunk_size  # the end of an EVT 3.0 vector (< 12 events)
                    flagged = bool(st[flag])
                    if carry:
                        # carried events were checked against their predecessors: keep the flag
                        buf[0][:carry] = full[0][chunk_size:k]
                        buf[1][:carry] = full[1][chunk_size:k]
                        buf[2][:carry] = full[2][chunk_size:k]
                        buf[3][:carry] = full[3][chunk_size:k]
                    k = carry
                    ev = emit(full, chunk_size, flagged)
                    if flagged and not carry and last_t is not None:
                        # the next chunk must not step back behind this repaired one
                        st[flag] = 0
                        st[prev] = max(int(st[prev]), last_t)
                    yield ev
        self._repair_warnings(int(st[spec.unknown]), int(st[spec.before]), n_words)
        self._note_triggers(info.name, trig)
        if k:
            yield emit(buf, k, bool(st[flag]))
        where = f"{self.path}: "
        if n_dropped:
            warn_reader(f"{where}dropped {n_dropped} events outside the {sensor} sensor")
        if n_sorted:
            warn_reader(f"{where}{n_sorted} events out of time order were re-sorted")
        if n_clamped:
            warn_reader(
                f"{where}{n_clamped} events stepped back in time across chunks; "
                "their timestamps were clamped to keep the stream ordered"
            )

    def _repair_warnings(self, unk: int, before: int, n_words: int) -> None:
        label = self.encoding.upper()
        if unk:
            share = f"{100 * unk / max(n_words, 1):.1f}%"
            warn_reader(
                f"{self.path}: skipped {unk} words of reserved types ({share} of the data): "
                f"corrupt data, or not {label}"
            )
        if before:
            warn_reader(
                f"{self.path}: dropped {before} events before the first TIME_HIGH word "
                "(no time base yet)"
            )

    def _fills(
        self,
        capacity: int,
        *,
        triggers: list[NDArray[np.void]] | None = None,
        quiet: bool = False,
    ) -> Generator[tuple[int, Fill], None, None]:
        count, decode = evt_kernels(self.encoding)
        enc = self.encoding
        spec = EVT_ENCODINGS[enc]
        st = new_evt_state(enc)
        have = spec.have
        tt, tv, tid = (
            np.empty(TRIGGER_BUFFER, np.int64),
            np.empty(TRIGGER_BUFFER, np.uint8),
            np.empty(TRIGGER_BUFFER, np.uint8),
        )
        none16, none64, none8 = np.empty(0, np.uint16), np.empty(0, np.int64), np.empty(0, np.uint8)
        dtype = spec.word
        used = 0
        n_words = 0

        def run(words: NDArray[Any], i: int, j: int, x: U16, y: U16, t: I64, p: U8) -> None:
            _k, m = decode(words, i, j, st, x, y, t, p, tt, tv, tid)
            if triggers is not None and m:
                triggers.append(trigger_array(tt[:m], tv[:m], tid[:m]))

        for block in self._blocks(self.data_start, dtype.itemsize):
            words = block.view(dtype)
            n_words += len(words)
            i = 0
            while i < len(words):
                room = capacity - used % capacity
                j, n, _m = count(words, i, int(st[have]), room, TRIGGER_BUFFER)
                if n == 0:  # time, address or trigger words only: advance the state
                    run(words, i, j, none16, none16, none64, none8)
                else:

                    def fill(
                        x: U16, y: U16, t: I64, p: U8, words: Any = words, i: int = i, j: int = j
                    ) -> None:
                        run(words, i, j, x, y, t, p)

                    yield n, fill
                    used += n
                i = j
        if not quiet:
            self._repair_warnings(int(st[spec.unknown]), int(st[spec.before]), n_words)
