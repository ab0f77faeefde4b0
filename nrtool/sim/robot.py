r"""Kinova Gen3 7-DOF built from primitives, and resolved-rate twist execution.

The model (joint table, URDF text, reference kinematics) is :mod:`nrtool.sim.gen3_model`; this
module loads it into a pybullet client (the URDF file is written into the asset cache). Link
indices in pybullet equal joint indices: joints 0–6 are ``joint_1 … joint_7``.

**Twist execution** (§1.6, §2). A linear twist ``v`` [m/s] (from the PID) and an angular twist
holding the start orientation are executed at ``ik_hz``:

* the commanded linear twist passes a first-order lag τ_a = 0.1 s (the actuator model of
  ``algorithms.md`` §9.4), then the caps 0.5 m/s and 1.74 rad/s (ros_kortex
  ``twist_limits.yaml``). **Deviation:** ``simulation.md`` §2 makes ros_kortex's twist change
  limits (0.4 m/s², 0.4 rad/s²) the default; with them the paper's baseline reach takes
  ≈ 11.7 s at ≈ 0.05 m/s instead of the ≈ 6 s at ≈ 0.1 m/s the paper implies (§11.4), while
  without any lag the per-cycle PID rings along the path (l_Y ≈ 1.0 m instead of 0.62 m).
  The limits are therefore options (``a_lin_max = a_ang_max = 0.4`` for kortex parity) and
  the lag is the default;
* ``control = "dls"`` (default): :math:`\dot q = J^T (J J^T + \lambda^2 I)^{-1} \xi` with
  λ = 0.05, then all joint speeds scaled together to the URDF velocity limits;
* ``control = "kortex_sim"`` (parity): KDL-style **undamped** pseudo-inverse
  (``numpy.linalg.pinv``), joint-speed changes scaled to the per-joint acceleration limits
  (MoveIt ``joint_limits.yaml``: 1,1,1,1,10,10,10 rad/s²), integrated into position targets and
  clamped to the revolute limits — this reproduces the paper's singular excursions;
* ``drive = "kinematic"`` (default): joint positions integrated and set with
  ``resetJointState`` (cheapest, fully deterministic; the paper disables collision dynamics);
  ``drive = "velocity"``: VELOCITY_CONTROL motors under dynamics.

The orientation error uses rotation matrices, world frame (``R_des R^T`` → rotation vector),
avoiding the ``getDifferenceQuaternion`` pitfall of §2.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from nrtool.core.config import StageConfig
from nrtool.errors import SimError
from nrtool.sim._pybullet import pb
from nrtool.sim.assets import write_content_file
from nrtool.sim.gen3_model import HOME_Q, JOINTS, gen3_urdf, rotvec_from_matrix

__all__ = [
    "CAMERA_LINK",
    "EE_COLLISION_LINKS",
    "TOOL_LINK",
    "ArmConfig",
    "Gen3",
    "write_gen3_urdf",
]

TOOL_LINK = 8  # pybullet link index of tool_frame (joint index of tool_frame_joint)
CAMERA_LINK = 9
BRACELET_LINK = 6  # child of joint_7
EE_COLLISION_LINKS: tuple[tuple[int, str], ...] = (
    (BRACELET_LINK, "bracelet"),
    (CAMERA_LINK, "camera"),
)
# MoveIt joint_limits.yaml accelerations (kortex_sim parity) [rad/s²]
JOINT_ACC_LIMITS = (1.0, 1.0, 1.0, 1.0, 10.0, 10.0, 10.0)

#: solve_ik results of this process (model, pose, seed, settings) → joint angles [rad]
_IK_CACHE: dict[tuple[object, ...], NDArray[np.float64]] = {}
#: the 6×6 identity of the damped least-squares solve (allocated once)
_EYE6 = np.eye(6)
_EYE6.setflags(write=False)


def write_gen3_urdf(directory: Path) -> Path:
    """Write the URDF into ``directory``: ``gen3_primitive_<sha256[:12]>.urdf`` (atomic rename)."""
    return write_content_file(directory, "gen3_primitive", ".urdf", gen3_urdf().encode())


# -- the controllable arm ----------------------------------------------------------------------


class ArmConfig(StageConfig):
    """Twist execution settings (``simulation.md`` §1.6, §2)."""

    control: Literal["dls", "kortex_sim"] = Field("dls", description="IK-velocity solver")
    drive: Literal["kinematic", "velocity"] = Field("kinematic", description="joint actuation")
    ik_hz: float = Field(120.0, gt=0, description="resolved-rate update rate [Hz]")
    damping: float = Field(0.05, ge=0, description="DLS λ")
    v_lin_max: float = Field(0.5, gt=0, description="linear twist cap [m/s]")
    v_ang_max: float = Field(1.74, gt=0, description="angular twist cap [rad/s]")
    twist_lag_s: float = Field(
        0.1, ge=0, description="first-order lag of the executed linear twist τ_a [s] (0 = none)"
    )
    a_lin_max: float | None = Field(
        None, gt=0, description="linear twist change limit [m/s²] (ros_kortex: 0.4)"
    )
    a_ang_max: float | None = Field(
        None, gt=0, description="angular twist change limit [rad/s²] (ros_kortex: 0.4)"
    )
    k_orientation: float = Field(2.0, ge=0, description="P gain holding the orientation [1/s]")
    joint_speed_scale: float = Field(1.0, gt=0, le=1, description="fraction of URDF joint speeds")


class Gen3:
    """The Gen3 loaded into a :class:`~nrtool.sim.world.World` client.

    Args:
        cid: pybullet client id.
        urdf_path: the generated URDF.
        config: twist-execution settings.
        base_position: float64 (3,) [m].
    """

    n_joints = 7

    def __init__(
        self,
        cid: int,
        urdf_path: Path,
        config: ArmConfig | None = None,
        base_position: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        self.cid = cid
        self.config = config or ArmConfig()
        # what the arm's kinematics depend on (the URDF is content-addressed): solve_ik's cache key
        self._model_key = (
            str(urdf_path),
            tuple(float(x) for x in base_position),
            repr(self.config),
        )
        self.body = int(
            pb.loadURDF(
                str(urdf_path),
                basePosition=base_position,
                useFixedBase=True,
                flags=pb.URDF_USE_INERTIA_FROM_FILE,
                physicsClientId=cid,
            )
        )
        n = pb.getNumJoints(self.body, physicsClientId=cid)
        if n != len(JOINTS):
            msg = f"generated Gen3 URDF has {n} joints, expected {len(JOINTS)}"
            raise SimError(msg)
        self.lower = np.array([-(j.limit or math.inf) for j in JOINTS[:7]])
        self.upper = np.array([(j.limit or math.inf) for j in JOINTS[:7]])
        self.qdot_max = np.array([j.velocity for j in JOINTS[:7]]) * self.config.joint_speed_scale
        self.qddot_max = np.asarray(JOINT_ACC_LIMITS)
        self.joint_ids = list(range(7))
        # No dynamics for the arm in kinematic mode; the motors would fight resetJointState.
        for i in self.joint_ids:
            pb.setJointMotorControl2(
                self.body, i, pb.VELOCITY_CONTROL, force=0.0 if self.config.drive == "kinematic"
                else JOINTS[i].effort, physicsClientId=cid,
            )  # fmt: skip
        self.q = np.zeros(7)
        self.qdot = np.zeros(7)
        self.twist = np.zeros(6)
        self.r_des = np.eye(3)

    # -- state ---------------------------------------------------------------------------

    def set_joints(self, q: ArrayLike) -> None:
        """Teleport to ``q`` (float64 (7,) rad) at rest and hold the reached orientation."""
        self.q = np.asarray(q, dtype=np.float64).reshape(7).copy()
        self.qdot = np.zeros(7)
        self.twist = np.zeros(6)
        for i in self.joint_ids:
            pb.resetJointState(self.body, i, float(self.q[i]), 0.0, physicsClientId=self.cid)
        self.r_des = self.tool_pose()[1]

    def read_joints(self) -> None:
        """Refresh ``q``/``qdot`` from the simulator (velocity drive)."""
        states = pb.getJointStates(self.body, self.joint_ids, physicsClientId=self.cid)
        self.q = np.array([s[0] for s in states])
        self.qdot = np.array([s[1] for s in states])

    def link_pose(self, link: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World position (3,) [m] and rotation matrix (3, 3) of a link frame."""
        st = pb.getLinkState(
            self.body, link, computeForwardKinematics=True, physicsClientId=self.cid
        )
        pos = np.asarray(st[4], dtype=np.float64)
        rot = np.asarray(pb.getMatrixFromQuaternion(st[5]), dtype=np.float64).reshape(3, 3)
        return pos, rot

    def tool_pose(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Tool-frame position (3,) [m] and rotation (3, 3) in the world."""
        return self.link_pose(TOOL_LINK)

    def tool_velocity(self) -> NDArray[np.float64]:
        """Tool linear velocity (3,) [m/s] from the last executed joint velocities."""
        jl, _ = self.jacobian()
        out: NDArray[np.float64] = jl @ self.qdot
        return out

    def jacobian(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Linear and angular Jacobians of the tool frame, float64 (3, 7) each."""
        zeros = [0.0] * 7
        jl, ja = pb.calculateJacobian(
            self.body, TOOL_LINK, [0.0, 0.0, 0.0], self.q.tolist(), zeros, zeros,
            physicsClientId=self.cid,
        )  # fmt: skip
        return np.asarray(jl, dtype=np.float64), np.asarray(ja, dtype=np.float64)

    # -- inverse kinematics (set-up only) ---------------------------------------------------

    def solve_ik(
        self,
        position: ArrayLike,
        rotation: ArrayLike,
        q_seed: ArrayLike = HOME_Q,
        iterations: int = 300,
        tol: float = 1e-6,
    ) -> NDArray[np.float64]:
        """Damped Newton IK for a full tool pose (deterministic; used to place the start).

        Args:
            position: float64 (3,), tool position [m].
            rotation: float64 (3, 3), tool rotation in the world.
            q_seed: float64 (7,), initial guess [rad].
            iterations: maximum iterations.
            tol: stop when position [m] and orientation [rad] errors are below this.

        Raises:
            SimError: when the pose is not reached within 1 mm / 0.01 rad.
        """
        p_des = np.asarray(position, dtype=np.float64)
        r_des = np.asarray(rotation, dtype=np.float64)
        seed = np.asarray(q_seed, dtype=np.float64)
        # deterministic in its inputs: a trial's start pose is solved once per process (the
        # arm then ends in the same state as after the solve: set_joints(q) + r_des)
        key = (self._model_key, p_des.tobytes(), r_des.tobytes(), seed.tobytes(), iterations, tol)
        if key in _IK_CACHE:
            self.set_joints(_IK_CACHE[key])
            self.r_des = r_des.copy()
            return self.q.copy()
        self.set_joints(seed)
        for _ in range(iterations):
            p, r = self.tool_pose()
            err = np.concatenate([p_des - p, rotvec_from_matrix(r_des @ r.T)])
            if float(np.abs(err).max()) < tol:
                break
            jl, ja = self.jacobian()
            j = np.vstack([jl, ja])
            dq = j.T @ np.linalg.solve(j @ j.T + 1e-4 * np.eye(6), err)
            q = np.clip(self.q + dq, self.lower + 1e-3, self.upper - 1e-3)
            self.set_joints(q)
        p, r = self.tool_pose()
        pe = float(np.linalg.norm(p_des - p))
        oe = float(np.linalg.norm(rotvec_from_matrix(r_des @ r.T)))
        if pe > 1e-3 or oe > 1e-2:
            msg = (
                f"Gen3 cannot reach tool position {np.round(p_des, 3).tolist()} with the "
                f"requested orientation (error {pe * 1000:.1f} mm, {math.degrees(oe):.1f}°)"
            )
            raise SimError(msg)
        self.set_joints(self.q)
        self.r_des = r_des.copy()
        _IK_CACHE[key] = self.q.copy()
        return self.q.copy()

    # -- resolved-rate control ---------------------------------------------------------------

    def _limit_twist(self, twist: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
        cfg = self.config
        lin, ang = twist[:3].copy(), twist[3:].copy()
        # math.sqrt(x @ x) is np.linalg.norm's own formula for a 1-D vector, without its overhead
        n = math.sqrt(float(lin @ lin))
        if n > cfg.v_lin_max:
            lin *= cfg.v_lin_max / n
        n = math.sqrt(float(ang @ ang))
        if n > cfg.v_ang_max:
            ang *= cfg.v_ang_max / n
        for part, prev, amax in (
            (lin, self.twist[:3], cfg.a_lin_max),
            (ang, self.twist[3:], cfg.a_ang_max),
        ):
            if amax is None:
                continue
            d = part - prev
            n = math.sqrt(float(d @ d))
            if n > amax * dt:
                part[:] = prev + d * (amax * dt / n)
        return np.concatenate([lin, ang])

    def _dls_clamped(
        self, j: NDArray[np.float64], twist: NDArray[np.float64], dt: float
    ) -> NDArray[np.float64]:
        """DLS joint velocities, float64 (7,) [rad/s], with joints at a limit clamped.

        A joint whose step would cross its position limit is stopped exactly at the limit and
        its column is removed from the Jacobian, and the remaining twist is solved by the other
        joints (the "joint clamping" scheme of redundant-arm resolved-rate control). Plain DLS
        followed by clipping loses the saturated joint's share of the twist instead, so the EE
        drifts off the commanded direction (unit test). Clamping does not make a target
        outside the workspace reachable (e.g. inside the inner boundary with the elbow at its
        limit); the scene's base position keeps the tasks' swerves clear of that.
        """
        lam2 = self.config.damping**2
        # the common case first: no joint reaches a limit (the loop below computes exactly this
        # as its first iteration, so the result is the same either way)
        # (Fortran order, as the loop's boolean column selection j[:, free] leaves it: BLAS
        # then takes the same path and the result is bit-identical)
        jf = np.asfortranarray(j)
        qdot = jf.T @ np.linalg.solve(jf @ jf.T + lam2 * _EYE6, twist)
        q_new = self.q + qdot * dt
        if not ((q_new > self.upper) | (q_new < self.lower)).any():
            return qdot
        free = np.ones(7, dtype=bool)
        fixed = np.zeros(7)
        for _ in range(4):
            jf = j[:, free]
            rest = twist - j[:, ~free] @ fixed[~free]
            qdot = np.zeros(7)
            qdot[free] = jf.T @ np.linalg.solve(jf @ jf.T + lam2 * _EYE6, rest)
            qdot[~free] = fixed[~free]
            q_new = self.q + qdot * dt
            hit = free & ((q_new > self.upper) | (q_new < self.lower))
            if not hit.any():
                return qdot
            # stop the offending joints exactly at their limit and re-solve with the others
            fixed[hit] = (np.clip(q_new[hit], self.lower[hit], self.upper[hit]) - self.q[hit]) / dt
            free &= ~hit
            if not free.any():
                return fixed
        return qdot

    def command(self, v_lin: ArrayLike, dt: float) -> NDArray[np.float64]:
        """Execute a linear twist for one resolved-rate period; returns the joint velocities.

        Args:
            v_lin: float64 (3,), commanded linear EE velocity [m/s] (base frame).
            dt: resolved-rate period [s] (1/ik_hz).

        Returns:
            float64 (7,), joint velocities [rad/s] applied over the period.
        """
        cfg = self.config
        if cfg.drive == "velocity":
            self.read_joints()
        _, r = self.tool_pose()
        omega = cfg.k_orientation * rotvec_from_matrix(self.r_des @ r.T)
        lin = np.asarray(v_lin, dtype=np.float64)
        if cfg.twist_lag_s > 0:
            # actuator lag of the §9.4 plant: exact first-order step over the period
            lin = self.twist[:3] + (lin - self.twist[:3]) * (1.0 - math.exp(-dt / cfg.twist_lag_s))
        twist = self._limit_twist(np.concatenate([lin, omega]), dt)
        self.twist = twist
        jl, ja = self.jacobian()
        j = np.vstack([jl, ja])
        if cfg.control == "dls":
            qdot = self._dls_clamped(j, twist, dt)
            peak = float(np.max(np.abs(qdot) / self.qdot_max))
            if peak > 1.0:
                qdot = qdot / peak
        else:
            qdot = np.linalg.pinv(j) @ twist  # undamped, as KDL ChainIkSolverVel_pinv
            d = qdot - self.qdot
            lim = self.qddot_max * dt
            ratio = float(np.max(np.abs(d) / lim))
            if ratio > 1.0:
                qdot = self.qdot + d / ratio
        if cfg.drive == "kinematic" or cfg.control == "kortex_sim":
            q_new = np.minimum(np.maximum(self.q + qdot * dt, self.lower), self.upper)  # = clip
            qdot = (q_new - self.q) / dt
        self.qdot = qdot
        return qdot.copy()

    def apply(self, dt_phys: float) -> None:
        """Advance the joints by one physics step with the current joint velocities."""
        if self.config.drive == "kinematic":
            self.q = np.minimum(np.maximum(self.q + self.qdot * dt_phys, self.lower), self.upper)
            # one call for the seven joints (the same state as seven resetJointState calls)
            pb.resetJointStatesMultiDof(
                self.body, self.joint_ids,
                targetValues=self.q[self.joint_ids, None].tolist(),
                targetVelocities=self.qdot[self.joint_ids, None].tolist(),
                physicsClientId=self.cid,
            )  # fmt: skip
        else:
            pb.setJointMotorControlArray(
                self.body, self.joint_ids, pb.VELOCITY_CONTROL,
                targetVelocities=self.qdot.tolist(),
                forces=[j.effort for j in JOINTS[:7]], physicsClientId=self.cid,
            )  # fmt: skip
