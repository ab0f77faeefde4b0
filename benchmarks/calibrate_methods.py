"""θ per emulation method for recipes/paper/methods_s30.toml, calibrated on a tuning scenario.

The paper ran M1–M5 in the closed loop and "adjusted some θ thresholds" without giving them.
nrtool's rule: on the camera frames of one closed-loop trial of **tuning** scenario 1 (SNN
feedback, the validated set ``paper-sim``, seed 0; never a testing scenario), each method's θ is
the one whose **SNN input** — the event images after paper-sim's erosion and resize, summed as
active input pixels over all consecutive frame pairs — matches M1's at the set's θ
(:func:`nrtool.experiments.calibration.calibrate_theta`: bisection within each method's
declared ``capabilities.theta`` range). Matching what reaches the network, not the raw
event count, is the point: blurred (M2) or log (M3, M4) images keep different shares of their
events through the erosion, and the closed loop only ever sees what is left. The raw event
counts at the chosen θ are printed too. Run::

    nrtool replay-trial --scenario 1 --feedback snn --seed 0 -o /tmp/s1
    python benchmarks/calibrate_methods.py /tmp/s1/recording.h5

and copy the printed θ values into the recipe's ``[variants]``.
"""

from __future__ import annotations

import sys

import numpy as np

from nrtool.core.frames import FrameStream
from nrtool.experiments.calibration import calibrate_theta
from nrtool.experiments.compare_intervals import emulate_intervals
from nrtool.experiments.params import resolve_params
from nrtool.io import open_recording
from nrtool.snn.config import SnnConfig
from nrtool.snn.runner import preprocess


def snn_input_pixels(
    frames: FrameStream, method: str, theta: float, snn_cfg: SnnConfig
) -> tuple[int, int]:
    """(active SNN input pixels, raw events) of ``method`` at ``theta`` over every frame pair."""
    run = emulate_intervals(frames, method, {"theta": theta})
    px = 0
    for im in run.labels():
        px += int(np.count_nonzero(preprocess(im, snn_cfg)))
    return px, run.total_events


def main(path: str) -> None:
    """Print the calibrated θ per method for the frames of ``path``."""
    with open_recording(path) as rec:
        frames = rec.read_frames()
    res = resolve_params("paper-sim")
    snn_cfg = res.feedback.snn
    theta_m1 = float(res.feedback.emulate["theta"])
    target, events = snn_input_pixels(frames, "m1", theta_m1, snn_cfg)
    print(f"{len(frames)} frames; M1 θ={theta_m1:g}: {target} SNN input pixels ({events} events)")
    for method in ("m2", "m3", "m4", "m5", "dvs"):

        def pixels(th: float, m: str = method) -> int:
            return snn_input_pixels(frames, m, th, snn_cfg)[0]

        cal = calibrate_theta(
            pixels,
            method,
            float(target),
            stat="active",
        )
        _, ev = snn_input_pixels(frames, method, cal.theta, snn_cfg)
        print(
            f"{method}: theta = {cal.theta:.6g}  ({cal.achieved} SNN input pixels, {ev} events, "
            f"{cal.evaluations} runs)"
        )


if __name__ == "__main__":
    main(sys.argv[1])
