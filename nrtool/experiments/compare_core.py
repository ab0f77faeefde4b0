"""Emulator comparison on in-memory frames: several methods against real events (no files).

What ``nrtool compare-methods`` computes (``peers.md`` §4 items 2–3; the paper's "Testing Real
Event Camera Data"); :mod:`nrtool.experiments.compare` reads the inputs and writes the results:

1. **Intervals.** Consecutive frames define the intervals ``(t_k, t_{k+1}]``; every method and
   the reference are binned on them (:mod:`nrtool.experiments.compare_intervals`: per output
   pixel the net polarity #ON − #OFF and the event count).
2. **Statistics** per interval and in total, for every method and the reference
   (:mod:`nrtool.metrics.events`): event count, ON fraction, events/s, active-pixel fraction.
   M0–M5 emit one event per active pixel; the DVS model and real sensors may emit several.
3. **Agreement with the reference**, after optional pooling by ``pool`` × ``pool`` blocks (sums
   of net polarity and counts: tolerates sub-pixel misalignment): Pearson correlation of the
   per-pixel net polarity, IoU/precision/recall of the active masks, polarity agreement (same
   sign of the net polarity) on pixels active in both, and the event-count ratio
   emulated/real. **Between methods** (and the reference): a matrix of IoU and correlation.
4. **Calibration** (``calibrate``, :mod:`nrtool.experiments.calibration`): θ per method within
   its declared range so that the event count (``"rate"``) or the active pixels (``"active"``)
   match the target.

Harness defaults: each method's declared ``compare_defaults`` are applied before the overrides
(M5 starts its reference from the first frame, ``m5_ref_init = "first_frame"``, because the
parity start at R₀ = 128 makes a burst of start-up events that no camera produces;
``--set m5.m5_ref_init=constant`` restores it).

Every random draw (the DVS model's mismatch and noise) comes from ``stage_rng(seed, "compare",
method)``, fresh for every emulation run, so one seed gives identical results and the
calibration search sees a deterministic count for each θ.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.frames import FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.emulate import EMULATORS, capabilities, make_emulator, method_names
from nrtool.errors import ConfigError, ReaderError
from nrtool.experiments.calibration import (
    CalibrateMode,
    CalibrationResult,
    calibrate_theta,
    check_calibrate_mode,
)
from nrtool.experiments.compare_intervals import MethodRun, bin_reference, emulate_intervals
from nrtool.metrics import events as em

__all__ = [
    "DEFAULT_METHODS",
    "CompareResult",
    "check_methods",
    "compare_frames",
    "harness_defaults",
    "parse_method_overrides",
]

DEFAULT_METHODS: tuple[str, ...] = ("m1", "m2", "m3", "m4", "m5", "dvs")


def harness_defaults() -> dict[str, dict[str, Any]]:
    """Every registered method's declared ``compare_defaults`` (methods without any left out)."""
    out: dict[str, dict[str, Any]] = {}
    for name in method_names():
        defaults = capabilities(name).compare_defaults
        if defaults:
            out[name] = dict(defaults)
    return out


@dataclass(frozen=True, slots=True)
class CompareResult:
    """Everything :func:`compare_frames` computed.

    Attributes:
        summary: the ``summary.json`` object.
        rows: the ``per_interval.csv`` rows (one per interval and source).
        runs: the final run of every method, by name.
        reference: the reference run, or None.
        edges_us: int64, shape (n + 1,), the frame times bounding the intervals.
    """

    summary: dict[str, Any]
    rows: list[dict[str, Any]]
    runs: dict[str, MethodRun]
    reference: MethodRun | None
    edges_us: NDArray[np.int64]


# ------------------------------------------------------------------------------- options
def parse_method_overrides(items: Iterable[str], methods: Sequence[str]) -> dict[str, list[str]]:
    """Split ``--set m1.theta=30`` items into per-method ``KEY=VALUE`` overrides.

    Raises:
        ConfigError: an item without a ``METHOD.`` prefix or naming a method not compared.
    """
    out: dict[str, list[str]] = {m: [] for m in methods}
    for item in items:
        key, sep, value = item.partition("=")
        prefix, dot, rest = key.strip().partition(".")
        if not sep or not dot or not rest:
            msg = f"--set {item!r}: expected METHOD.KEY=VALUE, e.g. m1.theta=30"
            raise ConfigError(msg)
        m = prefix.strip().lower()
        if m not in out:
            msg = f"--set {item!r}: {m!r} is not among the compared methods ({', '.join(methods)})"
            raise ConfigError(msg)
        out[m].append(f"{rest}={value}")
    return out


