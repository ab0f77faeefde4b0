"""``nrtool compare-methods``: read a recording (and a reference), compare, write the results.

1. **Frames and reference.** The frames of ``INPUT`` (any recording with a frame stream) in the
   ``--start``/``--stop`` window are read once. The reference is the event stream of a separate
   ``--reference`` recording, or else ``INPUT``'s own event stream (a DAVIS recording with APS
   frames and DVS events), or none. Frames and reference events are assumed to share a clock.
2. **Comparison**: :func:`nrtool.experiments.compare_core.compare_frames` (intervals,
   statistics, agreement, calibration; see there).
3. **Results**: ``summary.json`` (the comparison plus the inputs' paths, formats and sha256, the
   parameters and the wall time), ``per_interval.csv`` and four figures, each written under a
   temporary name and renamed (:mod:`nrtool.core.atomic`).
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from nrtool import __version__
from nrtool.core.atomic import atomic_path, write_atomic
from nrtool.core.documents.compare import SUMMARY, CompareSummary
from nrtool.core.documents.jsonio import finite_values
from nrtool.core.events import EventArray
from nrtool.core.frames import FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.core.hashing import sha256_tree
from nrtool.emulate.job import open_frames
from nrtool.errors import ConfigError, ReaderError, WriterError
from nrtool.experiments.calibration import check_calibrate_mode
from nrtool.experiments.compare_core import (
    DEFAULT_METHODS,
    CompareResult,
    check_methods,
    compare_frames,
    harness_defaults,
    parse_method_overrides,
)
from nrtool.io import open_recording
from nrtool.io.base import Recording, recording_start_us

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "CSV_COLUMNS",
    "MAX_FRAME_BYTES",
    "RESULT_FILES",
    "compare_methods",
    "per_interval_csv",
    "result_files",
    "summary_json",
    "write_results",
]

#: Guard on the frames held in memory (the calibration re-emulates them many times).
MAX_FRAME_BYTES = 4 << 30

#: Files of a result directory.
RESULT_FILES = (
    SUMMARY,
    "per_interval.csv",
    "agreement.png",
    "event_counts.png",
    "pairwise.png",
    "examples.png",
)


# --------------------------------------------------------------------------------- files
def _read_frames(
    path: Path, start_s: float | None, stop_s: float | None, format: str | None = None
) -> tuple[FrameStream, Recording]:
    rec = open_frames(path, format=format)
    try:
        frames = _collect_frames(rec, path, start_s, stop_s)
    except BaseException:
        rec.close()
        raise
    return frames, rec


def _collect_frames(
    rec: Recording, path: Path, start_s: float | None, stop_s: float | None
) -> FrameStream:
    info = rec.streams_of("frames")[0]
    # the window counts from the recording's first timestamp (events may precede the frames)
    t0 = (recording_start_us(rec) if start_s is not None or stop_s is not None else None) or 0
    start_us = None if start_s is None else t0 + round(start_s * 1e6)
    stop_us = None if stop_s is None else t0 + round(stop_s * 1e6)
    parts: list[FrameStream] = []
    nbytes = 0
    for chunk in rec.frames(info.name, start_us=start_us, stop_us=stop_us):
        parts.append(chunk.to_bgr())
        nbytes += parts[-1].frames.nbytes
        if nbytes > MAX_FRAME_BYTES:
            msg = (
                f"{path}: the frames in the window exceed {MAX_FRAME_BYTES >> 30} GiB; "
                "narrow it with --start/--stop"
            )
            raise ConfigError(msg)
    if not parts:
        msg = f"{path}: no frames in the requested window"
        raise ReaderError(msg)
    return parts[0] if len(parts) == 1 else FrameStream.concat(parts)


def _read_reference(rec: Recording, path: Path, t0: int, t1: int) -> EventArray:
    """Reference events of the intervals ``(t0, t1]`` (read as ``[t0, t1 + 1)`` µs).

    The last interval ends *at* the last frame time ``t1``, so events stamped exactly there
    belong to it (an emulated reference stamps every event of that interval with ``t1``);
    events at ``t0`` fall before the first interval and are dropped when binned.
    """
    if not rec.streams_of("events"):
        msg = f"{path}: the reference recording has no event stream"
        raise ReaderError(msg)
    ev: EventArray = rec.read_events(start_us=t0, stop_us=t1 + 1)
    return ev


def compare_methods(
    input_path: str | Path,
    *,
    reference_path: str | Path | None = None,
    methods: Sequence[str] = DEFAULT_METHODS,
    calibrate: str = "none",
    target_rate: float | None = None,
    size: SensorGeometry | None = None,
    pool: int = 1,
    start_s: float | None = None,
    stop_s: float | None = None,
    set_items: Iterable[str] = (),
    seed: int = 0,
    tolerance: float = 0.02,
    on_method: Callable[[str], None] | None = None,
    format: str | None = None,
    reference_format: str | None = None,
) -> CompareResult:
    """Read a recording (and a reference), compare the methods; see :func:`compare_frames`.

    Args:
        input_path: any recording with frames; its event stream (if any) is the default
            reference.
        reference_path: a separate event recording, or None.
        methods: emulator names.
        calibrate: ``"none"``, ``"rate"`` or ``"active"``.
        target_rate: events/s for ``"rate"`` without a reference.
        size: output sensor size.
        pool: OR-pooling factor of the agreement metrics.
        start_s: start, seconds from the recording's first timestamp (its earliest event or
            frame, :func:`nrtool.io.base.recording_start_us`).
        stop_s: stop (exclusive), seconds from the same origin.
        set_items: ``METHOD.KEY=VALUE`` overrides.
        seed: root seed.
        tolerance: relative calibration tolerance.
        on_method: progress callback.
        format: reader name of the input (:data:`nrtool.io.READERS`); None detects it.
        reference_format: reader name of ``reference_path``; None detects it.

    Raises:
        NrtoolError: bad input or options (one-line messages).
    """
    t_wall = time.perf_counter()
    src = Path(input_path)
    names = check_methods(methods)
    check_calibrate_mode(calibrate)  # before the frames are read
    ovr = parse_method_overrides(set_items, names)
    if start_s is not None and stop_s is not None and stop_s <= start_s:
        msg = f"--stop ({stop_s} s) must be after --start ({start_s} s)"
        raise ConfigError(msg)
    frames, rec = _read_frames(src, start_s, stop_s, format)
    ref_events: EventArray | None = None
    ref_info: dict[str, Any] | None = None
    try:
        t0, t1 = int(frames.t[0]), int(frames.t[-1])
        if reference_path is not None:
            rp = Path(reference_path)
            with open_recording(rp, format=reference_format) as rref:
                ref_events = _read_reference(rref, rp, t0, t1)
                ref_info = {"path": str(rp), "format": rref.format, "source": "--reference"}
            ref_info["sha256"] = sha256_tree(rp)
        elif rec.streams_of("events"):
            ref_events = _read_reference(rec, src, t0, t1)
            ref_info = {"path": str(src), "format": rec.format, "source": "input"}
        input_info = {"path": str(src), "format": rec.format, "sha256": sha256_tree(src)}
    finally:
        rec.close()
    if ref_info is not None and ref_info["source"] == "input":
        ref_info["sha256"] = input_info["sha256"]
    result = compare_frames(
        frames,
        ref_events,
        methods=names,
        calibrate=calibrate,
        target_rate=target_rate,
        size=size,
        pool=pool,
        overrides=ovr,
        seed=seed,
        tolerance=tolerance,
        on_method=on_method,
    )
    s = result.summary
    ref_block = s.pop("reference")
    if ref_info is not None and ref_block is not None:
        ref_info.update(ref_block)
        ref_info["n_events_in_window"] = len(ref_events) if ref_events is not None else 0
    head = {
        "tool": "nrtool compare-methods",
        "nrtool_version": __version__,
        "input": input_info,
        "reference": ref_info,
        "parameters": {
            "methods": names,
            "calibrate": calibrate,
            "target_rate": target_rate,
            "size": None if size is None else str(size),
            "pool": pool,
            "start_s": start_s,
            "stop_s": stop_s,
            "set": list(set_items),
            "tolerance": tolerance,
            "harness_defaults": harness_defaults(),
        },
        "seed": seed,
    }
    summary = {**head, **s, "wall_s": round(time.perf_counter() - t_wall, 3)}
    return CompareResult(summary, result.rows, result.runs, result.reference, result.edges_us)


def result_files(out_dir: str | Path) -> list[Path]:
    """The files :func:`write_results` writes into ``out_dir``."""
    d = Path(out_dir)
    return [d / name for name in RESULT_FILES]


def summary_json(result: CompareResult) -> str:
    """``summary.json`` text (NaN → null, keys in insertion order), validated first.

    Raises:
        pydantic.ValidationError: the summary does not fit :class:`CompareSummary` (a bug).
    """
    data = finite_values(result.summary)
    CompareSummary.model_validate(data)
    return json.dumps(data, indent=2, allow_nan=False) + "\n"


CSV_COLUMNS = (
    "interval",
    "t_start_us",
    "t_end_us",
    "source",
    "n_events",
    "n_on",
    "n_off",
    "on_fraction",
    "events_per_s",
    "active_fraction",
    "corr",
    "iou",
    "precision",
    "recall",
    "polarity_agreement",
    "count_ratio",
)


def per_interval_csv(result: CompareResult) -> str:
    """``per_interval.csv`` text (empty cells for undefined values)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    for row in result.rows:
        clean = {}
        for k in CSV_COLUMNS:
            v = row.get(k)
            if isinstance(v, float):
                v = "" if math.isnan(v) else f"{v:.6g}"
            clean[k] = "" if v is None else v
        w.writerow(clean)
    return buf.getvalue()


