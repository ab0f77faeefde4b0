"""One run of a recipe: the task a worker gets, its outcome, and :func:`execute_run`.

:func:`execute_run` is the worker function of every engine: it writes the run's
``manifest.json`` (scope ``run``), runs the kind's executor (:mod:`nrtool.experiments.run_kinds`,
which writes ``metrics.json`` last), appends ``log.txt`` and finishes the manifest. Errors of the
run are caught, logged and returned as a ``failed`` outcome, so the other runs go on.
"""

from __future__ import annotations

import contextlib
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from nrtool.core.atomic import remove_stale_partials, write_atomic
from nrtool.core.documents import (
    METRICS,
    JsonScalar,
    RunDocument,
    RunManifest,
    RunParams,
    read_document,
    write_manifest,
)
from nrtool.errors import NrtoolError, ReaderError
from nrtool.experiments.manifest import renderer_label
from nrtool.experiments.params import resolve_params
from nrtool.experiments.recipe import RunSpec, methods_stage_config, snn_stage_config
from nrtool.experiments.run_kinds import run_kind

__all__ = [
    "LOG",
    "SUMMARY_KEYS",
    "RunOutcome",
    "RunTask",
    "execute_run",
    "is_finished",
    "skipped_outcome",
    "write_run_log",
]

LOG = "log.txt"
#: metrics shown in the closing summary, per kind
SUMMARY_KEYS: dict[str, tuple[str, ...]] = {
    "trials": ("S", "N_collisions", "T", "l_Y", "d_G"),
    "snn": ("presentations", "obstacle_points_mean", "output_spikes_mean", "phi_ee_norm_mean"),
    "emulate": ("n_events", "events_per_s", "on_fraction"),
    "compare": ("n_intervals", "real.n_events", "m1.corr", "m1.iou", "m1.count_ratio"),
    "methods": ("m1.events_mean", "m1.output_spikes_mean", "m1.obstacle_points_mean"),
}

Status = Literal["done", "skipped", "failed"]


@dataclass(frozen=True, slots=True)
class RunTask:
    """What a worker needs for one run (picklable)."""

    spec: RunSpec
    run_dir: str
    recipe_name: str
    recipe_hash: str
    engine: str
    jobs: int


@dataclass(frozen=True, slots=True)
class RunOutcome:
    """The result of one run.

    Attributes:
        run_id: the run's content hash.
        label: its readable name.
        index: position in the expansion.
        status: ``done`` (ran now), ``skipped`` (already finished) or ``failed``.
        wall_s: wall time of this attempt [s] (the recorded one for skipped runs).
        summary: a few metrics (:data:`SUMMARY_KEYS`).
        error: the one-line error of a failed run.
        run_dir: the run's directory.
    """

    run_id: str
    label: str
    index: int
    status: Status
    wall_s: float
    summary: dict[str, JsonScalar] = field(default_factory=dict)
    error: str | None = None
    run_dir: str = ""


def is_finished(run_dir: Path) -> bool:
    """A run is finished when its ``metrics.json`` exists (it is written last)."""
    return (run_dir / METRICS).is_file()


def _summary(kind: str, doc: RunDocument) -> dict[str, JsonScalar]:
    return {k: doc.metrics[k] for k in SUMMARY_KEYS.get(kind, ()) if k in doc.metrics}


def skipped_outcome(spec: RunSpec, run_dir: Path) -> RunOutcome:
    """The outcome of a run finished earlier (its summary read back from ``metrics.json``)."""
    try:
        doc = read_document(run_dir / METRICS)
    except ReaderError:  # only for the closing summary: a damaged file gives an empty one
        doc = RunDocument()
    return RunOutcome(
        spec.run_id, spec.label, spec.index, "skipped", float(doc.wall_s or 0.0),
        _summary(spec.kind, doc), None, str(run_dir),
    )  # fmt: skip


