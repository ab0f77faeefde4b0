"""AEDAT 4.0 writer: events (and optionally frames) of one camera, as DV writes them (§4).

Every file written here opens in DV and dv-processing (the tests read each one back with
dv-processing). The IOHeader is written first with a placeholder FileDataTable position, which
:meth:`Aedat4Writer.close` patches once the table is written at the end.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import IO, Literal

import numpy as np

from nrtool.core.events import EventArray
from nrtool.core.frames import FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import WriterError
from nrtool.io.aedat.compression import A4_COMPRESSION, compress
from nrtool.io.aedat.flatbuffers import (
    AEDAT4_EVENT_DTYPE,
    A4Packet,
    build_data_table,
    build_event_packet,
    build_frame,
    build_io_header,
)
from nrtool.io.aedat.header import build_info_xml
from nrtool.io.base import EventWriter
from nrtool.io.sniff import AEDAT4_MAGIC

__all__ = ["Aedat4Writer"]


class Aedat4Writer(EventWriter):
    """Streaming AEDAT 4.0 writer: events (and optionally frames) of one camera.

    Files open in DV and dv-processing (tests read every written file back with
    dv-processing). Events go into packets of at most ``packet_events``; each frame is one
    packet; a ``FileDataTable`` is written at the end so readers can seek by time. Written to a
    temporary name and renamed on :meth:`close`.

    Args:
        path: output ``.aedat4`` file.
        sensor: event resolution (written as the true ``sizeX``/``sizeY``).
        frame_size: declare a frame stream of this size (None: events only).
        compression: ``"lz4"`` (DV's default), ``"zstd"`` or ``"none"``.
        camera_name: the ``source`` attribute (DV shows it as the camera name).
        packet_events: events per packet.
    """

    def __init__(
        self,
        path: str | Path,
        sensor: SensorGeometry,
        *,
        frame_size: SensorGeometry | None = None,
        compression: Literal["lz4", "zstd", "none"] = "lz4",
        camera_name: str = "nrtool",
        packet_events: int = 20_000,
    ) -> None:
        codes = {"none": 0, "lz4": 1, "zstd": 3}
        if compression not in codes:
            msg = f"AEDAT 4 compression must be one of {sorted(codes)}, got {compression!r}"
            raise WriterError(msg)
        super().__init__(path, sensor)
        self.frame_size = frame_size
        self._comp = codes[compression]
        self._camera = camera_name
        self._packet_events = max(1, int(packet_events))
        self._fh: IO[bytes] | None = None
        self._entries: list[A4Packet] = []
        self._patch_at = 0
        self._exposure_us = 0

    def _info_xml(self) -> str:
        streams = [(0, "events", "EVTS", self.sensor)]
        if self.frame_size is not None:
            streams.append((1, "frames", "FRME", self.frame_size))
        return build_info_xml(streams, A4_COMPRESSION[self._comp], self._camera)

    def _open_tmp(self, tmp: Path) -> None:
        self._fh = tmp.open("wb")
        hdr, off = build_io_header(self._comp, -1, self._info_xml())
        self._patch_at = 14 + off
        self._fh.write(AEDAT4_MAGIC + hdr)

    def _file(self) -> IO[bytes]:
        if self._fh is None:
            msg = "Aedat4Writer is not open (use it as a context manager)"
            raise RuntimeError(msg)
        return self._fh

    def _packet(self, sid: int, raw: bytes, n: int, t0: int, t1: int) -> None:
        fh = self._file()
        body = compress(raw, self._comp)
        pos = fh.tell()
        fh.write(struct.pack("<ii", sid, len(body)))
        fh.write(body)
        self._entries.append(A4Packet(sid, pos + 8, len(body), n, t0, t1))

    def _write_events(self, ev: EventArray) -> None:
        for a in range(0, len(ev), self._packet_events):
            part = ev[a : a + self._packet_events]
            arr = np.zeros(len(part), AEDAT4_EVENT_DTYPE)
            arr["t"], arr["x"], arr["y"], arr["p"] = part.t, part.x, part.y, part.p
            self._packet(0, build_event_packet(arr), len(part), int(part.t[0]), int(part.t[-1]))

    def write_frames(self, frames: FrameStream, exposure_us: int = 0) -> None:
        """Append frames (gray or colour; colour is stored BGR as DV expects).

        Args:
            frames: frames of ``frame_size``.
            exposure_us: exposure duration stored with each frame (µs).
        """
        self._exposure_us = int(exposure_us)
        super().write_frames(frames)

    def _write_frames(self, frames: FrameStream) -> None:
        if self.frame_size is None:
            msg = f"{self.path}: the writer was opened without a frame stream (pass frame_size)"
            raise WriterError(msg)
        if frames.geometry != self.frame_size:
            msg = f"{self.path}: frames of {frames.geometry} differ from {self.frame_size}"
            raise WriterError(msg)
        fs = frames if frames.color in ("gray", "bgr") else frames.to_bgr()
        fmt = 0 if fs.color == "gray" else 16
        for img, t in zip(fs.frames, fs.t, strict=True):
            self._packet(1, build_frame(int(t), img, fmt, self._exposure_us), 1, int(t), int(t))

    def _finish(self) -> None:
        # the data table lets readers seek by time; its offset is patched into the header
        fh = self._file()
        pos = fh.tell()
        fh.write(compress(build_data_table(self._entries), self._comp))
        fh.seek(self._patch_at)
        fh.write(struct.pack("<q", pos))
        fh.close()
        self._fh = None

    def _discard(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
