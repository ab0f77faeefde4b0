"""The trajectory record of one closed-loop trial (numpy only).

Produced by the motion loop (offline plant, :mod:`nrtool.plan.motion`) and by the pybullet loop
(:mod:`nrtool.sim.loop`); consumed by :mod:`nrtool.metrics`. One sample per control tick, taken
when the EE position is read (``algorithms.md`` §9.2 step 1); the last sample is the one at which
the trial terminated (its command is never sent, so ``v_cmd`` is 0 there).

Frames: positions are in the robot's base frame (x forward, y left, z up), metres; time is
seconds since the execution trigger (float64: sim time is an exact multiple of the physics step).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core._arrays import readonly

__all__ = ["TRAJECTORY_FIELDS", "Trajectory"]

# name → (dtype, trailing shape: "3", "k" (overlap pairs), "j" (joints), "" scalar per sample)
TRAJECTORY_FIELDS: dict[str, tuple[type[np.generic], str]] = {
    "t": (np.float64, ""),
    "y": (np.float64, "3"),
    "y_target": (np.float64, "3"),
    "v_cmd": (np.float64, "3"),
    "phi": (np.float64, "3"),
    "phi_decoded": (np.float64, "3"),
    "safety_active": (np.bool_, ""),
    "overlap": (np.bool_, "k"),
    "q": (np.float64, "j"),
    "obstacle": (np.float64, "3"),
}


@dataclass(frozen=True, slots=True)
class Trajectory:
    """Per-tick record of a trial.

    Attributes:
        t: float64 (n,), seconds since the trigger, increasing.
        y: float64 (n, 3), EE (tool-frame) position [m].
        y_target: float64 (n, 3), commanded waypoint after this tick's DMP step [m].
        v_cmd: float64 (n, 3), linear velocity command sent after this sample [m/s].
        phi: float64 (n, 3), φ applied this tick (after the safety strategy).
        phi_decoded: float64 (n, 3), newest decoded φ available this tick.
        safety_active: bool (n,), safety condition C1 ∧ C2 held.
        overlap: bool (n, k), EE-body/obstacle overlap per pair (k = 0 without collision
            geometry, e.g. the offline plant).
        q: float64 (n, j), joint positions [rad] (j = 0 offline).
        obstacle: float64 (n, 3), obstacle centre [m] (NaN when there is none).
        start: float64 (3,), EE start position [m].
        goal: float64 (3,), task goal g [m] (without the DMP's 1e-4 offset).
        reason: why the trial ended: ``"goal"`` or ``"timeout"``.
        pair_names: names of the k overlap pairs, ``"<ee link>|<obstacle>"``.
        meta: scalar metadata (scenario id, seed, control mode, renderer …).
    """

    t: NDArray[np.float64]
    y: NDArray[np.float64]
    y_target: NDArray[np.float64]
    v_cmd: NDArray[np.float64]
    phi: NDArray[np.float64]
    phi_decoded: NDArray[np.float64]
    safety_active: NDArray[np.bool_]
    overlap: NDArray[np.bool_]
    q: NDArray[np.float64]
    obstacle: NDArray[np.float64]
    start: NDArray[np.float64]
    goal: NDArray[np.float64]
    reason: str = "goal"
    pair_names: tuple[str, ...] = ()
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = int(np.asarray(self.t).shape[0]) if np.ndim(self.t) == 1 else -1
        if n < 1:
            msg = f"Trajectory.t must be 1-D with at least one sample, got shape {np.shape(self.t)}"
            raise ValueError(msg)
        for name, (dtype, tail) in TRAJECTORY_FIELDS.items():
            a = np.asarray(getattr(self, name))
            if a.dtype != dtype:
                a = a.astype(dtype)
            want: tuple[int, ...]
            if tail == "":
                want = (n,)
            elif tail == "3":
                want = (n, 3)
            else:
                if a.ndim != 2 or a.shape[0] != n:
                    msg = f"Trajectory.{name} must be ({n}, {tail}), got {a.shape}"
                    raise ValueError(msg)
                want = a.shape
            if a.shape != want:
                msg = f"Trajectory.{name} must have shape {want}, got {a.shape}"
                raise ValueError(msg)
            object.__setattr__(self, name, readonly(a, contiguous=True))
        if n > 1 and bool(np.any(np.diff(self.t) <= 0)):
            msg = "Trajectory.t must be strictly increasing"
            raise ValueError(msg)
        for name in ("start", "goal"):
            v = np.asarray(getattr(self, name), dtype=np.float64).reshape(-1)
            if v.shape != (3,):
                msg = f"Trajectory.{name} must have 3 elements, got {v.shape}"
                raise ValueError(msg)
            object.__setattr__(self, name, readonly(v, contiguous=True))
        if len(self.pair_names) != self.overlap.shape[1]:
            msg = (
                f"Trajectory.pair_names has {len(self.pair_names)} names for "
                f"{self.overlap.shape[1]} overlap columns"
            )
            raise ValueError(msg)
        object.__setattr__(self, "pair_names", tuple(self.pair_names))
        object.__setattr__(self, "meta", MappingProxyType(dict(self.meta)))

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration_s(self) -> float:
        """``t[-1] − t[0]`` [s]."""
        return float(self.t[-1] - self.t[0])

    def arrays(self) -> dict[str, NDArray[Any]]:
        """All per-sample arrays plus ``start`` and ``goal`` (read-only views)."""
        out: dict[str, NDArray[Any]] = {name: getattr(self, name) for name in TRAJECTORY_FIELDS}
        out["start"] = self.start
        out["goal"] = self.goal
        return out

    @classmethod
    def from_arrays(
        cls,
        arrays: Mapping[str, NDArray[Any]],
        *,
        reason: str = "goal",
        pair_names: tuple[str, ...] = (),
        meta: Mapping[str, Any] | None = None,
    ) -> Trajectory:
        """Rebuild from :meth:`arrays` output (e.g. read back from HDF5)."""
        kw = {name: np.asarray(arrays[name]) for name in (*TRAJECTORY_FIELDS, "start", "goal")}
        return cls(**kw, reason=reason, pair_names=tuple(pair_names), meta=dict(meta or {}))

    def digest(self) -> str:
        """SHA-256 over every array's bytes, dtype and shape (bit-identity check)."""
        h = hashlib.sha256()
        for name, a in self.arrays().items():
            h.update(name.encode())
            h.update(str(a.dtype).encode())
            h.update(repr(a.shape).encode())
            h.update(np.ascontiguousarray(a).tobytes())
        h.update(self.reason.encode())
        h.update("|".join(self.pair_names).encode())
        return h.hexdigest()
