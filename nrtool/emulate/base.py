"""The emulator contract: a frozen config, an explicit state, a pure step and a declaration.

Every emulation method is a class registered in :data:`nrtool.emulate.EMULATORS` with

* ``Config``: its frozen :class:`EmulatorConfig` subclass (defaults from ``algorithms.md`` §2/§11);
* ``capabilities``: its frozen :class:`Capabilities` — a one-line description (CLI help), the
  θ search range and unit of the calibration (:class:`ThetaRange`), the frame policy
  (``"pairwise"``: the image of a step depends on the previous and current frame only;
  ``"stateful"``), whether a fused "emulate + OR-pool" step exists, the defaults the comparison
  and benchmark harnesses apply, the per-frame time goal and the plain-numpy reference the
  benchmark times it against;
* ``init_state(first_frame, t_us) -> state``: the state after seeing the first frame;
* ``step(frame, state, t_us) -> (event_image, state)``: the event image of the transition to
  ``frame`` and the next state; the input state is never modified, so a state can be replayed.

Frames are BGR ``uint8 (H, W, 3)`` (``algorithms.md`` §0). Event images are canonical
``int8 (H, W)``: +1 ON, −1 OFF, 0 none. Frame-difference methods (M0–M4) give one image per
frame pair; stateful M5 also gives one for the first frame (``emits_first``). The DVS model
(:mod:`nrtool.emulate.dvs`) additionally emits timestamped events (``step_events``). What a
consumer may rely on is asked with the runtime-checkable protocols :class:`EventEmulator` and
:class:`PooledEmulator` (``isinstance``), never with ``hasattr``. A stochastic method takes one
seed from the generator given at construction and restarts from it at every ``init_state``, so a
replay (and a closed-loop trial after ``reset``) is identical.

**Adding a method** touches only the method's own module (the class with its ``Config``, its
``capabilities`` and, optionally, a reference) and at most one registration line: an entry of
``BUILTIN_EMULATORS`` in :mod:`nrtool.emulate.registry` for a built-in, or one
``nrtool.emulators`` entry point (``name = "package.module:Class"``) for a plugin. The CLI help,
``compare-methods --calibrate``, the closed-loop frame policy, ``nrtool bench emulate`` and
the parametrised tests read the declaration through the registry.

Common options (``algorithms.md`` §2.1): ``record_off`` (default True) drops OFF events when
False; ``off_as_on`` (default False, **Flag A1**: polarity is kept so that r_OFF = r_ON/2 has an
effect) relabels OFF as ON. When both ask something of an OFF event, ``record_off = False`` wins
(a dropped event cannot be relabelled).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, ClassVar, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from nrtool.core.config import StageConfig
from nrtool.core.events import EventArray
from nrtool.errors import EmulationError

__all__ = [
    "Capabilities",
    "Emulator",
    "EmulatorConfig",
    "EmulatorFramePolicy",
    "EventEmulator",
    "PooledEmulator",
    "ReferenceFactory",
    "ReferenceStep",
    "ThetaRange",
    "ThetaVariant",
    "check_factors",
    "check_frame",
    "effective_theta",
    "polarity_labels",
]

#: ``"pairwise"``: a step's image depends on the previous and the current frame only (a consumer
#: may re-initialise on the frame before the newest one); ``"stateful"``: on the whole history.
EmulatorFramePolicy = Literal["pairwise", "stateful"]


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


def effective_theta(theta: float, theta_uint8: bool) -> float:
    """Return θ as the method compares it: unchanged, or ``uint8(trunc(θ))`` with wrap-around."""
    if not theta_uint8:
        return float(theta)
    return float(int(np.trunc(theta)) % 256)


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


@dataclass(frozen=True, slots=True)
class ThetaRange:
    """Where the calibration searches θ (``compare-methods --calibrate``).

    Attributes:
        low: smallest θ tried (≥ 0), in ``unit``.
        high: largest θ tried (> ``low``), in ``unit``.
        integer: θ acts as an integer (bisection on the integers); else a log-scale bisection,
            which needs ``low > 0``.
        unit: what θ measures, e.g. ``"grey levels"`` or ``"ln units"``.
    """

    low: float
    high: float
    integer: bool
    unit: str

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            msg = f"theta range [{self.low}, {self.high}] must be finite"
            raise ValueError(msg)
        if not 0.0 <= self.low < self.high:
            msg = f"theta range needs 0 <= low < high, got [{self.low}, {self.high}]"
            raise ValueError(msg)
        if not self.integer and self.low <= 0.0:
            msg = f"a log-scale theta range needs low > 0, got {self.low}"
            raise ValueError(msg)
        if not self.unit.strip():
            msg = "theta range: give the unit of theta"
            raise ValueError(msg)

    def contains(self, theta: float) -> bool:
        """Whether ``theta`` lies in ``[low, high]``."""
        return self.low <= theta <= self.high


@dataclass(frozen=True, slots=True)
class ThetaVariant:
    """A θ range that replaces the default one when a config field has a given value.

    Attributes:
        field: the config field (e.g. M0's ``"log"``).
        value: the value that selects ``theta`` (compared with ``==``).
        theta: the range for configs with ``field == value``.
    """

    field: str
    value: object
    theta: ThetaRange


class ReferenceStep(Protocol):
    """One plain-numpy step: the int8 (H, W) event image of the transition to ``frame``."""

    def __call__(self, frame: NDArray[np.uint8], t_us: int) -> NDArray[np.int8]:
        """Return the event image of the transition to ``frame`` (BGR uint8, time in µs)."""
        ...


#: ``(config, first frame, its time in µs, the emulator's initial state) → ReferenceStep``: the
#: plain-numpy counterpart of a method (:mod:`nrtool.emulate.reference`). The config is the
#: method's own ``Config``; the state lets a stochastic method share its draws (the DVS model's
#: thresholds). The stepper is then fed the frames the emulator steps (from the first one when
#: ``emits_first``, else from the second).
ReferenceFactory = Callable[[Any, NDArray[np.uint8], int, Any], ReferenceStep]


def _frozen(m: Mapping[str, Any]) -> Mapping[str, Any]:
    return MappingProxyType(dict(m))


@dataclass(frozen=True, slots=True)
class Capabilities:
    """What an emulation method declares about itself (read through the registry).

    Attributes:
        description: one line for the CLI help (no trailing period).
        theta: θ search range and unit of the calibration with the default config.
        frame_policy: ``"pairwise"`` or ``"stateful"`` (:data:`EmulatorFramePolicy`); the
            closed loop emulates only the newest frame pair of a pairwise method.
        pooled: the class has the fused ``step_pooled`` (:class:`PooledEmulator`).
        compare_defaults: config values ``compare-methods`` applies before ``--set``.
        bench_defaults: config values ``nrtool bench emulate`` runs with (one that
            ``reference`` reproduces exactly).
        bench_goal_ms: per-frame goal of the benchmark at 640×480 input, ms; None: no goal.
        reference: the plain-numpy counterpart the benchmark times and compares against;
            None: the benchmark reports no baseline.
        theta_variants: ranges that replace ``theta`` for some configs (M0's log variant).
    """

    description: str
    theta: ThetaRange
    frame_policy: EmulatorFramePolicy
    pooled: bool
    compare_defaults: Mapping[str, Any] = field(default_factory=dict)
    bench_defaults: Mapping[str, Any] = field(default_factory=dict)
    bench_goal_ms: float | None = None
    reference: ReferenceFactory | None = None
    theta_variants: tuple[ThetaVariant, ...] = ()

    def __post_init__(self) -> None:
        text = self.description.strip()
        if not text or "\n" in text:
            msg = f"capabilities: the description must be one non-empty line, got {text!r}"
            raise ValueError(msg)
        policy: str = self.frame_policy  # a plugin's value is only checked here, at runtime
        if policy not in ("pairwise", "stateful"):
            msg = f"capabilities: frame_policy must be pairwise or stateful: {policy!r}"
            raise ValueError(msg)
        if self.bench_goal_ms is not None and not self.bench_goal_ms > 0:
            msg = f"capabilities: bench_goal_ms must be > 0, got {self.bench_goal_ms}"
            raise ValueError(msg)
        # Read-only views: a declaration is shared by every instance and every harness.
        object.__setattr__(self, "compare_defaults", _frozen(self.compare_defaults))
        object.__setattr__(self, "bench_defaults", _frozen(self.bench_defaults))

    def theta_range(self, config: EmulatorConfig) -> ThetaRange:
        """The θ range for ``config``: the first matching variant, else :attr:`theta`."""
        for v in self.theta_variants:
            if getattr(config, v.field, None) == v.value:
                return v.theta
        return self.theta


@runtime_checkable
class Emulator(Protocol):
    """An emulation method (see the module docstring)."""

    name: ClassVar[str]
    emits_first: ClassVar[bool]
    capabilities: ClassVar[Capabilities]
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
