"""The closed loop's recorder: collects what the steps produce into a trial's result parts.

:class:`TrialRecorder` takes every :class:`~nrtool.sim.stepper.StepOutput` in order and keeps
the control samples (the :class:`~nrtool.core.trajectory.Trajectory` rows), the frames kept for
a recording, one perception row per feedback call, the number of calls per stage and the
EE/obstacle overlap onsets. It times nothing (the stepper's :class:`~nrtool.core.timing.Stopwatch`
does) and never acts on the simulation.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.frames import FrameStream
from nrtool.core.trajectory import Trajectory
from nrtool.sim.camera import frames_to_stream
from nrtool.sim.collisions import OverlapCounter
from nrtool.sim.stepper import FEEDBACK_STAGES, STAGES, ControlSample, StepOutput

__all__ = ["TrialRecorder"]


class TrialRecorder:
    """Collects a trial's step outputs.

    Args:
        pair_names: ``"<EE link>|<obstacle>"`` of every overlap flag.
        dt_ctrl: control period [s] (the overlap duration per flagged sample).

    Attributes:
        samples: the control samples, in time order.
        info: per feedback call, its ``info`` plus ``t_s`` [s] and the per-call stage times
            ``<stage>_s`` [s] (the compute-time table's spread and its split by input need them
            call by call).
        calls: number of calls per stage (:data:`~nrtool.sim.stepper.STAGES`).
        overlaps: rising-edge counter over the samples' overlap flags.
    """

    def __init__(self, pair_names: tuple[str, ...], dt_ctrl: float) -> None:
        self.pair_names = pair_names
        self.dt_ctrl = dt_ctrl
        self.samples: list[ControlSample] = []
        self.info: list[dict[str, float]] = []
        self.calls = dict.fromkeys(STAGES, 0)
        self.overlaps = OverlapCounter(len(pair_names))
        self._frames: list[NDArray[np.uint8]] = []
        self._frame_t: list[int] = []

    def record(self, out: StepOutput) -> None:
        """Add one physics step's output."""
        calls = self.calls
        if out.rendered:
            calls["render"] += out.rendered
            for t_us, frame in out.kept:
                self._frame_t.append(t_us)
                self._frames.append(frame)
        for p in out.perceptions:
            res = p.result
            for k in FEEDBACK_STAGES:
                if k in res.timings_s:
                    calls[k] += 1
            per_call = {f"{k}_s": float(v) for k, v in res.timings_s.items()}
            self.info.append({"t_s": p.t_s, **dict(res.info), **per_call})
        if out.sample is not None:
            calls["collision"] += 1
            calls["control"] += 1
            self.overlaps.update(out.sample.overlap, self.dt_ctrl)
            self.samples.append(out.sample)
        if out.physics:
            calls["physics"] += 1

    def trajectory(
        self,
        *,
        start: NDArray[np.float64],
        goal: NDArray[np.float64],
        reason: str,
        meta: Mapping[str, Any],
    ) -> Trajectory:
        """The recorded samples as a :class:`Trajectory` (one row per control tick).

        Args:
            start: float64 (3,), the motion loop's start position [m].
            goal: float64 (3,), the task goal [m].
            reason: why the trial ended (``"goal"``/``"timeout"``).
            meta: the trajectory's metadata.
        """
        rows = self.samples

        def col(name: str) -> NDArray[np.float64]:
            return np.asarray([getattr(r, name) for r in rows])

        return Trajectory(
            t=col("t"),
            y=col("y"),
            y_target=col("y_target"),
            v_cmd=col("v_cmd"),
            phi=col("phi"),
            phi_decoded=col("phi_decoded"),
            safety_active=np.asarray([r.safety_active for r in rows], dtype=bool),
            overlap=np.asarray([r.overlap for r in rows], dtype=bool).reshape(
                len(rows), len(self.pair_names)
            ),
            q=col("q"),
            obstacle=col("obstacle"),
            start=start,
            goal=goal,
            reason=reason,
            pair_names=self.pair_names,
            meta=dict(meta),
        )

    def frame_stream(self) -> FrameStream:
        """The kept frames (uint8 (n, H, W, 3) BGR, int64 µs times)."""
        return frames_to_stream(self._frames, self._frame_t)
