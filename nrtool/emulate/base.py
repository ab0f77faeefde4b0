"""The emulator contract: a frozen config, an explicit state and a pure step (``design.md`` §2.4).

Every emulation method is a class registered in :data:`nrtool.emulate.EMULATORS` with

* ``Config``: its frozen :class:`EmulatorConfig` subclass (defaults from ``algorithms.md`` §2/§11);
* ``init_state(first_frame, t_us) -> state``: the state after seeing the first frame;
* ``step(frame, state, t_us) -> (event_image, state)``: the event image of the transition to
  ``frame`` and the next state; the input state is never modified, so a state can be replayed.

Frames are BGR ``uint8 (H, W, 3)`` (``algorithms.md`` §0). Event images are canonical
``int8 (H, W)``: +1 ON, −1 OFF, 0 none. Frame-difference methods (M0–M4) give one image per
frame pair; stateful M5 also gives one for the first frame (``emits_first``). The DVS model
(:mod:`nrtool.emulate.dvs`) additionally emits timestamped events (``step_events``).

Common options (``algorithms.md`` §2.1): ``record_off`` (default True) drops OFF events when
False; ``off_as_on`` (default False, **Flag A1**: polarity is kept so that r_OFF = r_ON/2 has an
effect) relabels OFF as ON. When both ask something of an OFF event, ``record_off = False`` wins
(a dropped event cannot be relabelled).
"""

from __future__ import annotations

from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from nrtool.core.config import StageConfig
from nrtool.core.events import EventArray
from nrtool.errors import EmulationError

__all__ = [
    "Emulator",
    "EmulatorConfig",
    "EventEmulator",
    "PooledEmulator",
    "check_factors",
    "check_frame",
    "polarity_labels",
]


class EmulatorConfig(StageConfig):
    """Options shared by every method.

    Attributes:
        theta: event threshold θ (units depend on the method: grey levels or ln units).
        record_off: keep OFF events (False drops them).
        off_as_on: relabel OFF events as ON (reference node fallback; Flag A1).
    """

    theta: float = Field(default=28.0, ge=0.0)
    record_off: bool = True
    off_as_on: bool = False


def polarity_labels(config: EmulatorConfig) -> tuple[np.int8, np.int8]:
    """Return the int8 labels written for ON and OFF under ``record_off``/``off_as_on``."""
    if not config.record_off:
        off = 0
    elif config.off_as_on:
        off = 1
    else:
        off = -1
    return np.int8(1), np.int8(off)


def check_frame(frame: NDArray[Any], shape: tuple[int, ...] | None = None) -> NDArray[np.uint8]:
    """Validate one BGR frame and return it C-contiguous.

    Args:
        frame: uint8, shape (H, W, 3).
        shape: the expected shape (that of the first frame), or None.

    Raises:
        EmulationError: wrong dtype, rank or a size change within the stream.
    """
    f = np.asarray(frame)
    if f.dtype != np.uint8 or f.ndim != 3 or f.shape[2] != 3:
        msg = f"emulators take BGR uint8 frames of shape (H, W, 3), got {f.dtype.name} {f.shape}"
        raise EmulationError(msg)
    if shape is not None and f.shape != shape:
        msg = f"frame size changed within the stream: {f.shape} after {shape}"
        raise EmulationError(msg)
    return np.ascontiguousarray(f)


def check_factors(factors: tuple[int, int], h: int, w: int) -> tuple[int, int]:
    """Validate OR-pooling factors ``(fy, fx)`` for an H × W frame.

    Raises:
        EmulationError: a factor below 1 or one that does not divide the frame size.
    """
    fy, fx = int(factors[0]), int(factors[1])
    if fy < 1 or fx < 1 or h % fy or w % fx:
        msg = f"pooling factors {fy}x{fx} do not divide the {h}x{w} frame"
        raise EmulationError(msg)
    return fy, fx


@runtime_checkable
class Emulator(Protocol):
    """An emulation method (see the module docstring)."""

    name: ClassVar[str]
    emits_first: ClassVar[bool]
    config: EmulatorConfig

    def init_state(self, first_frame: NDArray[np.uint8], t_us: int = 0) -> Any:
        """Return the state after the first frame (BGR uint8 (H, W, 3); its time in µs)."""
        ...

    def step(
        self, frame: NDArray[np.uint8], state: Any, t_us: int = 0
    ) -> tuple[NDArray[np.int8], Any]:
        """Return the int8 (H, W) event image of the transition to ``frame`` and the new state."""
        ...


@runtime_checkable
class EventEmulator(Emulator, Protocol):
    """An emulator that also produces timestamped events (the DVS model)."""

    def step_events(
        self, frame: NDArray[np.uint8], state: Any, t_us: int
    ) -> tuple[NDArray[np.int8], EventArray, Any]:
        """Return the interval's event image, its events in ``(t_prev, t_us]`` and the new state."""
        ...


@runtime_checkable
class PooledEmulator(Emulator, Protocol):
    """An emulator with a fused "emulate + OR-pool" step (M0–M5).

    ``step_pooled(frame, state, (fy, fx), t)`` returns the same image as OR-pooling
    ``step(frame, state, t)[0]`` by integer factors (``algorithms.md`` §4, ON wins), without
    materialising the full-resolution image; the pipeline uses it when no erosion runs between
    the two stages.
    """

    def step_pooled(
        self, frame: NDArray[np.uint8], state: Any, factors: tuple[int, int], t_us: int = 0
    ) -> tuple[NDArray[np.int8], Any]:
        """Return the int8 (H / fy, W / fx) pooled event image and the new state."""
        ...
