"""AEDAT 2.0 writer (jAER layout, ``formats.md`` §2), for test recordings.

No reference AEDAT 2 writer exists on PyPI; this one writes what
:class:`~nrtool.io.aedat.v2.Aedat2Recording` reads: DVS, APS and IMU words of a DAVIS or DVS128
chip in timestamp order, behind a jAER text header.
"""

from __future__ import annotations

from pathlib import Path
from typing import IO

import numpy as np
from numpy.typing import NDArray

from nrtool.core.atomic import write_atomic
from nrtool.core.events import EventArray
from nrtool.io.aedat.header import chip_geometry

__all__ = ["write_aedat2"]


def write_aedat2(
    path: str | Path,
    events: EventArray,
    *,
    chip: str = "eu.seebetter.ini.chips.davis.DAVIS240C",
    aps_frames: list[tuple[int, NDArray[np.uint16], NDArray[np.uint16]]] | None = None,
    imu: list[tuple[int, NDArray[np.int16]]] | None = None,
    line_ending: bytes = b"\r\n",
) -> Path:
    """Write a jAER AEDAT 2.0 file per ``formats.md`` §2 (DAVIS or DVS128 layout).

    Used to produce test recordings (no reference writer exists on PyPI). Words are written in
    timestamp order; APS samples and IMU words are merged in at their timestamps.

    Args:
        path: output file (written to a temporary name and renamed).
        events: DVS events in top-left coordinates; the sensor must match the chip.
        chip: the ``# AEChip:`` class written into the header (selects layout and geometry).
        aps_frames: ``(t_us, reset, signal)`` per frame: the reset-read pass is stamped ``t_us``
            and the signal pass ``t_us + 1000``; reset/signal are uint16 (H, W) 10-bit ADC values.
        imu: ``(t_us, values)`` per sample, values int16 shape (7,) (ax, ay, az, temp, gx, gy, gz).
        line_ending: CRLF (jAER) or LF (as in tonic's sample header).

    Returns:
        ``path``.

    Raises:
        ValueError: an unknown chip, or events of another sensor.
        WriterError: the file cannot be written.
    """
    geo = chip_geometry(chip)
    if geo is None:
        msg = f"unknown chip {chip!r}"
        raise ValueError(msg)
    layout, sensor = geo
    if sensor != events.sensor:
        msg = f"events of {events.sensor} do not match chip {chip} ({sensor})"
        raise ValueError(msg)
    w, h = sensor.width, sensor.height
    xr = (w - 1) - events.x.astype(np.int64)
    yr = (h - 1) - events.y.astype(np.int64)
    p = events.p.astype(np.int64)
    # DVS128: the raw polarity bit is inverted (raw 0 = ON, formats.md §2); DAVIS: 1 = ON.
    addr = yr << 8 | xr << 1 | (1 - p) if layout == "dvs128" else yr << 22 | xr << 12 | p << 11
    words_a = [addr]
    words_t = [events.t]
    for t0, reset, signal in aps_frames or []:
        yy, xx = np.mgrid[0:h, 0:w]
        base = (((h - 1) - yy.ravel()).astype(np.int64) << 22) | (
            ((w - 1) - xx.ravel()).astype(np.int64) << 12
        )
        base |= 1 << 31
        words_a += [base | reset.ravel().astype(np.int64), base | (1 << 10) | signal.ravel()]
        words_t += [np.full(w * h, t0, np.int64), np.full(w * h, t0 + 1000, np.int64)]
    for t0, vals in imu or []:
        v = np.asarray(vals, np.int16).astype(np.uint16).astype(np.int64)
        words_a.append((1 << 31) | (np.arange(7) << 28) | (v << 12) | 0xC00)
        words_t.append(np.full(7, t0, np.int64))
    a = np.concatenate(words_a)
    t = np.concatenate(words_t)
    order = np.argsort(t, kind="stable")
    rec = np.empty(len(a), np.dtype([("a", ">u4"), ("t", ">u4")]))
    rec["a"] = a[order].astype(np.uint32)
    rec["t"] = (t[order] & 0xFFFFFFFF).astype(np.uint32)
    nl = line_ending
    header = (
        b"#!AER-DAT2.0"
        + nl
        + b"# This is a raw AE data file - do not edit"
        + nl
        + b"# Data format is int32 address, int32 timestamp (8 bytes total), "
        b"repeated for each event"
        + nl
        + b"# Timestamps tick is 1 us"
        + nl
        + b"# AEChip: "
        + chip.encode()
        + nl
        + b"# End of Preferences for this AEChip"
        + nl
    )

    def write(fh: IO[bytes]) -> None:
        fh.write(header)
        fh.write(rec.tobytes())

    return write_atomic(Path(path), write)
