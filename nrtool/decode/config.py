"""Configuration of stages F and O (``algorithms.md`` §7–§8, defaults of §8.3 and §11)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from nrtool.core.config import StageConfig

__all__ = ["DecodeConfig", "PotentialFieldConfig"]


class PotentialFieldConfig(StageConfig):
    """Potential field → avoidance vector φ (spec §8).

    Attributes:
        eta: constant gain η.
        c_delta: gradient constant factor C_δ, a multiplicative gain (Flag A15).
        p0: radius of influence in grid cells.
        p_min: distance clamp in cells (Flag A13).
        form: ``paper`` (unsquared, default) or ``khatib`` (squared, Park/Khatib) (Flag A14).
        grad: ``numeric`` (numpy.gradient, edge_order 1) or ``analytic``.
        phi_max: clip limit of each decoded vector.
        clip: ``norm`` (default) or ``element`` (Flag A16).
        n_phi: boxcar history length over decoded vectors (Flag A17).
        t_cam_ee: 3×2 matrix mapping image (u, v) to end-effector (x, y, z).
    """

    eta: float = 1.0
    c_delta: float = 100.0
    p0: float = Field(10.0, gt=0.0)
    p_min: float = Field(1.0, gt=0.0)
    form: Literal["paper", "khatib"] = "paper"
    grad: Literal["numeric", "analytic"] = "numeric"
    phi_max: float = Field(30.0, gt=0.0)
    clip: Literal["norm", "element"] = "norm"
    n_phi: int = Field(3, ge=1)
    t_cam_ee: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] = (
        (0.0, 0.0),
        (-1.0, 0.0),
        (0.0, -1.0),
    )


class DecodeConfig(StageConfig):
    """Decoder choice and its parameters.

    Attributes:
        decoder: a name from ``nrtool.decode.DECODERS`` (``fst``, ``spike-count``,
            ``raw-events``, ``random-events``).
        t_act: obstacle points are cells with FST ≤ t_act · T_sim (spec §7, Flag A12).
        weight_by_activation: multiply each obstacle point's η by its activation.
        spike_count_min: ``spike-count`` decoder: cells with at least this many output spikes
            in the presentation are obstacle points (nrtool's choice; the paper names the code
            but not a threshold).
        raw_threshold: ``raw-events`` / ``random-events``: cells whose bilinearly resized
            event value exceeds this are obstacle points (Flag A19: > 0; 0.5 the alternative).
        pf: the potential field.
    """

    decoder: str = "fst"
    t_act: float = Field(0.5, gt=0.0)
    weight_by_activation: bool = False
    spike_count_min: int = Field(2, ge=1)
    raw_threshold: float = Field(0.0, ge=0.0)
    pf: PotentialFieldConfig = PotentialFieldConfig()
