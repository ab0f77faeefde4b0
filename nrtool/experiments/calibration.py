"""θ calibration of an emulation method against a target count (``compare-methods --calibrate``).

Per method, θ is searched so that the total emulated event count matches a target (``"rate"``:
the reference's count, or ``target_rate`` events/s × duration without a reference), or so that
the number of active pixels matches the reference's (``"active"``, an addition: frame-difference
methods emit at most one event per pixel and interval, so a sensor that fires several events per
pixel is only matched in activity). The search range is the method's declaration
(:class:`~nrtool.emulate.base.ThetaRange` of its ``capabilities``, chosen for its config): an
integer range (M0 linear, M1, M2: 0…255 grey levels; M5: 4…255) is bisected on the integers,
the others on a log scale (M0 log, M3, M4: 10⁻³…5 ln units; dvs: 0.01…2). Counts fall as θ
rises; the θ whose count is closest to the target is kept, and ``converged`` says whether it is
within ``tolerance`` (relative) — a target outside the reachable range stops at the bound.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, cast, get_args

from nrtool.emulate import EmulatorConfig, ThetaRange, capabilities
from nrtool.errors import ConfigError

__all__ = [
    "CALIBRATE_MODES",
    "CalibrateMode",
    "CalibrationResult",
    "calibrate_theta",
    "check_calibrate_mode",
    "relative_error",
    "theta_range_for",
]

CalibrateMode = Literal["none", "rate", "active"]
CALIBRATE_MODES: tuple[str, ...] = get_args(CalibrateMode)


def check_calibrate_mode(calibrate: str) -> CalibrateMode:
    """Return ``calibrate`` as a :data:`CalibrateMode`.

    Raises:
        ConfigError: not one of :data:`CALIBRATE_MODES` (the message names ``--calibrate``).
    """
    for mode in get_args(CalibrateMode):
        if calibrate == mode:
            return cast(CalibrateMode, mode)
    msg = f"--calibrate: expected one of {', '.join(CALIBRATE_MODES)}, got {calibrate!r}"
    raise ConfigError(msg)


def relative_error(achieved: float, target: float) -> float:
    """``|achieved − target| / target``; NaN for a target ≤ 0."""
    return abs(achieved - target) / target if target > 0 else math.nan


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
            "relative_error": relative_error(self.achieved, self.target),
            "converged": self.converged,
            "evaluations": self.evaluations,
            "history": [[t, c] for t, c in self.history],
        }


def theta_range_for(method: str, config: EmulatorConfig | None = None) -> ThetaRange:
    """The declared θ search range of ``method`` for ``config`` (None: its default config).

    Raises:
        UnknownPluginError: no such method.
    """
    caps = capabilities(method)
    if config is None:
        return caps.theta
    return caps.theta_range(config)


def calibrate_theta(
    evaluate: Callable[[float], int],
    method: str,
    target: float,
    *,
    stat: str = "rate",
    tolerance: float = 0.02,
    max_evaluations: int = 24,
    theta_range: ThetaRange | None = None,
) -> CalibrationResult:
    """Find θ whose count ``evaluate(θ)`` (non-increasing in θ) is closest to ``target``.

    Args:
        evaluate: θ → count (events or active pixels) of one emulation run.
        method: method name (its declared range is searched unless ``theta_range`` is given).
        target: count to match (> 0).
        stat: label stored in the result.
        tolerance: relative tolerance that counts as converged.
        max_evaluations: cap on emulation runs.
        theta_range: the search range (see :func:`theta_range_for`).

    Returns:
        The best θ found (the closest count; ties: the larger θ).

    Raises:
        ConfigError: ``target`` is not positive.
    """
    if not target > 0:
        msg = f"calibration target must be > 0 events, got {target:g}"
        raise ConfigError(msg)
    span = theta_range or theta_range_for(method)
    lo, hi, integer = span.low, span.high, span.integer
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
