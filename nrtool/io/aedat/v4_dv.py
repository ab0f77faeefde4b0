"""AEDAT 4.0 read through dv-processing: the reference path (``format="aedat4-dv"``).

*Deviation from design.md ("AEDAT 4 through dv-processing"), on purpose:* dv-processing 2.0.4
refuses a truncated file outright ("FileDataTable set but not present") and its Python API has
no zero-copy numpy path to build an ``EventStore`` for writing. nrtool therefore reads and
writes AEDAT 4 itself (:mod:`nrtool.io.aedat.v4_read`, :mod:`nrtool.io.aedat.v4_write`) and
uses dv-processing as the independent reference: every test file written by nrtool is read
back by dv-processing (so it opens in DV), the real files are checked against it, and
``nrtool bench ingest`` times nrtool's reader against dv-processing's own read.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from nrtool.core.events import EventArray
from nrtool.core.frames import ColorOrder, FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError
from nrtool.io._chunks import EventChunker, FrameBatcher
from nrtool.io.base import Recording, StreamInfo
from nrtool.io.sniff import sniff_aedat4_dv

__all__ = ["Aedat4DvRecording"]


class Aedat4DvRecording(Recording):
    """AEDAT 4.0 read through dv-processing (the reference path; ``format="aedat4-dv"``).

    Only the event and frame streams of a mono-camera recording; counts come from a full read.
    It refuses truncated files (dv-processing's own behaviour), which nrtool's
    :class:`Aedat4Recording` reads up to the damage.
    """

    format = "aedat4-dv"
    sniff = staticmethod(sniff_aedat4_dv)

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        self._rec = self._open()
        self._streams: list[StreamInfo] | None = None

    def _open(self) -> Any:
        # imported here: dv-processing is large, and only this reference reader needs it
        import dv_processing as dv

        try:
            return dv.io.MonoCameraRecording(str(self.path))
        except RuntimeError as err:
            first = str(err).splitlines()[0] if str(err) else type(err).__name__
            msg = f"{self.path}: dv-processing cannot open it: {first}"
            raise ReaderError(msg) from None

    @property
    def streams(self) -> list[StreamInfo]:
        """Events and frames, when dv-processing reports them."""
        if self._streams is None:
            out = []
            r = self._rec
            if r.isEventStreamAvailable():
                w, h = r.getEventResolution()
                out.append(
                    StreamInfo(
                        "events",
                        "events",
                        sensor=SensorGeometry(int(w), int(h)),
                        msg_type="EVTS",
                        extra={"camera": r.getCameraName()},
                    )
                )
            if r.isFrameStreamAvailable():
                w, h = r.getFrameResolution()
                out.append(
                    StreamInfo(
                        "frames", "frames", sensor=SensorGeometry(int(w), int(h)), msg_type="FRME"
                    )
                )
            self._streams = out
        return self._streams

    def _iter_events(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[EventArray]:
        rec = self._open()
        sensor = info.sensor or SensorGeometry(1, 1)
        ch = EventChunker(sensor, chunk_size, start_us, stop_us, str(self.path))
        if start_us is not None or stop_us is not None:
            lo, hi = rec.getTimeRange()
            batches: Iterable[Any] = [rec.getEventsTimeRange(start_us or lo, stop_us or hi + 1)]
        else:
            batches = iter(rec.getNextEventBatch, None)
        for b in batches:
            if b is None:
                continue
            a = b.numpy()
            yield from ch.push(
                a["x"].astype(np.uint16),
                a["y"].astype(np.uint16),
                np.ascontiguousarray(a["timestamp"]),
                a["polarity"].astype(np.uint8),
            )
        yield from ch.finish()

    def _iter_frames(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[FrameStream]:
        rec = self._open()
        batch = FrameBatcher(chunk_size)
        for fr in iter(rec.getNextFrame, None):
            t = int(fr.timestamp)
            if (start_us is not None and t < start_us) or (stop_us is not None and t >= stop_us):
                continue
            img = np.asarray(fr.image)
            c: ColorOrder = "gray" if img.ndim == 2 else "bgr"
            img = img if img.ndim == 2 else img[..., :3]
            yield from batch.push(img, t, c)
        yield from batch.finish()
