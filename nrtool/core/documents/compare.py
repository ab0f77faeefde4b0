"""``summary.json`` of ``nrtool compare-methods`` (:mod:`nrtool.experiments.compare`).

The comparison (``intervals``, ``methods``, ``pairwise`` and ``calibration_target``) is always
present; the block about the inputs (``tool``, ``nrtool_version``, ``input``, ``reference``,
``parameters``, ``seed``, ``wall_s``) is added when the comparison was run on files, so it is
optional here. Undefined metrics are ``null`` (the writer turns NaN into null: strict JSON).
The writer validates the summary against :class:`CompareSummary` before writing it;
:func:`read_compare_summary` validates a file when read. Policy for old and new keys as every
document (:mod:`nrtool.core.documents.base`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict

from nrtool.core.documents.base import Document, read_model

__all__ = [
    "SUMMARY",
    "CalibrationDoc",
    "CompareSummary",
    "IntervalsDoc",
    "MethodEntry",
    "PairwiseDoc",
    "read_compare_summary",
]

#: the file name inside a result folder
SUMMARY = "summary.json"

#: a per-method statistics or agreement table: name → number (null where undefined)
Numbers = dict[str, float | None]


class _Part(BaseModel):
    """A section of the summary: frozen, extra keys kept."""

    model_config = ConfigDict(frozen=True, extra="allow")


class IntervalsDoc(_Part):
    """The comparison intervals ``(t_k, t_{k+1}]`` and sizes.

    Attributes:
        n: number of intervals.
        t_first_us: first frame time [µs].
        t_last_us: last frame time [µs].
        duration_s: total duration [s].
        frame_size: ``WxH`` of the frames.
        output_size: ``WxH`` the methods emulate at.
        pool: block side of the agreement pooling.
        pooled_size: ``WxH`` after pooling.
    """

    n: int
    t_first_us: int
    t_last_us: int
    duration_s: float
    frame_size: str
    output_size: str
    pool: int
    pooled_size: str


class CalibrationDoc(_Part):
    """The θ search of one method.

    Attributes:
        stat: ``"events"`` or ``"active_pixels"``.
        target: the count aimed at.
        theta: the chosen θ.
        achieved: its count.
        relative_error: ``|achieved − target| / target`` (null for a target ≤ 0).
        converged: within the tolerance.
        evaluations: emulation runs made.
        history: ``[θ, count]`` of every run, in order.
    """

    stat: str
    target: float
    theta: float
    achieved: int
    relative_error: float | None
    converged: bool
    evaluations: int
    history: list[tuple[float, int]]


class MethodEntry(_Part):
    """One method's results.

    Attributes:
        theta: θ of its final run (null for a method without one).
        params: its full config.
        overrides: the ``KEY=VALUE`` overrides applied (a calibrated θ last).
        calibration: the θ search, or null.
        totals: event count, ON fraction, events/s, active fraction and pixels.
        agreement: metrics against the reference, or null without one.
    """

    theta: float | None = None
    params: dict[str, Any]
    overrides: list[str]
    calibration: CalibrationDoc | None = None
    totals: Numbers
    agreement: Numbers | None = None


class PairwiseDoc(_Part):
    """IoU and correlation between every two sources (methods, then ``"real"``).

    Attributes:
        names: the sources, in matrix order.
        iou: IoU matrix (null where undefined).
        corr: net-polarity correlation matrix.
    """

    names: list[str]
    iou: list[list[float | None]]
    corr: list[list[float | None]]


class CompareSummary(Document):
    """``summary.json`` (module docstring).

    Attributes:
        intervals: the intervals and sizes.
        methods: per method, its results (in the order compared).
        pairwise: the agreement matrices.
        calibration_target: ``{mode, stat, target, target_rate}``, or null without calibration.
        reference: the reference's path, format, sha256 and totals, or null.
        tool: ``"nrtool compare-methods"``.
        nrtool_version: the version that wrote the file.
        input: the input's path, format and sha256.
        parameters: the options of the run.
        seed: the root seed.
        wall_s: wall time of the comparison [s].
    """

    intervals: IntervalsDoc
    methods: dict[str, MethodEntry]
    pairwise: PairwiseDoc
    calibration_target: dict[str, Any] | None = None
    reference: dict[str, Any] | None = None
    tool: str | None = None
    nrtool_version: str | None = None
    input: dict[str, Any] | None = None
    parameters: dict[str, Any] | None = None
    seed: int | None = None
    wall_s: float | None = None


def read_compare_summary(path: str | Path) -> CompareSummary:
    """Read and validate a ``summary.json`` (or the one in a result folder).

    Raises:
        ReaderError: missing, not JSON, not an object, or a field of the wrong type — one line
            naming the file and the field.
    """
    return read_model(path, CompareSummary, default_name=SUMMARY, what="compare-methods summary")
