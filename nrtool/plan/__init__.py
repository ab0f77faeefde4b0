"""Trajectory generation and motion control (stages M and C of ``algorithms.md`` §9)."""

from nrtool.plan.dmp import Dmp, DmpConfig, DmpState
from nrtool.plan.motion import MotionConfig, MotionLoop, TickOutput, simulate_offline
from nrtool.plan.pid import Pid, PidConfig, PidState, error_roots, pid_step, saturate
from nrtool.plan.plant import LagPlant, PlantConfig
from nrtool.plan.protocols import (
    CouplingTerm,
    Feedback,
    FeedbackResult,
    FramePolicy,
    ZeroFeedback,
)
from nrtool.plan.safety import (
    SafetyConfig,
    SafetyDecision,
    SafetyState,
    closest_point_on_polyline,
    safety_step,
)

__all__ = [
    "CouplingTerm",
    "Dmp",
    "DmpConfig",
    "DmpState",
    "Feedback",
    "FeedbackResult",
    "FramePolicy",
    "LagPlant",
    "MotionConfig",
    "MotionLoop",
    "Pid",
    "PidConfig",
    "PidState",
    "PlantConfig",
    "SafetyConfig",
    "SafetyDecision",
    "SafetyState",
    "TickOutput",
    "ZeroFeedback",
    "closest_point_on_polyline",
    "error_roots",
    "pid_step",
    "safety_step",
    "saturate",
    "simulate_offline",
]
