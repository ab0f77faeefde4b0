"""What Prophesee RAW and DAT recordings share: the ``%`` header, the geometry, block reads.

**Geometry**: the header's ``format`` ``width``/``height``, ``% geometry WxH`` or DAT
``Width``/``Height``; else the camera (``plugin_name`` / ``sensor_generation``: Gen3 640×480,
Gen4/IMX636 1280×720, GenX320 320×320); else one pass over the data gives max + 1, with a
warning. A header geometry outside the format's address space (2048×2048 for EVT, 16384×16384
for DAT) is ignored with a warning. Timestamps are the sensor's µs since camera start.

Files are read in blocks of :data:`BLOCK_BYTES` with ``readinto`` into one reused buffer
rather than memory-mapped: a map of a many-GB file would count against an address-space limit.
"""

from __future__ import annotations

import stat
from collections.abc import Callable, Generator, Iterator
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError
from nrtool.io._chunks import EventChunker, warn_reader
from nrtool.io.base import Recording, StreamInfo
from nrtool.io.evt import I64, TRIGGER_DTYPE, U8, U16
from nrtool.io.prophesee.header import PercentHeader, parse_percent_header

__all__ = [
    "BLOCK_BYTES",
    "EVT_MAX_SIDE",
    "FIRST_READ_BYTES",
    "MAX_HEADER_BYTES",
    "Fill",
    "PropheseeRecording",
    "header_geometry",
    "read_header",
]

BLOCK_BYTES = 1 << 20  # 1 MiB per read: 256 Ki EVT 2.0 words, 512 Ki EVT 3.0 words
_PIECE = 1 << 18  # events per piece for the internal passes (geometry, first time, triggers)
MAX_HEADER_BYTES = 1 << 20  # real headers are < 4 kB; a MiB of '%' lines is not a Prophesee file
FIRST_READ_BYTES = 1 << 16  # the header is parsed from this much, read further if it is longer
EVT_MAX_SIDE = 2048  # 11-bit addresses


# ================================================================== header and geometry
def read_header(path: Path) -> tuple[PercentHeader, int]:
    """Parse the ``%`` header of ``path``; return it and the file size."""
    try:
        st = path.stat()
        if not stat.S_ISREG(st.st_mode):
            msg = f"{path}: not a regular file; expected a Prophesee RAW or DAT file"
            raise ReaderError(msg)
        with path.open("rb") as fh:
            buf = fh.read(FIRST_READ_BYTES)
            hdr = parse_percent_header(buf)
            # the parse looks at most 4 kB past a line start: one that ended further from
            # the end of this first read is the parse of the whole file
            if len(buf) == FIRST_READ_BYTES and hdr.data_start + 4096 >= len(buf):
                buf += fh.read(MAX_HEADER_BYTES - len(buf))
                hdr = parse_percent_header(buf)
    except OSError as err:
        msg = f"{path}: cannot read ({err.strerror or err})"
        raise ReaderError(msg) from err
    if not hdr.lines:
        msg = f"{path}: no '%' header (expected a Prophesee RAW or DAT file)"
        raise ReaderError(msg)
    if not hdr.complete:
        if len(buf) < st.st_size:
            msg = (
                f"{path}: '%' header longer than {MAX_HEADER_BYTES >> 20} MiB: not a Prophesee file"
            )
            raise ReaderError(msg)
        warn_reader(f"{path}: the file ends inside its header (no event data)")
        hdr.data_start = len(buf)
    return hdr, st.st_size


def _side(value: str | None) -> int | None:
    if value is None:
        return None
    try:
        return int(value.strip())
    except ValueError:
        return None


#: Camera name fragments (``plugin_name``) → pixel array, first match wins.
_PLUGIN_GEOMETRY = (
    ("gen3", SensorGeometry(640, 480)),  # Gen3 / Gen3.1 VGA (hal_plugin_gen3_fx3, gen31_*)
    ("gen4", SensorGeometry(1280, 720)),  # Gen4 / Gen4.1 HD
    ("imx636", SensorGeometry(1280, 720)),
    ("genx320", SensorGeometry(320, 320)),
)
_GENERATION_GEOMETRY = {
    "3.0": SensorGeometry(640, 480),
    "3.1": SensorGeometry(640, 480),
    "4.0": SensorGeometry(1280, 720),
    "4.1": SensorGeometry(1280, 720),
    "4.2": SensorGeometry(1280, 720),
}