def write_results(
    result: CompareResult, out_dir: str | Path, *, force: bool = False, figures: bool = True
) -> list[Path]:
    """Write ``summary.json``, ``per_interval.csv`` and the figures into ``out_dir``.

    Each file is written under a temporary name and renamed when complete. Existing result
    files are never replaced unless ``force``.

    Raises:
        WriterError: a result file exists (without ``force``) or cannot be written.
    """
    d = Path(out_dir)
    targets = result_files(d)
    if not figures:
        targets = targets[:2]
    if not force:
        existing = [p.name for p in targets if p.exists()]
        if existing:
            msg = f"{d}: {', '.join(existing)} already exist; use --force to overwrite"
            raise WriterError(msg)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        msg = f"{d}: cannot create the output folder: {err.strerror}"
        raise WriterError(msg) from None
    written: list[Path] = []

    def put_text(path: Path, text: str) -> None:
        def write(fh: IO[bytes]) -> None:
            fh.write(text.encode("utf-8"))

        written.append(write_atomic(path, write))

    put_text(targets[0], summary_json(result))
    put_text(targets[1], per_interval_csv(result))
    if figures:
        # matplotlib (~0.3 s) is imported only when figures are written.
        from nrtool.reporting import plots

        def figure(name: str) -> Figure:
            if name == "agreement.png":
                return plots.compare_agreement_bars(result.summary)
            if name == "event_counts.png":
                return plots.compare_event_counts(
                    result.edges_us,
                    {m: r.n_events for m, r in result.runs.items()},
                    None if result.reference is None else result.reference.n_events,
                )
            if name == "pairwise.png":
                return plots.compare_pairwise_heatmap(result.summary["pairwise"])
            return plots.compare_example_images(
                {m: r.labels() for m, r in result.runs.items()},
                None if result.reference is None else result.reference.labels(),
                _example_interval(result),
            )

        for path in targets[2:]:
            fig = figure(path.name)
            with atomic_path(path, keep_suffix=True) as tmp:
                plots.save_figure(fig, tmp)
            written.append(path)
    return written


def _example_interval(result: CompareResult) -> int:
    """The interval with the most real events (or the most emulated ones without a reference)."""
    if result.reference is not None and result.reference.total_events > 0:
        return int(np.argmax(result.reference.n_events))
    tot = sum(
        (r.n_events for r in result.runs.values()), np.zeros(len(result.edges_us) - 1, np.int64)
    )
    return int(np.argmax(tot)) if len(tot) else 0
