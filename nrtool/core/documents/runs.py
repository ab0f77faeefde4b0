"""``metrics.json`` of every run kind: typed documents, one reader.

Every run directory of ``nrtool run`` and every ``nrtool replay-trial`` output holds one
``metrics.json``, written last (its presence marks a finished run). Its model depends on what
made it:

* :class:`TrialDocument` — a closed-loop trial (``replay-trial``, kind ``trials``); no
  ``kind`` key (files of every version), recognised by its ``scenario``;
* :class:`ReplayDocument` — a kinematic replay of a recorded trajectory
  (``replay-trial --from-recording``, ``mode = "from-recording"``);
* :class:`SnnRunDocument`, :class:`EmulateRunDocument`, :class:`CompareRunDocument`,
  :class:`MethodsRunDocument` — the offline kinds, named by ``kind``;
* :class:`RunDocument` — anything else that is a JSON object (an unknown kind): only the
  sections every kind shares are checked.

Units: times in seconds; counts are integers. The ``metrics`` table maps a metric name to a
JSON scalar (number, boolean, string such as ``reason``, or null for an undefined value).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, StrictFloat, StrictInt

from nrtool.core.documents.base import Document, JsonScalar, load_object, validate_document

__all__ = [
    "METRICS",
    "BaselineRef",
    "CallStats",
    "CompareRunDocument",
    "EmulateRunDocument",
    "MethodsRunDocument",
    "ReplayDocument",
    "RunDocument",
    "ScenarioRef",
    "SnnRunDocument",
    "StageTime",
    "TrialDocument",
    "document_model",
    "read_document",
]

METRICS = "metrics.json"


class StageTime(Document):
    """Compute time of one stage.

    Attributes:
        total_s: summed wall time [s].
        calls: number of calls.
        mean_s: ``total_s / calls`` [s] (0 without calls).
        share: ``total_s`` over the run's total (trials only).
    """

    total_s: float | None = None
    calls: int | None = None
    mean_s: float | None = None
    share: float | None = None


class CallStats(Document):
    """Per-call spread of one perception stage (the paper's "Mean computation times").

    Attributes:
        calls: calls counted.
        mean_s: mean time per call [s].
        std_s: standard deviation, ddof 1 [s] (0 below two calls).
    """

    calls: int | None = None
    mean_s: float | None = None
    std_s: float | None = None


#: ``{stage: StageTime}``, plus the run's ``total_s`` [s] for trials
ComputeTimes = dict[str, StageTime | StrictFloat | StrictInt]
Metrics = dict[str, JsonScalar]


class RunDocument(Document):
    """The sections every ``metrics.json`` shares.

    Attributes:
        kind: the run kind (absent for closed-loop trials).
        seed: the run's root seed.
        metrics: metric name → value.
        compute_times: per-stage compute times.
        wall_s: wall time of the run [s].
    """

    kind: str | None = None
    seed: int | None = None
    metrics: Metrics = Field(default_factory=dict)
    compute_times: ComputeTimes = Field(default_factory=dict)
    wall_s: float | None = None

    @property
    def run_kind(self) -> str:
        """``kind``, or ``unknown`` when the file names none."""
        return self.kind or "unknown"


class ScenarioRef(Document):
    """The scenario of a trial as dumped by :class:`nrtool.experiments.scenarios.Scenario`.

    Only the identity is declared; every other scenario field is kept as written.

    Attributes:
        id: the scenario id (``"13"``).
        task: its task (1-4).
    """

    id: str | None = None
    task: int | None = None


class BaselineRef(Document):
    """The baseline a trial was compared with.

    Attributes:
        source: ``baseline/`` (run alongside) or the path given with ``--baseline``.
        metrics: the baseline's metrics.
    """

    source: str
    metrics: Metrics = Field(default_factory=dict)


class TrialDocument(RunDocument):
    """``metrics.json`` of a closed-loop trial (:func:`nrtool.experiments.trial.replay_trial`).

    Attributes:
        scenario: the scenario (every field of its model).
        feedback: the feedback mode (``none``, ``snn`` …).
        trajectory_sha256: digest of the trajectory arrays.
        settings: the loop configuration as run.
        params: the parameter set (name or file).
        meta: the trajectory's metadata (renderer, control, seed …).
        perception_times: ``{condition: {stage: CallStats}}`` (perception feedbacks).
        feedback_config: the feedback configuration (perception feedbacks).
        perception_calls: perception iterations (perception feedbacks).
        presentations: event images presented to the network (perception feedbacks).
        baseline: the baseline compared with, if any.
        vs_baseline: ``T_ratio``, ``l_Y_ratio`` against the baseline.
        recording: ``recording.h5`` when written.
        video: ``camera_events.mp4`` when written.
    """

    scenario: ScenarioRef | None = None
    feedback: str | None = None
    trajectory_sha256: str | None = None
    settings: dict[str, Any] | None = None
    params: str | None = None
    meta: dict[str, Any] = Field(default_factory=dict)
    perception_times: dict[str, dict[str, CallStats]] | None = None
    feedback_config: dict[str, Any] | None = None
    perception_calls: int | None = None
    presentations: int | None = None
    baseline: BaselineRef | None = None
    vs_baseline: dict[str, float] | None = None
    recording: str | None = None
    video: str | None = None

    @property
    def run_kind(self) -> str:
        """Always ``trials``."""
        return "trials"


class ReplayDocument(TrialDocument):
    """``metrics.json`` of a kinematic replay (:func:`nrtool.experiments.replay.replay_recording`).

    Attributes:
        mode: ``from-recording``.
        source: the pose recording replayed.
        joint_states: ``recorded`` (replayed exactly) or ``ik`` (solved per pose).
        overlap_agreement: fraction of samples whose overlap flags equal the source's.
    """

    mode: Literal["from-recording"]
    source: str | None = None
    joint_states: str | None = None
    overlap_agreement: float | None = None


class SnnRunDocument(RunDocument):
    """``metrics.json`` of an offline SNN run (recipe kind ``snn``).

    Attributes:
        kind: ``snn``.
        input: the event recording.
        decoder: the decoder's registry name.
        weight_seed: seed of the network weights.
        backend: the SNN backend that ran.
        mode: ``frames`` (one image per frame) or ``window`` (fixed windows).
        window_us: the window length [µs] (0 in frame mode).
        config: the ``snn``/``decode`` configuration as run.
    """

    kind: Literal["snn"]
    input: str | None = None
    decoder: str | None = None
    weight_seed: int | None = None
    backend: str | None = None
    mode: str | None = None
    window_us: int | None = None
    config: dict[str, Any] | None = None


class EmulateRunDocument(RunDocument):
    """``metrics.json`` of an emulation run (recipe kind ``emulate``).

    Attributes:
        kind: ``emulate``.
        input: the frame source.
        method: the emulation method's registry name.
        params: the method's parameters as given.
        output: ``events.h5``, or None when the events were not kept.
    """

    kind: Literal["emulate"]
    input: str | None = None
    method: str | None = None
    params: dict[str, Any] = Field(default_factory=dict)
    output: str | None = None


class CompareRunDocument(RunDocument):
    """``metrics.json`` of a real-vs-emulated comparison (recipe kind ``compare``).

    Attributes:
        kind: ``compare``.
        input: the recording with frames and real events.
        calibrate: the calibration (``none``, ``rate`` …).
        methods: the methods compared.
    """

    kind: Literal["compare"]
    input: str | None = None
    calibrate: str | None = None
    methods: list[str] = Field(default_factory=list)


class MethodsRunDocument(RunDocument):
    """``metrics.json`` of an offline comparison of methods (recipe kind ``methods``).

    Attributes:
        kind: ``methods``.
        input: the frame source.
        methods: the methods run.
        pairs: the frame pairs (index of the first frame).
        figures: the figure files written.
    """

    kind: Literal["methods"]
    input: str | None = None
    methods: list[str] = Field(default_factory=list)
    pairs: list[int] = Field(default_factory=list)
    figures: list[str] = Field(default_factory=list)


_BY_KIND: dict[str, type[RunDocument]] = {
    "snn": SnnRunDocument,
    "emulate": EmulateRunDocument,
    "compare": CompareRunDocument,
    "methods": MethodsRunDocument,
    "trials": TrialDocument,
}


def document_model(data: Mapping[str, Any]) -> type[RunDocument]:
    """The model of a parsed ``metrics.json`` (module docstring)."""
    kind = data.get("kind")
    if isinstance(kind, str) and kind in _BY_KIND:
        return _BY_KIND[kind]
    if data.get("mode") == "from-recording":
        return ReplayDocument
    if kind is None and "scenario" in data:
        return TrialDocument
    return RunDocument


def read_document(path: str | Path) -> RunDocument:
    """Read and validate a ``metrics.json`` (or the one in a run directory).

    Returns:
        The document, of the model :func:`document_model` picks.

    Raises:
        ReaderError: missing, not JSON, not an object, or a field of the wrong type — one
            line naming the file and the field.
    """
    p, data = load_object(path, METRICS)
    return validate_document(p, data, document_model(data), "run metrics file")