def header_geometry(
    path: Path, hdr: PercentHeader, max_side: int, label: str
) -> tuple[SensorGeometry | None, str]:
    """The geometry the header states (or implies), and where it came from."""
    params = hdr.format_params()
    cands: list[tuple[int | None, int | None, str]] = [
        (_side(params.get("width")), _side(params.get("height")), "% format"),
    ]
    geom = hdr.fields.get("geometry", "")
    if "x" in geom.lower():
        gw, _, gh = geom.lower().partition("x")
        cands.append((_side(gw), _side(gh.split()[0] if gh.split() else None), "% geometry"))
    cands.append((_side(hdr.fields.get("width")), _side(hdr.fields.get("height")), "% Width"))
    for w, h, where in cands:
        if w is None or h is None:
            continue
        if 1 <= w <= max_side and 1 <= h <= max_side:
            return SensorGeometry(w, h), where
        warn_reader(
            f"{path}: header geometry {w}x{h} ({where}) is outside {label}'s "
            f"{max_side}x{max_side} address space; ignored"
        )
    plugin = hdr.fields.get("plugin_name", "").lower()
    for frag, g in _PLUGIN_GEOMETRY:
        if frag in plugin:
            return g, f"plugin_name {plugin}"
    gen = hdr.fields.get("sensor_generation", hdr.fields.get("generation", "")).strip()
    if gen in _GENERATION_GEOMETRY:
        return _GENERATION_GEOMETRY[gen], f"sensor_generation {gen}"
    return None, ""


# ================================================================== recordings
#: ``fill(x, y, t, p)`` decodes the next ``n`` events into the given (n,) views.
Fill = Callable[[U16, U16, I64, U8], None]


