"""Emulator comparison harness: several methods on identical frames, against real events.

What ``nrtool compare-methods`` runs (``peers.md`` §4 items 2–3; the paper's "Testing Real Event
Camera Data"):

1. **Frames and reference.** The frames of ``INPUT`` (any recording with a frame stream) in the
   ``--start``/``--stop`` window are read once. The reference is the event stream of a separate
   ``--reference`` recording, or else ``INPUT``'s own event stream (a DAVIS recording with APS
   frames and DVS events), or none. Frames and reference events are assumed to share a clock.
2. **Intervals.** Consecutive frames ``t_0 < … < t_n`` define ``n`` intervals
   ``(t_k, t_{k+1}]``. M0–M4 give one event image per interval (the transition to frame
   ``k + 1``); M5's extra image of the first frame is dropped; the DVS model's events in
   ``(t_k, t_{k+1}]`` are binned into interval k. Real events are binned on the same intervals,
   ``(t_k, t_{k+1}]`` — the windows of
   :func:`nrtool.transforms.event_image.event_images_from_events` shifted by 1 µs, because
   emulated events carry the time of the frame that ends their interval (only events exactly
   on a frame time move; a reference made by an emulator then lines up exactly) — keeping per
   pixel the **net polarity** #ON − #OFF and the **event count** #ON + #OFF rather than one
   label, so that a sensor firing several events per pixel is compared by its net polarity; an
   emulated image is the one-event-per-pixel case (net = label). When the output size differs
   from a sensor, event coordinates are mapped to the output cell containing them (as the
   pipeline maps DVS-model events; OR-pooling for the masks).
3. **Statistics** per interval and in total, for every method and the reference
   (:mod:`nrtool.metrics.events`): event count, ON fraction, events/s, active-pixel fraction.
   M0–M5 emit one event per active pixel; the DVS model and real sensors may emit several.
4. **Agreement with the reference**, after optional pooling by ``pool`` × ``pool`` blocks (sums
   of net polarity and counts: tolerates sub-pixel misalignment): Pearson correlation of the
   per-pixel net polarity, IoU/precision/recall of the active masks, polarity agreement (same
   sign of the net polarity) on pixels active in both, and the event-count ratio
   emulated/real. **Between methods** (and the reference): a matrix of IoU and correlation.
5. **Calibration** (``calibrate``): per method, θ is searched so that the total emulated event
   count matches the reference's (``"rate"``; or ``target_rate`` events/s × duration without a
   reference), or so that the number of active pixels matches the reference's (``"active"``, an
   addition: frame-difference methods emit at most one event per pixel and interval, so a
   sensor that fires several events per pixel is only matched in activity). Integer-θ methods
   (M0 linear, M1, M2: 0…255; M5: 4…255) use bisection on the integers; the others bisect on a
   log scale (M0 log, M3, M4: 10⁻³…5 ln units; dvs: 0.01…2). Counts fall as θ rises; the θ
   whose count is closest to the target is kept, and ``converged`` says whether it is within
   ``tolerance`` (relative) — a target outside the reachable range stops at the bound.

Defaults that differ from ``nrtool emulate``: M5 starts its reference from the first frame
(``m5_ref_init = "first_frame"``), because the parity start at R₀ = 128 makes a burst of
start-up events that no camera produces; ``--set m5.m5_ref_init=constant`` restores it.

Every random draw (the DVS model's mismatch and noise) comes from ``stage_rng(seed, "compare",
method)``, fresh for every emulation run, so one seed gives identical results and the
calibration search sees a deterministic count for each θ.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.frames import FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.core.seeding import stage_rng
from nrtool.errors import ConfigError, ReaderError, WriterError
from nrtool.metrics import events as em

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "DEFAULT_METHODS",
    "CalibrationResult",
    "CompareResult",
    "MethodRun",
    "bin_reference",
    "calibrate_theta",
    "compare_frames",
    "compare_methods",
    "emulate_intervals",
    "parse_method_overrides",
    "result_files",
    "write_results",
]

CalibrateMode = Literal["none", "rate", "active"]
CALIBRATE_MODES: tuple[str, ...] = ("none", "rate", "active")
DEFAULT_METHODS: tuple[str, ...] = ("m1", "m2", "m3", "m4", "m5", "dvs")

#: Harness defaults per method (applied before ``--set`` overrides; see the module docstring).
HARNESS_DEFAULTS: dict[str, dict[str, Any]] = {"m5": {"m5_ref_init": "first_frame"}}

#: Search ranges of θ: (low, high, integer).
THETA_RANGES: dict[str, tuple[float, float, bool]] = {
    "m0": (0.0, 255.0, True),
    "m1": (0.0, 255.0, True),
    "m2": (0.0, 255.0, True),
    "m3": (1e-3, 5.0, False),
    "m4": (1e-3, 5.0, False),
    "m5": (4.0, 255.0, True),
    "dvs": (0.01, 2.0, False),
}

#: Guard on the frames held in memory (the calibration re-emulates them many times).
MAX_FRAME_BYTES = 4 << 30

#: Files of a result directory.
RESULT_FILES = (
    "summary.json",
    "per_interval.csv",
    "agreement.png",
    "event_counts.png",
    "pairwise.png",
    "examples.png",
)


# ------------------------------------------------------------------------------ data types
@dataclass(frozen=True, slots=True)
class MethodRun:
    """One method's (or the reference's) per-pixel activity on the comparison intervals.

    Attributes:
        name: method name (``"real"`` for the reference).
        net: int32, shape (n, H, W), net polarity #ON − #OFF per interval and output pixel.
        count: int32, shape (n, H, W), events per interval and output pixel.
        n_on: int64, shape (n,), ON events per interval.
        n_off: int64, shape (n,), OFF events per interval.
        params: the method's full config (empty for the reference).
    """

    name: str
    net: NDArray[np.int32]
    count: NDArray[np.int32]
    n_on: NDArray[np.int64]
    n_off: NDArray[np.int64]
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def n_events(self) -> NDArray[np.int64]:
        """Events per interval, int64 (n,)."""
        return self.n_on + self.n_off

    @property
    def total_events(self) -> int:
        """Events over all intervals."""
        return int(self.n_events.sum())

    @property
    def total_active(self) -> int:
        """Active pixels summed over the intervals."""
        return int(np.count_nonzero(self.count))

    def labels(self) -> NDArray[np.int8]:
        """Event images, int8 (n, H, W): +1 where any ON event, else −1 where any OFF (ON wins)."""
        n_on2 = self.count.astype(np.int64) + self.net  # 2·#ON
        return np.where(n_on2 > 0, 1, np.where(self.count > 0, -1, 0)).astype(np.int8)


@dataclass(frozen=True, slots=True)
class CalibrationResult:
    """Outcome of a θ search.

    Attributes:
        method: method name.
        stat: ``"rate"`` (event count) or ``"active"`` (active pixels).
        target: the count aimed at.
        theta: the chosen θ.
        achieved: its count.
        converged: ``|achieved − target| <= tolerance · target``.
        evaluations: emulation runs made.
        history: ``(θ, count)`` of every run, in order.
    """

    method: str
    stat: str
    target: float
    theta: float
    achieved: int
    converged: bool
    evaluations: int
    history: tuple[tuple[float, int], ...]

    def to_json(self) -> dict[str, Any]:
        """JSON object of the summary."""
        return {
            "stat": self.stat,
            "target": self.target,
            "theta": self.theta,
            "achieved": self.achieved,
            "relative_error": _rel_err(self.achieved, self.target),
            "converged": self.converged,
            "evaluations": self.evaluations,
            "history": [[t, c] for t, c in self.history],
        }


@dataclass(frozen=True, slots=True)
class CompareResult:
    """Everything :func:`compare_methods` computed.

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


