"""``nrtool bench trial``: wall time of one 12 s Task 1 closed-loop trial, per renderer.

The trial: paper scenario 12 (Task 1, Empty, yellow-black spiky sphere) with the ``snn``
feedback (M1 → erosion → C-SNN → FST → potential field) under the ``realtime`` schedule, exactly
12 s of simulated time (the goal tolerance is set to 1 µm so the trial never stops early; the
paper's mean Task 1 execution time is 12.5 s), on one core: OpenCV and numba are limited to one
thread (torch is not used by the CPU backend; if it is loaded, it is limited too; Mesa's llvmpipe,
which the ``egl`` renderer uses on a CPU-only machine, gets ``LP_NUM_THREADS=1`` when unset). The
first trial of the process is a warm-up (numba cache loads, asset generation) and is not timed.

Rows (median over the repetitions), for each parameter set — ``paper-sim`` (the default set,
camera 320×240) and ``tuned_task1`` (160×120) — and each renderer (``camera.renderer``,
:mod:`nrtool.sim.camera`: ``tiny``, pybullet's TinyRenderer; ``raster``, the default, its image
model in numba; ``egl``, pybullet's eglRenderer plugin); ``default: true`` marks the default
set with the default renderer:

* ``wall_s`` — the whole trial including scene building; ``baseline_wall_s`` — the TinyRenderer
  trial of the same set in the same run (``baseline``), ``ratio`` = baseline / wall;
* the per-stage sums ``render_s``, ``emulate_s``, ``snn_s``, ``decode_s``, ``control_s``,
  ``physics_s``, ``collision_s`` and ``other_s`` (scene building, bookkeeping), the number of
  rendered frames and perception iterations, the mean per perception iteration
  ``perception_ms`` (emulate + SNN + decode) and ``realtime_ratio`` = simulated / wall time;
* the event statistics of the renderer on a **fixed** camera path (the baseline's path, which
  no rendering can change, :func:`fixed_path_statistics`): ``events_per_frame``,
  ``on_fraction``, ``input_pixels_obstacle`` and ``input_pixels_away`` (mean SNN input pixels
  per frame pair with the obstacle and with every obstacle moved 3 m away), and
  ``stats_rel_diff``, the largest relative difference of those four against TinyRenderer's.

A ``none`` row (the baseline feedback: nothing rendered) gives the physics + control floor.
If the EGL plugin cannot start, the ``egl`` rows say ``renderer: tiny`` (the camera's fallback)
and ``status`` explains it.
"""

from __future__ import annotations

import os
import statistics
import sys
from typing import Any

import numpy as np

from nrtool.core.seeding import stage_rng
from nrtool.emulate import make_emulator
from nrtool.experiments.scenarios import get_scenario
from nrtool.experiments.trial import build_trial, run_setup
from nrtool.snn.runner import preprocess

__all__ = ["BENCH_SETS", "SIM_S", "fixed_path_statistics", "run", "trial_once"]

SIM_S = 12.0  # simulated seconds of the benchmark trial
STAGES = ("render", "emulate", "snn", "decode", "control", "physics", "collision")
#: (parameter set, is the default) timed by the benchmark
BENCH_SETS: tuple[tuple[str, bool], ...] = (("paper-sim", True), ("tuned_task1", False))
#: TinyRenderer first: it is every row's baseline
RENDERER_NAMES = ("tiny", "raster", "egl")
_STATS = ("events_per_frame", "on_fraction", "input_pixels_obstacle", "input_pixels_away")


#: the renderer a trial uses when nothing says otherwise
DEFAULT_RENDERER = "raster"


def _single_thread() -> None:
    import cv2
    import numba

    cv2.setNumThreads(1)
    numba.set_num_threads(1)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    # llvmpipe reads it when the EGL context is created (after this call)
    os.environ.setdefault("LP_NUM_THREADS", "1")


def trial_once(
    feedback: str, sim_s: float, params: str | None = "paper-sim", renderer: str = DEFAULT_RENDERER
) -> dict[str, Any]:
    """Run the benchmark trial once; return wall time and the per-stage breakdown."""
    setup = build_trial(
        get_scenario("12"), feedback, params, 0,
        overrides=[f"motion.timeout_s={sim_s}", "motion.delta_g=1e-6",
                   f"camera.renderer={renderer}"],
    )  # fmt: skip
    r = run_setup(setup)
    row: dict[str, Any] = {
        "renderer": str(r.trajectory.meta.get("renderer", renderer)),
        "wall_s": r.wall_s,
        "sim_s": float(r.trajectory.t[-1]),
    }
    for k in STAGES:
        row[f"{k}_s"] = r.timings_s[k]
    row["other_s"] = r.wall_s - sum(r.timings_s.values())
    row["frames"] = r.calls["render"]
    row["perception_calls"] = max(r.calls["emulate"], r.calls["snn"])
    n = row["perception_calls"]
    row["perception_ms"] = (
        1e3 * sum(r.timings_s[k] for k in ("emulate", "snn", "decode")) / n if n else 0.0
    )
    row["realtime_ratio"] = row["sim_s"] / r.wall_s if r.wall_s > 0 else 0.0
    return row