class PropheseeRecording(Recording):
    """Shared plumbing: header, geometry (header or a data pass), block reading, the stream.

    Subclasses implement :meth:`_fills`, the decoder driver: it yields ``(n, fill)`` pairs in
    file order, and the consumer must call ``fill`` once (it decodes the next ``n`` events
    into arrays the consumer gives) before asking for the next pair, because the words live
    in a reused read buffer. The events pass hands ``fill`` straight to
    :meth:`EventChunker.push_into`, so events are decoded into the chunk buffer itself.
    """

    format = "prophesee"
    _label: ClassVar[str] = "Prophesee"
    _max_side: ClassVar[int] = EVT_MAX_SIDE

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        self.header, self.size = read_header(self.path)
        self.data_start = self.header.data_start
        self._sensor: SensorGeometry | None = None
        self._geometry_source = ""
        self._t_first: int | None = None
        self._first_done = False
        #: external triggers per stream, known after a full pass over the events
        self.trigger_counts: dict[str, int] = {}
        #: first and last trigger time per stream (µs), known after a full pass
        self.trigger_ranges: dict[str, tuple[int, int]] = {}

    # ------------------------------------------------------------------ hooks
    def _fills(
        self,
        capacity: int,
        *,
        triggers: list[NDArray[np.void]] | None = None,
        quiet: bool = False,
    ) -> Generator[tuple[int, Fill], None, None]:
        """Yield ``(n, fill)`` pairs (see the class docstring).

        Args:
            capacity: the consumer's chunk size: each ``n`` fills at most what is left of
                the current chunk, so a chunk buffer is written in place.
            triggers: a list to append the external triggers to, or None.
            quiet: emit no repair warnings (internal passes).
        """
        raise NotImplementedError  # pragma: no cover

    def _pieces(
        self, *, triggers: list[NDArray[np.void]] | None = None, piece: int = _PIECE
    ) -> Generator[tuple[U16, U16, I64, U8], None, None]:
        """Yield decoded pieces of about ``piece`` events.

        The pieces are views of reused buffers, valid until the next piece.
        """
        x, y = np.empty(piece + 12, np.uint16), np.empty(piece + 12, np.uint16)
        t, p = np.empty(piece + 12, np.int64), np.empty(piece + 12, np.uint8)
        for n, fill in self._fills(piece, triggers=triggers, quiet=True):
            if n > len(x):  # pragma: no cover - n <= capacity + 11 by construction
                x, y = np.empty(n, np.uint16), np.empty(n, np.uint16)
                t, p = np.empty(n, np.int64), np.empty(n, np.uint8)
            views = (x[:n], y[:n], t[:n], p[:n])
            fill(*views)
            yield views

    # ------------------------------------------------------------------ blocks
    def _blocks(self, start: int, align: int) -> Iterator[NDArray[np.uint8]]:
        """Yield the data from ``start`` in blocks whose length is a multiple of ``align``.

        One buffer is reused (a block is valid until the next one is asked for). A trailing
        partial record is reported once (ReaderWarning) and ignored.
        """
        block = (BLOCK_BYTES // align) * align
        raw = bytearray(block)
        buf = np.frombuffer(raw, np.uint8)
        view = memoryview(raw)
        try:
            with self.path.open("rb") as fh:
                fh.seek(start)
                keep = 0
                while True:
                    got = fh.readinto(view[keep:])
                    n = keep + (got or 0)
                    if not got:
                        if n:
                            warn_reader(
                                f"{self.path}: truncated: the last {n} bytes are not a whole "
                                f"{align}-byte word; ignored"
                            )
                        return
                    whole = (n // align) * align
                    if whole:
                        yield buf[:whole]
                    keep = n - whole
                    if keep:
                        buf[:keep] = buf[whole:n]
        except OSError as err:
            msg = f"{self.path}: cannot read ({err.strerror or err})"
            raise ReaderError(msg) from err

    # ------------------------------------------------------------------ metadata
    @property
    def sensor(self) -> SensorGeometry:
        """The header's geometry; without one, max x/y + 1 of the data (one pass, warned)."""
        if self._sensor is None:
            g, where = header_geometry(self.path, self.header, self._max_side, self._label)
            if g is None:
                mx = my = -1
                for x, y, _t, _p in self._pieces():
                    if len(x):
                        mx, my = max(mx, int(x.max())), max(my, int(y.max()))
                g = SensorGeometry(
                    min(max(mx + 1, 1), self._max_side), min(max(my + 1, 1), self._max_side)
                )
                where = "data (max x, y + 1)"
                warn_reader(
                    f"{self.path}: no sensor geometry in the header; using {g} from {where}"
                )
            self._sensor, self._geometry_source = g, where
        return self._sensor

    def _first_time(self) -> int | None:
        if not self._first_done:
            self._first_done = True
            gen = self._pieces(piece=1024)  # the first events only: cheap metadata
            try:
                for _x, _y, t, _p in gen:
                    if len(t):
                        self._t_first = int(t[0])
                        break
            finally:
                gen.close()
        return self._t_first

    def _encoding_label(self) -> str:
        return self._label

    @property
    def streams(self) -> list[StreamInfo]:
        """One ``events`` stream (count and ON/OFF known after a pass)."""
        return [
            StreamInfo(
                "events",
                "events",
                count=None,
                sensor=self.sensor,
                t_start_us=self._first_time(),
                t_end_us=None,
                msg_type=self._encoding_label(),
                extra={
                    "serial": self.header.fields.get("serial_number"),
                    "geometry_from": self._geometry_source,
                },
            )
        ]

    @property
    def metadata(self) -> dict[str, Any]:
        """Header fields (``%`` keyword → value), data offset, geometry and where it came from."""
        return {
            "header": dict(self.header.fields),
            "data_start": self.data_start,
            "sensor": str(self.sensor),
            "geometry_from": self._geometry_source,
            "serial": self.header.fields.get("serial_number"),
        }

    # ------------------------------------------------------------------ payload
    def _iter_events(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[EventArray]:
        ch = EventChunker(self.sensor, chunk_size, start_us, stop_us, str(self.path))
        trig: list[NDArray[np.void]] = []
        complete = True
        gen = self._fills(chunk_size, triggers=trig)
        try:
            for n, fill in gen:
                yield from ch.push_into(n, fill)
                if ch.past_stop:
                    complete = False
                    break
        finally:
            gen.close()
        if complete:
            self._note_triggers(info.name, trig)
        yield from ch.finish()

    def _note_triggers(self, name: str, trig: list[NDArray[np.void]]) -> None:
        self.trigger_counts[name] = int(sum(len(a) for a in trig))
        ts = [a["t"] for a in trig if len(a)]
        if ts:
            self.trigger_ranges[name] = (
                int(min(t.min() for t in ts)),
                int(max(t.max() for t in ts)),
            )

    def read_triggers(self) -> NDArray[np.void]:
        """All external triggers of the file (:data:`TRIGGER_DTYPE`, shape (m,), time order)."""
        trig: list[NDArray[np.void]] = []
        for _ in self._pieces(triggers=trig):
            pass
        self._note_triggers("events", trig)
        return np.concatenate(trig) if trig else np.empty(0, TRIGGER_DTYPE)
