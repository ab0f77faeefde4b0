"""θ per emulation method for recipes/paper/methods_s30.toml, calibrated on a tuning scenario.

The paper ran M1–M5 in the closed loop and "adjusted some θ thresholds" without giving them.
nrtool's rule: on the camera frames of one closed-loop trial of **tuning** scenario 1 (SNN
feedback, the validated set ``paper-sim``, seed 0; never a testing scenario), each method's θ is
the one whose total event count over all consecutive frame pairs matches M1's at the set's θ
(:func:`nrtool.experiments.compare.calibrate_theta`, bisection within
:data:`nrtool.experiments.compare.THETA_RANGES`). Run::

    nrtool replay-trial --scenario 1 --feedback snn --seed 0 -o /tmp/s1
    python benchmarks/calibrate_methods.py /tmp/s1/recording.h5

and copy the printed θ values into the recipe's ``[variants]``.
"""

from __future__ import annotations

import sys

from nrtool.experiments.compare import calibrate_theta, emulate_intervals
from nrtool.experiments.params import load_params
from nrtool.io import open_recording


def main(path: str) -> None:
    """Print the calibrated θ per method for the frames of ``path``."""
    with open_recording(path) as rec:
        frames = rec.read_frames()
    theta_m1 = float(load_params("paper-sim")["emulate"]["theta"])
    target = emulate_intervals(frames, "m1", {"theta": theta_m1}).total_events
    print(f"{len(frames)} frames; M1 θ={theta_m1:g}: {target} events")
    for method in ("m2", "m3", "m4", "m5", "dvs"):
        res = calibrate_theta(
            lambda th, m=method: emulate_intervals(frames, m, {"theta": th}).total_events,
            method,
            float(target),
        )
        print(f"{method}: theta = {res.theta:.6g}  ({res.achieved} events, {res.evaluations} runs)")


if __name__ == "__main__":
    main(sys.argv[1])