def fixed_path_statistics(params: str, renderer: str, sim_s: float) -> dict[str, float]:
    """Event statistics of one renderer along the baseline path of scenario 12.

    The baseline (no feedback) ignores the camera, so its path is the same whatever renders
    it; every camera tick is rendered (``render_all_ticks``), emulated with the set's method and
    θ frame pair by frame pair, and preprocessed like the SNN input (erosion, resize).

    Returns:
        ``events_per_frame`` (mean events per frame pair), ``on_fraction`` (ON share of all
        events), ``input_pixels_obstacle`` / ``input_pixels_away`` (mean active SNN input
        pixels per pair with the scenario's obstacle / with every obstacle 3 m away).
    """
    out: dict[str, float] = {}
    for away in (False, True):
        setup = build_trial(
            get_scenario("12"), "none", params, 0,
            overrides=[f"motion.timeout_s={sim_s}", "motion.delta_g=1e-6",
                       f"camera.renderer={renderer}"],
            obstacles_away=away,
        )  # fmt: skip
        res = run_setup(setup, record_frames=True, render_all_ticks=True)
        fcfg = setup.resolved.feedback
        emu = make_emulator(fcfg.method.lower(), dict(fcfg.emulate), stage_rng(0, "emulate"))
        if res.frames is None:  # record_frames=True keeps every rendered frame
            msg = "the benchmark trial kept no frames"
            raise RuntimeError(msg)
        frames, ts = res.frames.frames, res.frames.t
        n_on = n_off = pixels = 0
        for i in range(1, len(frames)):
            state = emu.init_state(frames[i - 1], int(ts[i - 1]))
            image, _ = emu.step(frames[i], state, int(ts[i]))
            n_on += int(np.count_nonzero(image > 0))
            n_off += int(np.count_nonzero(image < 0))
            pixels += int(np.count_nonzero(preprocess(image, fcfg.snn)))
        pairs = max(1, len(frames) - 1)
        out["input_pixels_away" if away else "input_pixels_obstacle"] = pixels / pairs
        if not away:
            out["events_per_frame"] = (n_on + n_off) / pairs
            out["on_fraction"] = n_on / (n_on + n_off) if n_on + n_off else 0.0
    return out


def _median_row(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k in rows[0]:
        vals = [r[k] for r in rows]
        out[k] = statistics.median(vals) if isinstance(vals[0], float) else vals[0]
    return out


def _rel_diff(a: dict[str, float], b: dict[str, float]) -> float:
    return max(abs(a[k] - b[k]) / max(abs(b[k]), 1e-9) for k in _STATS)


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Benchmark rows (module docstring); ``quick``: a 3 s trial, one repetition."""
    _single_thread()
    sim_s = 3.0 if quick else SIM_S
    reps = 1 if quick else 3
    trial_once("snn", 1.0)  # warm-up: numba cache, assets
    out: list[dict[str, Any]] = []
    for params, default in BENCH_SETS:
        base: dict[str, Any] = {}
        base_stats: dict[str, float] = {}
        for renderer in RENDERER_NAMES:
            row = _median_row([trial_once("snn", sim_s, params, renderer) for _ in range(reps)])
            stats = fixed_path_statistics(params, renderer, sim_s)
            if renderer == "tiny":
                base, base_stats = row, stats
            row = {
                "trial": f"snn/{renderer}",
                "params": params,
                "default": default and renderer == DEFAULT_RENDERER,
                "reps": reps,
                **row,
                "baseline": "TinyRenderer, same set, same run",
                "baseline_wall_s": base["wall_s"],
                "ratio": base["wall_s"] / row["wall_s"] if row["wall_s"] > 0 else 0.0,
                **stats,
                "stats_rel_diff": _rel_diff(stats, base_stats),
            }
            if row["renderer"] != renderer:
                row["status"] = f"{renderer} unavailable: rendered with {row['renderer']}"
            out.append(row)
    row = _median_row([trial_once("none", sim_s, "paper-sim") for _ in range(reps)])
    out.append(
        {
            "trial": "none",
            "params": "paper-sim",
            "default": False,
            "reps": reps,
            **row,
            "baseline": "TinyRenderer SNN trial, paper-sim, same run",
            "baseline_wall_s": out[0]["wall_s"],
            "ratio": out[0]["wall_s"] / row["wall_s"] if row["wall_s"] > 0 else 0.0,
        }
    )
    return out
