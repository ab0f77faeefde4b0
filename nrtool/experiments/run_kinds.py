"""One run of each recipe kind, into its run directory; ``metrics.json`` written last.

Each executor takes the run's :class:`~nrtool.experiments.recipe.RunSpec` and directory and
returns the run's document (what ``metrics.json`` holds, :mod:`nrtool.core.documents`) and its
per-stage wall times [s] for the run manifest:

* ``trials`` — :func:`nrtool.experiments.trial.replay_trial` into the run directory;
* ``snn`` — the recording is binned into event images (one per frame for emulated recordings,
  else fixed windows), each presented to the C-SNN with state carried over, decoded and turned
  into φ (:mod:`nrtool.experiments.offline_snn`); per-presentation arrays go to ``steps.npz``.
  This repeats the wiring of ``nrtool snn`` (:mod:`nrtool.cli.snn`), which lives in the CLI
  layer the runner may not import;
* ``emulate`` — :func:`nrtool.emulate.job.emulate_file` into ``events.h5``;
* ``compare`` — :func:`nrtool.experiments.compare.compare_methods` on the input's frames
  against its own real events, written by :func:`nrtool.experiments.compare.write_results`;
  per-method agreement, event counts and θ go to ``metrics.json``;
* ``methods`` — :func:`nrtool.experiments.methods_offline.run_methods_file`: ``methods.npz``
  (the arrays), ``event_images.png``, ``spikes.png`` and per-method means.

NaN values of the ``compare`` and ``methods`` kinds are written as null.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from nrtool.core.atomic import write_atomic
from nrtool.core.documents import (
    METRICS,
    CompareRunDocument,
    EmulateRunDocument,
    MethodsRunDocument,
    RunDocument,
    SnnRunDocument,
    StageTime,
)
from nrtool.core.documents.jsonio import finite_values
from nrtool.core.geometry import SensorGeometry, parse_size
from nrtool.emulate.job import emulate_file
from nrtool.errors import ReaderError
from nrtool.experiments import methods_offline as mo
from nrtool.experiments.compare import compare_methods, write_results
from nrtool.experiments.offline_snn import (
    load_snn_input,
    run_offline_snn,
    snn_metrics,
    snn_step_columns,
)
from nrtool.experiments.recipe import (
    RunSpec,
    compare_set_items,
    emulate_stage_config,
    methods_stage_config,
    snn_stage_config,
)
from nrtool.experiments.scenarios import get_scenario, load_scenarios_toml
from nrtool.experiments.trial import replay_trial
from nrtool.reporting.plots import save_figure

__all__ = ["KINDS", "KindResult", "run_kind"]

#: the run's document and its per-stage wall times [s]
KindResult = tuple[RunDocument, dict[str, float]]

#: per-method agreement metrics of a ``compare`` run (keys of the summary's ``agreement``)
_AGREEMENT_METRICS = ("corr", "iou", "precision", "recall", "polarity_agreement", "count_ratio")


def _size(options: dict[str, Any]) -> SensorGeometry | None:
    return parse_size(options["size"]) if options.get("size") else None


def _run_trials(spec: RunSpec, run_dir: Path) -> KindResult:
    o = spec.options
    custom = load_scenarios_toml(o["scenarios_file"]) if o.get("scenarios_file") else ()
    sc = get_scenario(str(o["scenario"]), custom)
    doc = replay_trial(
        sc, run_dir, feedback=str(o["feedback"]), seed=spec.seed, overrides=spec.overrides,
        params=spec.params, plot=bool(o.get("plot", False)), record=bool(o.get("record", False)),
        compression=str(o.get("compression", "blosc-lz4")), force=True,
        obstacles_away=bool(o.get("obstacles_away", False)),
    )  # fmt: skip
    stages = {
        k: float(v.total_s)
        for k, v in doc.compute_times.items()
        if isinstance(v, StageTime) and v.total_s is not None and k != "perception"
    }
    stages["trial"] = float(doc.wall_s or 0.0)
    return doc, stages


def _run_snn(spec: RunSpec, run_dir: Path) -> KindResult:
    t0 = time.perf_counter()
    cfg = snn_stage_config(spec.params, spec.overrides)
    o = spec.options
    path = Path(o["input"])
    frames = o.get("frames")
    data = load_snn_input(
        path, frames=None if frames is None else bool(frames), window=o.get("window")
    )
    t1 = time.perf_counter()
    res = run_offline_snn(data, cfg, spec.seed)
    cols: dict[str, Any] = snn_step_columns(res)
    n = len(res)
    t_snn = float(cols["snn_ms"].sum()) / 1e3
    t_dec = float(cols["decode_ms"].sum()) / 1e3
    t2 = time.perf_counter()
    write_atomic(run_dir / "steps.npz", lambda fh: np.savez(fh, **cols))
    doc = SnnRunDocument(
        kind="snn",
        input=str(path),
        seed=spec.seed,
        decoder=cfg.decode.decoder,
        weight_seed=int(cfg.snn.weight_seed),
        backend=res.backend,
        mode=data.mode,
        window_us=int(data.window_us or 0),
        metrics=snn_metrics(cols),
        compute_times={
            "read": StageTime(total_s=t1 - t0, calls=1, mean_s=t1 - t0),
            "snn": StageTime(total_s=t_snn, calls=n, mean_s=t_snn / n),
            "decode": StageTime(total_s=t_dec, calls=n, mean_s=t_dec / n),
            "perception": StageTime(total_s=t_snn + t_dec, calls=n, mean_s=(t_snn + t_dec) / n),
        },
        wall_s=t2 - t0,
        config=cfg.model_dump(mode="json"),
    )
    doc.write(run_dir / METRICS)
    return doc, {"read": t1 - t0, "snn": t_snn, "decode": t_dec}


def _run_emulate(spec: RunSpec, run_dir: Path) -> KindResult:
    o = spec.options
    method, emu = emulate_stage_config(spec.params, spec.overrides)
    out = run_dir / "events.h5"
    keep = bool(o.get("keep_events", True))
    s = emulate_file(
        o["input"], out, method=method, params=emu, erosion=int(o.get("erosion", 0)),
        size=_size(o), start_s=o.get("start_s"), stop_s=o.get("stop_s"), fps=o.get("fps"),
        seed=spec.seed, compression=str(o.get("compression", "blosc-lz4")),
    )  # fmt: skip
    if not keep:
        out.unlink(missing_ok=True)
    doc = EmulateRunDocument(
        kind="emulate",
        input=str(o["input"]),
        method=s.method,
        params=emu,
        seed=spec.seed,
        output="events.h5" if keep else None,
        metrics=s.metrics(),
        compute_times=s.compute_times(),
        wall_s=s.wall_s,
    )
    doc.write(run_dir / METRICS)
    return doc, {"emulate": s.wall_s}


def _run_compare(spec: RunSpec, run_dir: Path) -> KindResult:
    t0 = time.perf_counter()
    o = spec.options
    methods = [str(m) for m in o["methods"]]
    res = compare_methods(
        o["input"], methods=methods, calibrate=str(o["calibrate"]), size=_size(o),
        pool=int(o.get("pool", 1)), start_s=o.get("start_s"), stop_s=o.get("stop_s"),
        set_items=compare_set_items(spec.overrides, methods), seed=spec.seed,
    )  # fmt: skip
    t1 = time.perf_counter()
    if res.reference is None:  # checked by the recipe; the file may have changed since
        msg = f"{o['input']}: no event stream: kind 'compare' needs the real events"
        raise ReaderError(msg)
    write_results(res, run_dir, force=True, figures=True)
    summary = res.summary
    metrics: dict[str, Any] = {}
    for m in methods:
        entry = summary["methods"][m]
        agr = entry.get("agreement") or {}
        for key in _AGREEMENT_METRICS:
            metrics[f"{m}.{key}"] = agr.get(key)
        metrics[f"{m}.n_events"] = int(entry["totals"]["n_events"])
        metrics[f"{m}.theta"] = entry.get("theta")
    metrics["real.n_events"] = res.reference.total_events
    metrics["n_intervals"] = int(summary["intervals"]["n"])
    t2 = time.perf_counter()
    doc = CompareRunDocument(
        kind="compare",
        input=str(o["input"]),
        calibrate=str(o["calibrate"]),
        methods=methods,
        metrics=finite_values(metrics),
        compute_times={"compare": StageTime(total_s=t1 - t0, calls=1, mean_s=t1 - t0)},
        wall_s=t2 - t0,
    )
    doc.write(run_dir / METRICS, finite=True)
    return doc, {"compare": t1 - t0}


def _run_methods(spec: RunSpec, run_dir: Path) -> KindResult:
    t0 = time.perf_counter()
    o = spec.options
    cfg, items = methods_stage_config(spec.params, spec.overrides)
    pairs = o.get("pairs")
    res = mo.run_methods_file(
        o["input"], cfg, methods=[str(m) for m in o["methods"]],
        pairs=None if pairs is None else [int(k) for k in pairs], size=_size(o),
        method_items=items, seed=spec.seed,
    )  # fmt: skip
    arrays: dict[str, Any] = res.arrays()
    write_atomic(run_dir / "methods.npz", lambda fh: np.savez_compressed(fh, **arrays))
    figures = {"event_images.png": mo.event_images_figure, "spikes.png": mo.spikes_figure}
    for name in mo.FIGURES:
        save_figure(figures[name](res), run_dir / name, dpi=110)
    t1 = time.perf_counter()
    doc = MethodsRunDocument(
        kind="methods",
        input=str(o["input"]),
        methods=list(res.methods),
        pairs=list(res.pairs),
        metrics=finite_values(mo.methods_metrics(res)),
        figures=list(mo.FIGURES),
        wall_s=t1 - t0,
    )
    doc.write(run_dir / METRICS, finite=True)
    return doc, dict(res.timings_s)


#: executor of each recipe kind
KINDS: dict[str, Callable[[RunSpec, Path], KindResult]] = {
    "trials": _run_trials,
    "snn": _run_snn,
    "emulate": _run_emulate,
    "compare": _run_compare,
    "methods": _run_methods,
}


def run_kind(spec: RunSpec, run_dir: Path) -> KindResult:
    """Run ``spec`` into ``run_dir`` with the executor of its kind (module docstring)."""
    return KINDS[spec.kind](spec, run_dir)
