"""``nrtool bench trial``: wall time of one 12 s Task 1 closed-loop trial with SNN feedback.

The trial: paper scenario 12 (Task 1, Empty, yellow-black spiky sphere) with the ``snn``
feedback (M1 → erosion → C-SNN → FST → potential field) under the ``realtime`` schedule, exactly
12 s of simulated time (the goal tolerance is set to 1 µm so the trial never stops early; the
paper's mean Task 1 execution time is 12.5 s), on one core: OpenCV and numba are limited to one
thread (torch is not used by the CPU backend; if it is loaded, it is limited too). The first
trial of the process is a warm-up (numba cache loads, asset generation) and is not timed.

Rows (median over the repetitions):

* ``snn`` — the trial with SNN feedback and the ``tuned_task1`` set (camera 160×120, the
  goal's configuration); ``baseline_s`` = 12 s, the paper's real-time Gazebo trial, so
  ``ratio`` = 12 s / wall is the speed-up over real time;
* ``snn-v3`` — the same with ``tuned_task1_v3``, the set that meets the fidelity target: the
  camera renders 320×240 (4× the pixels, so TinyRenderer dominates even more);
* ``none`` — the same 12 s with the baseline (no feedback, nothing rendered), for scale.

Columns: ``wall_s`` (the whole trial including scene building), the per-stage sums
``render_s``, ``emulate_s``, ``snn_s``, ``decode_s``, ``control_s``, ``physics_s``,
``collision_s`` and ``other_s`` (scene building, bookkeeping), the number of rendered frames and
perception iterations, and the mean per perception iteration ``perception_ms`` (emulate + SNN +
decode, the paper's 0.150 s pipeline latency row).
"""

from __future__ import annotations

import statistics
import sys
from typing import Any

__all__ = ["SIM_S", "run", "trial_once"]

SIM_S = 12.0  # simulated seconds of the benchmark trial
STAGES = ("render", "emulate", "snn", "decode", "control", "physics", "collision")


def _single_thread() -> None:
    import cv2
    import numba

    cv2.setNumThreads(1)
    numba.set_num_threads(1)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def trial_once(feedback: str, sim_s: float, params: str | None = "tuned_task1") -> dict[str, Any]:
    """Run the benchmark trial once; return wall time and the per-stage breakdown."""
    from nrtool.experiments.scenarios import get_scenario
    from nrtool.experiments.trial import build_trial, run_setup

    setup = build_trial(
        get_scenario("12"), feedback, params, 0,
        overrides=[f"motion.timeout_s={sim_s}", "motion.delta_g=1e-6"],
    )  # fmt: skip
    r = run_setup(setup)
    row: dict[str, Any] = {"wall_s": r.wall_s, "sim_s": float(r.trajectory.t[-1])}
    for k in STAGES:
        row[f"{k}_s"] = r.timings_s[k]
    row["other_s"] = r.wall_s - sum(r.timings_s.values())
    row["frames"] = r.calls["render"]
    row["perception_calls"] = max(r.calls["emulate"], r.calls["snn"])
    n = row["perception_calls"]
    row["perception_ms"] = (
        1e3 * sum(r.timings_s[k] for k in ("emulate", "snn", "decode")) / n if n else 0.0
    )
    return row


def _median_row(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k in rows[0]:
        vals = [r[k] for r in rows]
        out[k] = statistics.median(vals) if isinstance(vals[0], float) else vals[0]
    return out


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Benchmark rows (module docstring); ``quick``: a 3 s trial, one repetition."""
    _single_thread()
    sim_s = 3.0 if quick else SIM_S
    reps = 1 if quick else 3
    trial_once("snn", 1.0)  # warm-up: numba cache, assets
    out = []
    for name, fb, params in (
        ("snn", "snn", "tuned_task1"),
        ("snn-v3", "snn", "tuned_task1_v3"),
        ("none", "none", "tuned_task1"),
    ):
        row = _median_row([trial_once(fb, sim_s, params) for _ in range(reps)])
        row = {"trial": name, "params": params, "reps": reps, **row}
        row["baseline"] = "real time (paper, Gazebo)"
        row["baseline_s"] = row["sim_s"]
        row["ratio"] = row["sim_s"] / row["wall_s"] if row["wall_s"] > 0 else 0.0
        out.append(row)
    return out