def _check_methods(methods: Sequence[str]) -> list[str]:
    from nrtool.emulate import EMULATORS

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


# ---------------------------------------------------------------------------- emulation
def _frames_geometry(frames: FrameStream) -> SensorGeometry:
    return frames.geometry


def _accumulate(
    events: EventArray, edges: NDArray[np.int64], out: SensorGeometry
) -> tuple[NDArray[np.int32], NDArray[np.int32], NDArray[np.int64], NDArray[np.int64]]:
    """Per-interval net polarity and counts of ``events`` in ``[edges[k], edges[k+1])``."""
    n = len(edges) - 1
    h, w = out.shape
    b = np.searchsorted(edges, events.t, side="right") - 1
    ok = (b >= 0) & (b < n)
    x = events.x[ok].astype(np.int64)
    y = events.y[ok].astype(np.int64)
    if events.sensor != out:
        x = (x * out.width) // events.sensor.width
        y = (y * out.height) // events.sensor.height
    p = events.p[ok]
    flat = b[ok] * (h * w) + y * w + x
    size = n * h * w
    count = np.bincount(flat, minlength=size).astype(np.int32).reshape(n, h, w)
    on = np.bincount(flat[p == 1], minlength=size).astype(np.int32).reshape(n, h, w)
    net = (2 * on - count).astype(np.int32)
    n_on = np.bincount(b[ok][p == 1], minlength=n).astype(np.int64)
    n_off = np.bincount(b[ok][p == 0], minlength=n).astype(np.int64)
    return net, count, n_on, n_off


