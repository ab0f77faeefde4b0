"""Library side of ``nrtool inspect`` and ``nrtool convert``: full stream summaries, conversion.

:func:`summarize` completes the metadata of a recording with one streaming pass where the
format does not store counts (event count, ON/OFF split, first/last timestamp); memory stays
bounded by the chunk size. :func:`convert` streams any readable recording into nrtool HDF5
(``.h5``/``.hdf5``), AEDAT 4 (``.aedat4``) or MCAP (``.mcap``, ROS2 ``dvs_msgs/EventArray`` and
``sensor_msgs/Image``), chunk by chunk, through writers that write to a temporary name and
rename when complete.

Time windows of :func:`convert` are given in **seconds from the recording's first timestamp**
(:func:`recording_start_us`: the earliest first timestamp of its event and frame streams, converted
or not) and become ``[start, stop)`` in µs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from nrtool.core.geometry import SensorGeometry
from nrtool.core.units import US_PER_S
from nrtool.errors import ReaderError, WriterError
from nrtool.io._chunks import StreamStats
from nrtool.io.base import EventWriter, Recording, StreamInfo, recording_start_us

__all__ = ["OUTPUT_SUFFIXES", "ConvertResult", "convert", "recording_start_us", "summarize"]

OUTPUT_SUFFIXES = {".h5": "hdf5", ".hdf5": "hdf5", ".aedat4": "aedat4", ".mcap": "mcap"}


def summarize(rec: Recording, *, full: bool = True) -> list[StreamInfo]:
    """Return the recording's streams with unknown event figures filled in by a pass.

    Args:
        rec: an open recording.
        full: run the streaming pass for event streams whose count or ON/OFF split is unknown
            (set False for metadata only).

    Returns:
        The streams; EVT 3.0 topics with external triggers gain a ``"<topic> (triggers)"``
        stream of kind ``triggers``.
    """
    out: list[StreamInfo] = []
    for s in rec.streams:
        if s.kind == "events" and full and (s.count is None or s.n_on is None):
            st = StreamStats()
            for ev in rec.events(s.name):
                st.add(ev)
            s = replace(
                s,
                count=st.count,
                n_on=st.n_on,
                n_off=st.n_off,
                t_start_us=st.t_start_us if st.count else s.t_start_us,
                t_end_us=st.t_end_us if st.count else s.t_end_us,
                extra={**s.extra, "time_source": "events"} if st.count else s.extra,
            )
        out.append(s)
        n_trig = getattr(rec, "trigger_counts", {}).get(s.name, 0)
        if n_trig:
            t_range = getattr(rec, "trigger_ranges", {}).get(s.name)
            out.append(
                StreamInfo(
                    f"{s.name} (triggers)",
                    "triggers",
                    count=n_trig,
                    t_start_us=None if t_range is None else int(t_range[0]),
                    t_end_us=None if t_range is None else int(t_range[1]),
                    msg_type=getattr(rec, "trigger_msg_type", "EVT3 EXT_TRIGGER"),
                    extra={"of": s.name, "time_source": "trigger t (sensor clock)"},
                )
            )
    return out


@dataclass(frozen=True)
class ConvertResult:
    """What :func:`convert` wrote."""

    path: Path
    format: str
    events_stream: str | None
    frames_stream: str | None
    n_events: int
    n_frames: int
    start_us: int | None
    stop_us: int | None


def _pick(rec: Recording, stream: str | None) -> tuple[StreamInfo | None, StreamInfo | None]:
    ev = rec.streams_of("events")
    fr = rec.streams_of("frames")
    if stream is not None:
        named = [s for s in rec.streams if s.name == stream]
        if not named:
            names = ", ".join(s.name for s in rec.streams if s.kind in ("events", "frames"))
            msg = f"{rec.path}: no stream {stream!r}; event/frame streams: {names or 'none'}"
            raise ReaderError(msg)
        s = named[0]
        if s.kind == "events":
            return s, (fr[0] if fr else None)
        if s.kind == "frames":
            return (ev[0] if ev else None), s
        msg = f"{rec.path}: stream {stream!r} is {s.kind}, not events or frames"
        raise ReaderError(msg)
    return (ev[0] if ev else None), (fr[0] if fr else None)


def convert(
    src: str | Path,
    dst: str | Path,
    *,
    stream: str | None = None,
    start_s: float | None = None,
    stop_s: float | None = None,
    frames: bool = True,
    on_events: Callable[[int], Any] | None = None,
    compression: str | None = None,
    format: str | None = None,
) -> ConvertResult:
    """Convert a recording into nrtool HDF5, AEDAT 4 or MCAP, streamed chunk by chunk.

    Args:
        src: any input :func:`nrtool.io.open_recording` reads.
        dst: output file; the suffix picks the format (``.h5``/``.hdf5``, ``.aedat4``,
            ``.mcap``).
        stream: the event (or frame) stream/topic to convert; default: the first of each kind.
        start_s: window start, seconds from the recording's first timestamp
            (:func:`recording_start_us`).
        stop_s: window stop (exclusive), seconds from the recording's first timestamp.
        frames: also convert the frame stream when the input has one.
        on_events: called with the number of events of every chunk written (progress).
        compression: HDF5 outputs only: ``"blosc-lz4"`` (None: the default), ``"gzip"``,
            ``"lzf"`` or ``"none"``; gzip files open in any HDF5 tool without plugins. AEDAT 4
            and MCAP outputs keep their own compression (the value is checked, then unused).
        format: a reader name of :data:`nrtool.io.READERS` (``--format``); None detects it.

    Raises:
        WriterError: unknown output suffix or an output that cannot be written.
        ReaderError: unreadable input, unknown stream, empty window.
        UnknownPluginError: ``format`` is not a reader name.
    """
    from nrtool.io import open_recording

    out = Path(dst)
    kind = OUTPUT_SUFFIXES.get(out.suffix.lower())
    if kind is None:
        msg = (
            f"{out}: unknown output format {out.suffix!r}; use one of {', '.join(OUTPUT_SUFFIXES)}"
        )
        raise WriterError(msg)
    if compression is not None:
        from nrtool.io.hdf5 import COMPRESSIONS

        if compression not in COMPRESSIONS:
            msg = f"compression must be one of {', '.join(COMPRESSIONS)}, got {compression!r}"
            raise WriterError(msg)
    if Path(src).resolve() == out.resolve():
        msg = f"{out}: output would overwrite the input"
        raise WriterError(msg)
    if start_s is not None and stop_s is not None and stop_s <= start_s:
        msg = f"--stop ({stop_s} s) must be after --start ({start_s} s)"
        raise WriterError(msg)
    with open_recording(src, format=format) as rec:
        ev_info, fr_info = _pick(rec, stream)
        if not frames:
            fr_info = None
        if ev_info is None and fr_info is None:
            msg = f"{rec.path}: nothing to convert (no event or frame stream)"
            raise ReaderError(msg)
        start_us = stop_us = None
        if start_s is not None or stop_s is not None:
            t0 = recording_start_us(rec)
            if t0 is None:
                msg = f"{rec.path}: the streams are empty, no window to cut"
                raise ReaderError(msg)
            start_us = None if start_s is None else t0 + round(start_s * US_PER_S)
            stop_us = None if stop_s is None else t0 + round(stop_s * US_PER_S)
        sensor = ev_info.sensor if ev_info is not None else None
        frame_size = fr_info.sensor if fr_info is not None else None
        if sensor is None:
            sensor = frame_size or SensorGeometry(1, 1)
        writer = _writer(kind, out, sensor, frame_size, rec, ev_info, compression)
        n_ev = n_fr = 0
        with writer as w:
            if ev_info is not None:
                for chunk in rec.events(ev_info.name, start_us=start_us, stop_us=stop_us):
                    w.write_events(chunk)
                    n_ev += len(chunk)
                    if on_events is not None:
                        on_events(len(chunk))
            if fr_info is not None:
                for block in rec.frames(fr_info.name, start_us=start_us, stop_us=stop_us):
                    if kind == "aedat4" and block.geometry != frame_size:
                        msg = f"{out}: frame size changes to {block.geometry} (AEDAT 4: one size)"
                        raise WriterError(msg)
                    w.write_frames(block)
                    n_fr += len(block)
    return ConvertResult(
        out,
        kind,
        ev_info.name if ev_info else None,
        fr_info.name if fr_info else None,
        n_ev,
        n_fr,
        start_us,
        stop_us,
    )


def _writer(
    kind: str,
    out: Path,
    sensor: SensorGeometry,
    frame_size: SensorGeometry | None,
    rec: Recording,
    ev_info: StreamInfo | None,
    compression: str | None = None,
) -> EventWriter:
    """The writer of output format ``kind`` (each writer's module loads only when chosen)."""
    if kind == "hdf5":
        from nrtool.io.hdf5 import Hdf5EventWriter

        attrs = {
            "source": str(rec.path),
            "source_format": rec.format,
            "source_stream": ev_info.name if ev_info else "",
        }
        return Hdf5EventWriter(out, sensor, attrs, compression=compression or "blosc-lz4")
    if kind == "aedat4":
        from nrtool.io.aedat import Aedat4Writer

        camera = "nrtool"
        if ev_info is not None:
            camera = str(ev_info.extra.get("source") or ev_info.extra.get("camera") or camera)
        return Aedat4Writer(out, sensor, frame_size=frame_size, camera_name=camera)
    from nrtool.io.ros.mcap_writer import McapEventWriter

    return McapEventWriter(out, sensor)
