"""A folder of MVSEC window excerpts (``hdf5-sequence``) read as one recording."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from nrtool.core.events import EventArray
from nrtool.core.frames import FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError
from nrtool.io._chunks import EventChunker
from nrtool.io.base import Recording, StreamInfo
from nrtool.io.hdf5.foreign import ForeignHdf5Recording, to_frames
from nrtool.io.sniff import sniff_hdf5_sequence, with_sniff

__all__ = ["MvsecSequenceRecording"]


@with_sniff(sniff_hdf5_sequence)
class MvsecSequenceRecording(Recording):
    """A folder of consecutive MVSEC window excerpts read as one recording.

    Events are concatenated in file-name order; frames are ``image1`` of every file plus
    ``image2`` of the last (``image2`` of file k is ``image1`` of file k+1, so each frame is
    read once). Requires every file to be in the ``mvsec-excerpt`` layout.
    """

    format = "hdf5-mvsec-sequence"

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        self.files = sorted(
            q for q in self.path.iterdir() if q.suffix.lower() in (".h5", ".hdf5", ".hdf")
        )
        if not self.files:
            msg = f"{self.path}: no HDF5 files in the folder"
            raise ReaderError(msg)
        self._parts: list[ForeignHdf5Recording] = []
        try:
            for q in self.files:
                r = ForeignHdf5Recording(q)
                self._parts.append(r)
                if r.layout != "mvsec-excerpt":
                    msg = f"{q}: layout {r.layout} is not an MVSEC window excerpt; open it alone"
                    raise ReaderError(msg)  # noqa: TRY301 - the handler only closes files
        except BaseException:
            self.close()
            raise
        self._streams: list[StreamInfo] | None = None

    def _frame_refs(self) -> list[tuple[int, int, int]]:
        """(part index, frame index within the part, t µs) of the unique frames."""
        refs = []
        for k, r in enumerate(self._parts):
            f = r._frames[0] if r._frames else None
            if f is None:
                continue
            refs.append((k, 0, int(f.t[0])))
            if k == len(self._parts) - 1 and len(f.t) > 1:
                refs.append((k, 1, int(f.t[1])))
        return refs

    @property
    def streams(self) -> list[StreamInfo]:
        """One ``events`` and one ``frames`` stream over all files."""
        if self._streams is None:
            ss = [r.streams[0] for r in self._parts]
            n = sum(s.count or 0 for s in ss)
            nz = [s for s in ss if s.count]
            out = [
                StreamInfo(
                    "events",
                    "events",
                    count=n,
                    sensor=ss[0].sensor,
                    t_start_us=nz[0].t_start_us if nz else None,
                    t_end_us=nz[-1].t_end_us if nz else None,
                    msg_type="mvsec-excerpt sequence",
                    extra={"files": len(self.files)},
                )
            ]
            refs = self._frame_refs()
            if refs:
                out.append(
                    StreamInfo(
                        "frames",
                        "frames",
                        count=len(refs),
                        sensor=ss[0].sensor,
                        t_start_us=refs[0][2],
                        t_end_us=refs[-1][2],
                        msg_type="mvsec-excerpt uint8",
                    )
                )
            self._streams = out
        return self._streams

    def _iter_events(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[EventArray]:
        sensor = info.sensor or SensorGeometry(346, 260)
        ch = EventChunker(sensor, chunk_size, start_us, stop_us, str(self.path))
        for r in self._parts:
            for ev in r._iter_events(r.streams[0], start_us, stop_us, chunk_size):
                yield from ch.push(ev.x, ev.y, ev.t, ev.p)
        yield from ch.finish()

    def _iter_frames(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[FrameStream]:
        refs = [
            r
            for r in self._frame_refs()
            if (start_us is None or r[2] >= start_us) and (stop_us is None or r[2] < stop_us)
        ]
        for a in range(0, len(refs), chunk_size):
            block = refs[a : a + chunk_size]
            imgs = [self._parts[k]._frames[0].load(i, i + 1)[0] for k, i, _ in block]
            yield to_frames(
                np.stack(imgs), np.asarray([t for _, _, t in block], np.int64), self.path
            )

    def close(self) -> None:
        """Close every file."""
        for r in self._parts:
            r.close()