def emulate_intervals(
    frames: FrameStream,
    method: str,
    params: Mapping[str, Any] | None = None,
    overrides: Iterable[str] = (),
    *,
    seed: int = 0,
    size: SensorGeometry | None = None,
) -> MethodRun:
    """Emulate ``frames`` with one method; activity per interval ``(t_k, t_{k+1}]``.

    Args:
        frames: at least two frames (BGR, RGB or gray), increasing timestamps.
        method: emulator registry name.
        params: config values (harness defaults are not added here).
        overrides: ``KEY=VALUE`` strings on top of ``params``.
        seed: root seed; the generator is ``stage_rng(seed, "compare", method)``.
        size: output sensor size (OR-pooling of M0–M5 images, coordinate mapping of the DVS
            model's events); None keeps the frame size.

    Returns:
        A :class:`MethodRun` with ``len(frames) − 1`` intervals.
    """
    from nrtool.emulate import emulate_chunks, make_emulator

    key = method.strip().lower()
    emu = make_emulator(key, dict(params or {}), stage_rng(seed, "compare", key), overrides)
    out_geo = size or frames.geometry
    chunks = list(emulate_chunks(frames, emu, size=out_geo))
    t = np.asarray(frames.t, np.int64)
    n = len(t) - 1
    if hasattr(emu, "step_events"):
        ev = EventArray.concat([c.events for c in chunks])
        # The model's events of interval k lie in (t_k, t_{k+1}]: bin on edges shifted by 1 µs.
        net, count, n_on, n_off = _accumulate(ev, t + 1, out_geo)
    else:
        imgs = np.concatenate([c.images.images for c in chunks])
        stamps = np.concatenate([c.images.t for c in chunks])
        if emu.emits_first:
            imgs, stamps = imgs[1:], stamps[1:]
        if len(imgs) != n or not np.array_equal(stamps, t[1:]):
            msg = f"{key}: expected one event image per frame interval"  # pragma: no cover
            raise RuntimeError(msg)
        net = imgs.astype(np.int32)
        count = (imgs != 0).astype(np.int32)
        n_on = np.count_nonzero(imgs > 0, axis=(1, 2)).astype(np.int64)
        n_off = np.count_nonzero(imgs < 0, axis=(1, 2)).astype(np.int64)
    return MethodRun(key, net, count, n_on, n_off, emu.config.model_dump(mode="json"))


def bin_reference(
    events: EventArray, edges_us: NDArray[np.int64], size: SensorGeometry | None = None
) -> MethodRun:
    """Bin real events on the frame intervals ``(edges[k], edges[k+1]]``.

    Args:
        events: time-sorted events.
        edges_us: int64 µs, shape (n + 1,), frame times.
        size: output size; event coordinates are mapped to it when it differs from the sensor.

    Returns:
        The reference as a :class:`MethodRun` named ``"real"``.
    """
    edges = np.asarray(edges_us, np.int64)
    if edges.ndim != 1 or len(edges) < 2 or bool(np.any(np.diff(edges) <= 0)):
        msg = "edges_us must be 1-D, increasing, with at least two entries"
        raise ValueError(msg)
    # (t_k, t_{k+1}]: the convention of emulated events (stamped with the current frame).
    net, count, n_on, n_off = _accumulate(events, edges + 1, size or events.sensor)
    return MethodRun("real", net, count, n_on, n_off)