def check_methods(methods: Sequence[str]) -> list[str]:
    """Lower-case, registered, distinct method names (``--methods``).

    Raises:
        UnknownPluginError: an unknown method (with close matches).
        ConfigError: a method listed twice, or none.
    """
    seen: list[str] = []
    for m in methods:
        key = m.strip().lower()
        if not key:
            continue
        EMULATORS.get(key)  # UnknownPluginError with close matches
        if key in seen:
            msg = f"--methods: {key!r} is listed twice"
            raise ConfigError(msg)
        seen.append(key)
    if not seen:
        msg = "--methods: give at least one method, e.g. m1,m4,dvs"
        raise ConfigError(msg)
    return seen


# --------------------------------------------------------------------------- comparison
def _stats(run: MethodRun, durations_s: NDArray[np.float64]) -> dict[str, Any]:
    total = em.activity(int(run.n_on.sum()), int(run.n_off.sum()), float(durations_s.sum()))
    total["active_fraction"] = (
        float(np.count_nonzero(run.count)) / run.count.size if run.count.size else math.nan
    )
    total["active_pixels"] = float(run.total_active)
    return total


@dataclass(frozen=True, slots=True)
class _Pooled:
    net: NDArray[np.int64]
    count: NDArray[np.int64]


def _pool(run: MethodRun, factor: int) -> _Pooled:
    return _Pooled(em.pool_sum(run.net, factor), em.pool_sum(run.count, factor))


def _agree(a: _Pooled, b: _Pooled, k: int | None = None) -> dict[str, float]:
    if k is None:
        return em.agreement(a.net, b.net, a.count, b.count)
    return em.agreement(a.net[k], b.net[k], a.count[k], b.count[k])


def _interval_rows(
    run: MethodRun,
    edges: NDArray[np.int64],
    reference: MethodRun | None,
    pooled: _Pooled,
    ref_pooled: _Pooled | None,
) -> list[dict[str, Any]]:
    rows = []
    for k in range(len(edges) - 1):
        dur = (int(edges[k + 1]) - int(edges[k])) / 1e6
        act = em.activity(int(run.n_on[k]), int(run.n_off[k]), dur, run.count[k])
        row: dict[str, Any] = {
            "interval": k,
            "t_start_us": int(edges[k]),
            "t_end_us": int(edges[k + 1]),
            "source": run.name,
            "n_events": int(act["n_events"]),
            "n_on": int(act["n_on"]),
            "n_off": int(act["n_off"]),
            "on_fraction": act["on_fraction"],
            "events_per_s": act["events_per_s"],
            "active_fraction": act["active_fraction"],
        }
        if reference is not None and ref_pooled is not None and run is not reference:
            row.update(_agree(pooled, ref_pooled, k))
            row["count_ratio"] = em.count_ratio(int(run.n_events[k]), int(reference.n_events[k]))
        rows.append(row)
    return rows