def _weight_seed(spec: RunSpec) -> int:
    """The network's weight seed of an ``snn``/``methods`` run or an SNN trial."""
    if spec.kind == "snn":
        return int(snn_stage_config(spec.params, spec.overrides).snn.weight_seed)
    if spec.kind == "methods":
        return int(methods_stage_config(spec.params, spec.overrides)[0].snn.weight_seed)
    return int(resolve_params(spec.params, spec.overrides).feedback.snn.weight_seed)


def _seeds(spec: RunSpec) -> dict[str, Any]:
    seeds: dict[str, Any] = {"seed": spec.seed}
    vals = spec.param_values()
    if "snn.weight_seed" in vals:
        seeds["weight_seed"] = vals["snn.weight_seed"]
    elif spec.kind in ("snn", "methods") or (
        spec.kind == "trials" and spec.options.get("feedback") == "snn"
    ):
        with contextlib.suppress(NrtoolError):  # the run itself reports a bad configuration
            seeds["weight_seed"] = _weight_seed(spec)
    return seeds


def _run_manifest(task: RunTask) -> RunManifest:
    """The manifest of one run (scope ``run``), as it starts."""
    spec = task.spec
    return RunManifest(
        scope="run",
        recipe_name=task.recipe_name,
        recipe_hash=task.recipe_hash,
        run_id=spec.run_id,
        label=spec.label,
        kind=spec.kind,
        params=RunParams(
            axes=spec.axes,
            options=spec.options,
            params=spec.params,
            overrides=list(spec.overrides),
            values=spec.param_values(),
        ),
        seeds=_seeds(spec),
        inputs=spec.inputs,
        renderer=renderer_label(spec.params, spec.overrides) if spec.kind == "trials" else None,
        engine=task.engine,
        jobs=task.jobs,
        index=spec.index,
    )


def write_run_log(run_dir: Path, lines: Sequence[str]) -> Path:
    """Write ``log.txt`` of a run (temporary name + rename).

    Raises:
        WriterError: the file cannot be written (a full disk …); names it.
    """
    text = ("\n".join(lines).rstrip("\n") + "\n").encode()
    return write_atomic(run_dir / LOG, lambda fh: fh.write(text))


def execute_run(task: RunTask) -> RunOutcome:
    """Run one task into its directory (the worker function of every engine).

    Errors of the run are caught, logged to ``log.txt`` and the manifest, and returned as a
    ``failed`` outcome, so the other runs go on.
    """
    spec = task.spec
    run_dir = Path(task.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / METRICS).unlink(missing_ok=True)  # a forced rerun: the marker goes first
    remove_stale_partials(run_dir)  # of dead writers only (a killed earlier attempt)
    manifest = _run_manifest(task)
    write_manifest(run_dir, manifest)
    log = [f"{manifest.started_at} start run {spec.run_id} ({spec.label or 'single run'})"]
    log.append(f"overrides: {' '.join(spec.overrides) or '-'}; seed {spec.seed}")
    t0 = time.perf_counter()
    try:
        doc, stages = run_kind(spec, run_dir)
    except KeyboardInterrupt:
        raise
    except Exception as err:
        wall = time.perf_counter() - t0
        message = f"{type(err).__name__}: {err}" if not isinstance(err, NrtoolError) else str(err)
        log.append(traceback.format_exc())
        log.append(f"failed after {wall:.2f} s: {message}")
        write_run_log(run_dir, log)
        write_manifest(run_dir, manifest.finish("failed", wall, error=message))
        return RunOutcome(
            spec.run_id, spec.label, spec.index, "failed", wall, {}, message, str(run_dir)
        )
    wall = time.perf_counter() - t0
    log.append(f"finished in {wall:.2f} s")
    write_run_log(run_dir, log)
    write_manifest(run_dir, manifest.finish("finished", wall, stages))
    return RunOutcome(
        spec.run_id, spec.label, spec.index, "done", wall, _summary(spec.kind, doc), None,
        str(run_dir),
    )  # fmt: skip