# --------------------------------------------------------------------------- calibration
def _rel_err(achieved: float, target: float) -> float:
    return abs(achieved - target) / target if target > 0 else math.nan


def calibrate_theta(
    evaluate: Callable[[float], int],
    method: str,
    target: float,
    *,
    stat: str = "rate",
    tolerance: float = 0.02,
    max_evaluations: int = 24,
    theta_range: tuple[float, float, bool] | None = None,
) -> CalibrationResult:
    """Find θ whose count ``evaluate(θ)`` (non-increasing in θ) is closest to ``target``.

    Args:
        evaluate: θ → count (events or active pixels) of one emulation run.
        method: method name (selects :data:`THETA_RANGES` unless ``theta_range`` is given).
        target: count to match (> 0).
        stat: label stored in the result.
        tolerance: relative tolerance that counts as converged.
        max_evaluations: cap on emulation runs.
        theta_range: ``(low, high, integer)`` search range.

    Returns:
        The best θ found (the closest count; ties: the larger θ).

    Raises:
        ConfigError: ``target`` is not positive.
    """
    if not target > 0:
        msg = f"calibration target must be > 0 events, got {target:g}"
        raise ConfigError(msg)
    lo, hi, integer = theta_range or THETA_RANGES[method]
    history: list[tuple[float, int]] = []
    cache: dict[float, int] = {}

    def run(theta: float) -> int:
        theta = float(round(theta)) if integer else float(theta)
        if theta not in cache:
            cache[theta] = int(evaluate(theta))
            history.append((theta, cache[theta]))
        return cache[theta]

    def done(count: int) -> bool:
        return abs(count - target) <= tolerance * target

    c_lo, c_hi = run(lo), run(hi)
    if not done(c_lo) and not done(c_hi) and c_lo > target > c_hi:
        a, b = lo, hi
        while len(history) < max_evaluations:
            if integer:
                if b - a <= 1:
                    break
                mid = float((int(a) + int(b)) // 2)
            else:
                # Log-scale bisection: thresholds span decades (θ ≥ low > 0 here).
                mid = math.sqrt(a * b) if a > 0 else (a + b) / 2
                if (b - a) <= 1e-4 * b:
                    break
            c = run(mid)
            if done(c):
                break
            if c > target:
                a = mid
            else:
                b = mid
    best_theta, best_count = min(history, key=lambda tc: (abs(tc[1] - target), -tc[0]))
    return CalibrationResult(
        method,
        stat,
        float(target),
        best_theta,
        best_count,
        bool(done(best_count)),
        len(history),
        tuple(history),
    )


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
    names = _check_methods(methods)
    if calibrate not in CALIBRATE_MODES:
        msg = f"--calibrate: expected one of {', '.join(CALIBRATE_MODES)}, got {calibrate!r}"
        raise ConfigError(msg)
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

    from nrtool.emulate import make_emulator

    for m in names:
        # Validate every method's config before any work: errors stay one line, up front.
        make_emulator(m, dict(HARNESS_DEFAULTS.get(m, {})), None, ovr[m])

    runs: dict[str, MethodRun] = {}
    calib: dict[str, CalibrationResult] = {}
    for m in names:
        if on_method is not None:
            on_method(m)
        params = dict(HARNESS_DEFAULTS.get(m, {}))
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
                theta_range=_theta_range(m, params, ovr[m]),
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


def _theta_range(
    method: str, params: Mapping[str, Any], overrides: Sequence[str]
) -> tuple[float, float, bool]:
    lo, hi, integer = THETA_RANGES[method]
    if method == "m0":
        from nrtool.core.config import apply_overrides

        if apply_overrides(params, overrides).get("log", False) is True:
            return THETA_RANGES["m3"]
    return lo, hi, integer


def _pooled_wh(geo: SensorGeometry, pool: int) -> tuple[int, int]:
    return -(-geo.width // pool), -(-geo.height // pool)


def _nanmedian(values: Sequence[float]) -> float:
    v = np.asarray([x for x in values if not math.isnan(x)], np.float64)
    return float(np.median(v)) if v.size else math.nan


def _matrix_json(m: NDArray[np.float64]) -> list[list[float | None]]:
    return [[None if math.isnan(x) else float(x) for x in row] for row in m]


# --------------------------------------------------------------------------------- files
def _read_frames(
    path: Path, start_s: float | None, stop_s: float | None
) -> tuple[FrameStream, Any]:
    from nrtool.emulate.job import open_frames

    rec = open_frames(path)
    try:
        frames = _collect_frames(rec, path, start_s, stop_s)
    except BaseException:
        rec.close()
        raise
    return frames, rec


def _collect_frames(
    rec: Any, path: Path, start_s: float | None, stop_s: float | None
) -> FrameStream:
    info = rec.streams_of("frames")[0]
    t0 = info.t_start_us or 0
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


def _read_reference(rec: Any, path: Path, t0: int, t1: int) -> EventArray:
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
        start_s: start, seconds from the first frame.
        stop_s: stop (exclusive), seconds from the first frame.
        set_items: ``METHOD.KEY=VALUE`` overrides.
        seed: root seed.
        tolerance: relative calibration tolerance.
        on_method: progress callback.

    Raises:
        NrtoolError: bad input or options (one-line messages).
    """
    from nrtool.emulate.job import source_digest
    from nrtool.io import open_recording

    t_wall = time.perf_counter()
    src = Path(input_path)
    names = _check_methods(methods)
    ovr = parse_method_overrides(set_items, names)
    if start_s is not None and stop_s is not None and stop_s <= start_s:
        msg = f"--stop ({stop_s} s) must be after --start ({start_s} s)"
        raise ConfigError(msg)
    frames, rec = _read_frames(src, start_s, stop_s)
    ref_events: EventArray | None = None
    ref_info: dict[str, Any] | None = None
    try:
        t0, t1 = int(frames.t[0]), int(frames.t[-1])
        if reference_path is not None:
            rp = Path(reference_path)
            with open_recording(rp) as rref:
                ref_events = _read_reference(rref, rp, t0, t1)
                ref_info = {"path": str(rp), "format": rref.format, "source": "--reference"}
            ref_info["sha256"] = source_digest(rp)
        elif rec.streams_of("events"):
            ref_events = _read_reference(rec, src, t0, t1)
            ref_info = {"path": str(src), "format": rec.format, "source": "input"}
        input_info = {"path": str(src), "format": rec.format, "sha256": source_digest(src)}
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
    from nrtool import __version__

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
            "harness_defaults": HARNESS_DEFAULTS,
        },
        "seed": seed,
    }
    summary = {**head, **s, "wall_s": round(time.perf_counter() - t_wall, 3)}
    return CompareResult(summary, result.rows, result.runs, result.reference, result.edges_us)


def result_files(out_dir: str | Path) -> list[Path]:
    """The files :func:`write_results` writes into ``out_dir``."""
    d = Path(out_dir)
    return [d / name for name in RESULT_FILES]


def _json_safe(obj: Any) -> Any:
    if isinstance(obj, float):
        return None if math.isnan(obj) or math.isinf(obj) else obj
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        return _json_safe(obj.item())
    return obj


def summary_json(result: CompareResult) -> str:
    """``summary.json`` text (NaN → null, sorted keys kept in insertion order)."""
    return json.dumps(_json_safe(result.summary), indent=2, allow_nan=False) + "\n"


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

    def put(path: Path, write: Callable[[Path], object]) -> None:
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.partial{path.suffix}")
        try:
            write(tmp)
            tmp.replace(path)
        except OSError as err:
            tmp.unlink(missing_ok=True)
            msg = f"{path}: cannot write: {err.strerror}"
            raise WriterError(msg) from None
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        written.append(path)

    text = summary_json(result)
    put(targets[0], lambda p: p.write_text(text))
    table = per_interval_csv(result)
    put(targets[1], lambda p: p.write_text(table))
    if figures:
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
            put(path, partial(plots.save_figure, fig))
    return written


def _example_interval(result: CompareResult) -> int:
    """The interval with the most real events (or the most emulated ones without a reference)."""
    if result.reference is not None and result.reference.total_events > 0:
        return int(np.argmax(result.reference.n_events))
    tot = sum(
        (r.n_events for r in result.runs.values()), np.zeros(len(result.edges_us) - 1, np.int64)
    )
    return int(np.argmax(tot)) if len(tot) else 0