def compare_frames(
    frames: FrameStream,
    reference_events: EventArray | None,
    *,
    methods: Sequence[str] = DEFAULT_METHODS,
    calibrate: CalibrateMode | str = "none",
    target_rate: float | None = None,
    size: SensorGeometry | None = None,
    pool: int = 1,
    overrides: Mapping[str, Sequence[str]] | None = None,
    seed: int = 0,
    tolerance: float = 0.02,
    max_evaluations: int = 24,
    on_method: Callable[[str], None] | None = None,
) -> CompareResult:
    """Compare methods on in-memory frames (see the module docstring); no files are touched.

    Args:
        frames: at least two frames.
        reference_events: real events on the same clock, or None.
        methods: emulator names.
        calibrate: ``"none"``, ``"rate"`` or ``"active"``.
        target_rate: events/s to calibrate to when there is no reference.
        size: output sensor size; None keeps the frame size.
        pool: block side of the pooling applied before the agreement metrics.
        overrides: per-method ``KEY=VALUE`` overrides.
        seed: root seed.
        tolerance: relative tolerance of the calibration.
        max_evaluations: emulation runs per calibrated method at most.
        on_method: called with each method's name before it runs (progress).

    Raises:
        ConfigError: bad options (one line naming the option).
        ReaderError: fewer than two frames.
    """
    names = check_methods(methods)
    check_calibrate_mode(calibrate)
    if pool < 1:
        msg = f"--pool must be >= 1, got {pool}"
        raise ConfigError(msg)
    if target_rate is not None and not target_rate > 0:
        msg = f"--target-rate must be > 0 events/s, got {target_rate:g}"
        raise ConfigError(msg)
    if len(frames) < 2:
        msg = f"need at least two frames to make an interval, got {len(frames)}"
        raise ReaderError(msg)
    edges = np.asarray(frames.t, np.int64)
    if bool(np.any(np.diff(edges) <= 0)):
        msg = "frame timestamps must increase strictly to define intervals"
        raise ReaderError(msg)
    ovr = {m: list((overrides or {}).get(m, [])) for m in names}
    durations = np.diff(edges).astype(np.float64) / 1e6
    duration_s = float(durations.sum())
    out_geo = size or frames.geometry

    reference = None
    if reference_events is not None:
        reference = bin_reference(reference_events, edges, out_geo)

    target: float | None = None
    stat = {"rate": "events", "active": "active_pixels"}.get(calibrate)
    if calibrate == "rate":
        if reference is not None and target_rate is None:
            target = float(reference.total_events)
        elif target_rate is not None:
            target = target_rate * duration_s
        else:
            msg = "--calibrate rate needs a reference event stream or --target-rate EV_PER_S"
            raise ConfigError(msg)
    elif calibrate == "active":
        if reference is None:
            msg = "--calibrate active needs a reference event stream"
            raise ConfigError(msg)
        target = float(reference.total_active)

    # Validate every method's config before any work: errors stay one line, up front.
    configs = {
        m: make_emulator(m, dict(capabilities(m).compare_defaults), None, ovr[m]).config
        for m in names
    }

    runs: dict[str, MethodRun] = {}
    calib: dict[str, CalibrationResult] = {}
    for m in names:
        if on_method is not None:
            on_method(m)
        params = dict(capabilities(m).compare_defaults)
        if target is not None:

            def evaluate(theta: float, m: str = m, params: dict[str, Any] = params) -> int:
                r = emulate_intervals(
                    frames,
                    m,
                    params,
                    [*ovr[m], f"theta={theta!r}"],
                    seed=seed,
                    size=size,
                )
                return r.total_events if calibrate == "rate" else r.total_active

            cr = calibrate_theta(
                evaluate,
                m,
                target,
                stat=str(stat),
                tolerance=tolerance,
                max_evaluations=max_evaluations,
                theta_range=capabilities(m).theta_range(configs[m]),
            )
            calib[m] = cr
            ovr[m] = [*ovr[m], f"theta={cr.theta!r}"]
        runs[m] = emulate_intervals(frames, m, params, ovr[m], seed=seed, size=size)

    pooled = {m: _pool(r, pool) for m, r in runs.items()}
    ref_pooled = _pool(reference, pool) if reference is not None else None

    rows: list[dict[str, Any]] = []
    if reference is not None and ref_pooled is not None:
        rows += _interval_rows(reference, edges, None, ref_pooled, None)
    method_summary: dict[str, Any] = {}
    for m, r in runs.items():
        rows += _interval_rows(r, edges, reference, pooled[m], ref_pooled)
        entry: dict[str, Any] = {
            "theta": r.params.get("theta"),
            "params": r.params,
            "overrides": ovr[m],
            "calibration": calib[m].to_json() if m in calib else None,
            "totals": _stats(r, durations),
            "agreement": None,
        }
        if reference is not None and ref_pooled is not None:
            agr = _agree(pooled[m], ref_pooled)
            agr["count_ratio"] = em.count_ratio(r.total_events, reference.total_events)
            agr["active_ratio"] = em.count_ratio(r.total_active, reference.total_active)
            per = [
                em.polarity_correlation(pooled[m].net[k], ref_pooled.net[k])
                for k in range(len(edges) - 1)
            ]
            agr["corr_per_interval_median"] = _nanmedian(per)
            entry["agreement"] = agr
        method_summary[m] = entry

    matrix_inputs = dict(pooled)
    if ref_pooled is not None:
        matrix_inputs["real"] = ref_pooled
    pw_names, iou_m = em.pairwise_matrix({k: v.count for k, v in matrix_inputs.items()}, em.iou)
    _, corr_m = em.pairwise_matrix(
        {k: v.net for k, v in matrix_inputs.items()}, em.polarity_correlation
    )

    summary: dict[str, Any] = {
        "intervals": {
            "n": len(edges) - 1,
            "t_first_us": int(edges[0]),
            "t_last_us": int(edges[-1]),
            "duration_s": duration_s,
            "frame_size": str(frames.geometry),
            "output_size": str(out_geo),
            "pool": pool,
            "pooled_size": str(SensorGeometry(*_pooled_wh(out_geo, pool))),
        },
        "reference": None
        if reference is None or reference_events is None
        else {"totals": _stats(reference, durations), "sensor": str(reference_events.sensor)},
        "calibration_target": None
        if target is None
        else {"mode": calibrate, "stat": stat, "target": target, "target_rate": target_rate},
        "methods": method_summary,
        "pairwise": {
            "names": pw_names,
            "iou": _matrix_json(iou_m),
            "corr": _matrix_json(corr_m),
        },
    }
    return CompareResult(summary, rows, runs, reference, edges)


def _pooled_wh(geo: SensorGeometry, pool: int) -> tuple[int, int]:
    return -(-geo.width // pool), -(-geo.height // pool)


def _nanmedian(values: Sequence[float]) -> float:
    v = np.asarray([x for x in values if not math.isnan(x)], np.float64)
    return float(np.median(v)) if v.size else math.nan


def _matrix_json(m: NDArray[np.float64]) -> list[list[float | None]]:
    return [[None if math.isnan(x) else float(x) for x in row] for row in m]
