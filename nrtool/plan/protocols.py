"""Interfaces between planning, perception and the closed loop.

Two protocols connect the stages without importing each other:

* :class:`CouplingTerm` — movement_primitives' ``coupling(y, yd) -> (cd, cdd)``: an additive
  velocity and acceleration term for the DMP. The decoded potential field can be exposed this
  way (``decode/potential_field.py``); the DMP adds ``cdd`` to its acceleration exactly like the
  paper's φ (``algorithms.md`` §9.1).
* :class:`Feedback` — the φ source the closed loop (``nrtool.sim.loop``) calls. One call is one
  perception iteration: it receives the camera frames rendered since its previous call (BGR
  uint8, µs timestamps, in time order), emulates events from all of them in order (carrying the
  emulator state), runs the SNN and the decoder on the **newest** event image, and returns φ in
  the robot's base-aligned EE frame (``algorithms.md`` §0, §8.3: clipped, history-averaged and
  transformed by ``T_camera→ee``) together with the wall time each stage took.

Which frames the loop renders is the feedback's :attr:`Feedback.frame_policy`:

* ``"none"``  — the feedback does not look at images (baseline); the loop renders nothing.
* ``"pair"``  — a stateless frame-differencing emulator (M0–M4): for each perception iteration
  the loop renders only the previous camera tick and the newest one, so that the newest event
  image is exact while the frames in between are never rendered ("render only the frames that
  are used").
* ``"all"``   — a stateful emulator (M5 pyDVS): every camera tick is rendered and passed.

Scheduling (``algorithms.md`` §1) is the loop's business, not the feedback's: in ``realtime``
mode a call happens every SNN period on the newest frames and its φ becomes usable ``latency``
seconds after the source frame; in ``synchronous`` mode every camera frame is processed at once.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from nrtool.core.frames import FrameStream

__all__ = [
    "CouplingTerm",
    "Feedback",
    "FeedbackResult",
    "FramePolicy",
    "ZeroFeedback",
]

FramePolicy = Literal["none", "pair", "all"]


@runtime_checkable
class CouplingTerm(Protocol):
    """An additive DMP coupling term (movement_primitives' API)."""

    def coupling(
        self, y: NDArray[np.float64], yd: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Return the coupling velocity and acceleration for the current DMP state.

        Args:
            y: float64, shape (3,), DMP position [m].
            yd: float64, shape (3,), DMP velocity [m/s in DMP time].

        Returns:
            ``(cd, cdd)``: float64 shape (3,) each; velocity [m/s] and acceleration [m/s²]
            coupling. The DMP of nrtool adds ``cdd`` like the external force φ and ignores
            ``cd`` unless it is non-zero (then it is added to the velocity update).
        """
        ...


@dataclass(frozen=True, slots=True)
class FeedbackResult:
    """Output of one perception iteration.

    Attributes:
        phi: float64, shape (3,): avoidance acceleration in the base-aligned EE frame
            (x forward, y left, z up), DMP acceleration units.
        timings_s: wall time per stage in seconds, keys among ``"emulate"``, ``"snn"``,
            ``"decode"`` (missing keys count as 0).
        info: scalar diagnostics (e.g. ``n_events``, ``n_obstacle_points``, ``n_spikes``).
    """

    phi: NDArray[np.float64]
    timings_s: Mapping[str, float] = field(default_factory=dict)
    info: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        phi = np.asarray(self.phi, dtype=np.float64)
        if phi.shape != (3,) or not bool(np.all(np.isfinite(phi))):
            msg = f"FeedbackResult.phi must be 3 finite floats, got {phi!r}"
            raise ValueError(msg)
        phi = phi.copy()
        phi.flags.writeable = False
        object.__setattr__(self, "phi", phi)


@runtime_checkable
class Feedback(Protocol):
    """A φ source for the closed loop (see the module docstring for the contract)."""

    @property
    def frame_policy(self) -> FramePolicy:
        """Which camera frames the loop must render and pass."""
        ...

    def reset(self) -> None:
        """Forget all state (emulator reference frame, SNN state, φ history) before a trial."""
        ...

    def __call__(self, frames: FrameStream) -> FeedbackResult:
        """Process the frames rendered since the previous call and return the newest φ.

        Args:
            frames: BGR uint8 frames ``(n, H, W, 3)`` with int64 µs timestamps (trial time,
                0 at the execution trigger), in time order, ``n ≥ 1`` (``n = 0`` only for
                ``frame_policy == "none"``).
        """
        ...


class ZeroFeedback:
    """The baseline (``feedback = "none"``): φ = 0, no images needed."""

    @property
    def frame_policy(self) -> FramePolicy:
        """The baseline needs no frames."""
        return "none"

    def reset(self) -> None:
        """Nothing to reset."""

    def __call__(self, frames: FrameStream) -> FeedbackResult:
        """Return φ = 0."""
        return FeedbackResult(np.zeros(3))
