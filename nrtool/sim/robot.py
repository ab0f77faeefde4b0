r"""Kinova Gen3 7-DOF built from primitives, and resolved-rate twist execution.

**Model** (``simulation.md`` §1): the URDF is generated at run time from the ros_kortex joint
table (snapshot 6cd75d45, BSD-3-Clause numbers, §1.1–§1.2) into the asset cache. Each link is a
capsule from its frame origin to its child joint (radius by link), the base a cylinder, the
camera a D435-sized box (90 × 25 × 25 mm) on tool +y, 72.5 mm above the tool axis, looking
along tool +z. No meshes are used. Tool frame = ``end_effector_link`` (no gripper, the paper's
setup). Link indices in pybullet equal joint indices: joints 0–6 are ``joint_1 … joint_7``.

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

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from nrtool.core.config import StageConfig
from nrtool.errors import SimError
from nrtool.sim._pybullet import pb

__all__ = [
    "CAMERA_LINK",
    "EE_COLLISION_LINKS",
    "HOME_Q",
    "JOINTS",
    "LINKS",
    "TOOL_LINK",
    "ArmConfig",
    "Gen3",
    "JointSpec",
    "LinkSpec",
    "dh_forward_kinematics",
    "gen3_urdf",
    "rotvec_from_matrix",
    "urdf_forward_kinematics",
]

PI = math.pi
HALF = math.pi / 2


@dataclass(frozen=True, slots=True)
class JointSpec:
    """One row of the joint table (``simulation.md`` §1.1)."""

    name: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    kind: Literal["continuous", "revolute", "fixed"]
    limit: float | None  # ± position limit [rad]
    effort: float  # N·m
    velocity: float  # rad/s


@dataclass(frozen=True, slots=True)
class LinkSpec:
    """Mass [kg], COM [m] and inertia (ixx, ixy, ixz, iyy, iyz, izz) [kg·m²] (§1.2)."""

    name: str
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float]
    radius: float  # capsule radius of the primitive model [m]


JOINTS: tuple[JointSpec, ...] = (
    JointSpec("joint_1", "base_link", "shoulder_link", (0, 0, 0.15643), (PI, 0, 0),
              "continuous", None, 39, 1.3963),
    JointSpec("joint_2", "shoulder_link", "half_arm_1_link", (0, 0.005375, -0.12838),
              (HALF, 0, 0), "revolute", 2.24, 39, 1.3963),
    JointSpec("joint_3", "half_arm_1_link", "half_arm_2_link", (0, -0.21038, -0.006375),
              (-HALF, 0, 0), "continuous", None, 39, 1.3963),
    JointSpec("joint_4", "half_arm_2_link", "forearm_link", (0, 0.006375, -0.21038),
              (HALF, 0, 0), "revolute", 2.57, 39, 1.3963),
    JointSpec("joint_5", "forearm_link", "spherical_wrist_1_link", (0, -0.20843, -0.006375),
              (-HALF, 0, 0), "continuous", None, 9, 1.2218),
    JointSpec("joint_6", "spherical_wrist_1_link", "spherical_wrist_2_link",
              (0, 0.00017505, -0.10593), (HALF, 0, 0), "revolute", 2.09, 9, 1.2218),
    JointSpec("joint_7", "spherical_wrist_2_link", "bracelet_link", (0, -0.10593, -0.00017505),
              (-HALF, 0, 0), "continuous", None, 9, 1.2218),
    JointSpec("end_effector", "bracelet_link", "end_effector_link", (0, 0, -0.061525),
              (PI, 0, 0), "fixed", None, 0, 0),
    JointSpec("tool_frame_joint", "end_effector_link", "tool_frame", (0, 0, 0), (0, 0, 0),
              "fixed", None, 0, 0),
    # D435-sized box on tool +y (the paper: "mounted at the top of the end-effector").
    JointSpec("camera_joint", "end_effector_link", "camera_link", (0, 0.0725, 0.0), (0, 0, 0),
              "fixed", None, 0, 0),
)  # fmt: skip

LINKS: tuple[LinkSpec, ...] = (
    LinkSpec("base_link", 1.697, (-0.000648, -0.000166, 0.084487),
             (0.004622, 9e-6, 6e-5, 0.004495, 9e-6, 0.002079), 0.055),
    LinkSpec("shoulder_link", 1.3773, (-2.3e-5, -0.010364, -0.07336),
             (0.00457, 1e-6, 2e-6, 0.004831, 0.000448, 0.001409), 0.052),
    LinkSpec("half_arm_1_link", 1.1636, (-4.4e-5, -0.09958, -0.013278),
             (0.011088, 5e-6, 0, 0.001072, -0.000691, 0.011255), 0.048),
    LinkSpec("half_arm_2_link", 1.1636, (-4.4e-5, -0.006641, -0.117892),
             (0.010932, 0, -7e-6, 0.011127, 0.000606, 0.001043), 0.048),
    LinkSpec("forearm_link", 0.9302, (-1.8e-5, -0.075478, -0.015006),
             (0.008147, -1e-6, 0, 0.000631, -0.0005, 0.008316), 0.045),
    LinkSpec("spherical_wrist_1_link", 0.6781, (1e-6, -0.009432, -0.063883),
             (0.001596, 0, 0, 0.001607, 0.000256, 0.000399), 0.040),
    LinkSpec("spherical_wrist_2_link", 0.6781, (1e-6, -0.045483, -0.00965),
             (0.001641, 0, 0, 0.00041, -0.000278, 0.001641), 0.040),
    LinkSpec("bracelet_link", 0.5, (0.000281, 0.011402, -0.029798),
             (0.000587, 3e-6, 3e-6, 0.000369, -0.000118, 0.000609), 0.042),
)  # fmt: skip

TOOL_LINK = 8  # pybullet link index of tool_frame (joint index of tool_frame_joint)
CAMERA_LINK = 9
BRACELET_LINK = 6  # child of joint_7
EE_COLLISION_LINKS: tuple[tuple[int, str], ...] = (
    (BRACELET_LINK, "bracelet"),
    (CAMERA_LINK, "camera"),
)
CAMERA_BOX = (0.090, 0.025, 0.025)  # D435 body [m]: width (tool x), height (tool y), depth (z)

HOME_Q = (0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57)  # SRDF "home" [rad]
# MoveIt joint_limits.yaml accelerations (kortex_sim parity) [rad/s²]
JOINT_ACC_LIMITS = (1.0, 1.0, 1.0, 1.0, 10.0, 10.0, 10.0)


# -- small rotation helpers (numpy) --------------------------------------------------------


#: solve_ik results of this process (model, pose, seed, settings) → joint angles [rad]
_IK_CACHE: dict[tuple[object, ...], NDArray[np.float64]] = {}
#: the 6×6 identity of the damped least-squares solve (allocated once)
_EYE6 = np.eye(6)
_EYE6.setflags(write=False)


def _rot_rpy(rpy: ArrayLike) -> NDArray[np.float64]:
    """URDF fixed-axis rpy: R = Rz(yaw) · Ry(pitch) · Rx(roll)."""
    r, p, y = (float(v) for v in np.asarray(rpy, dtype=np.float64))
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _rpy_from_matrix(m: NDArray[np.float64]) -> tuple[float, float, float]:
    pitch = math.asin(max(-1.0, min(1.0, -float(m[2, 0]))))
    if abs(math.cos(pitch)) < 1e-9:
        roll = 0.0
        yaw = math.atan2(-float(m[0, 1]), float(m[1, 1]))
    else:
        roll = math.atan2(float(m[2, 1]), float(m[2, 2]))
        yaw = math.atan2(float(m[1, 0]), float(m[0, 0]))
    return roll, pitch, yaw


def _rot_z(theta: float) -> NDArray[np.float64]:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotvec_from_matrix(m: ArrayLike) -> NDArray[np.float64]:
    """Rotation vector (axis·angle [rad]) of a rotation matrix, float64 (3,)."""
    r = np.asarray(m, dtype=np.float64)
    cos = max(-1.0, min(1.0, (float(np.trace(r)) - 1.0) / 2.0))
    ang = math.acos(cos)
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if ang < 1e-9:
        return np.asarray(0.5 * w, np.float64)
    if math.pi - ang < 1e-6:
        # near π: axis from the largest diagonal entry of (R + I)/2
        b = (r + np.eye(3)) / 2.0
        i = int(np.argmax(np.diag(b)))
        axis = b[:, i] / math.sqrt(max(float(b[i, i]), 1e-12))
        return np.asarray(axis * ang, np.float64)
    return np.asarray(w * (ang / (2.0 * math.sin(ang))), np.float64)


def _segment_origin(
    p: NDArray[np.float64],
) -> tuple[NDArray[np.float64], tuple[float, float, float], float]:
    """Origin (midpoint), rpy and length of a capsule along the segment 0 → p."""
    length = float(np.linalg.norm(p))
    if length < 1e-9:
        return np.zeros(3), (0.0, 0.0, 0.0), 0.0
    d = p / length
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    s = float(np.linalg.norm(axis))
    c = float(np.dot(z, d))
    if s < 1e-12:
        m = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        k = axis / s
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        m = np.eye(3) + s * kx + (1 - c) * kx @ kx
    return p / 2.0, _rpy_from_matrix(m), length


# -- URDF ------------------------------------------------------------------------------------


def _f(v: float) -> str:
    return repr(float(v))


def _v3(v: ArrayLike) -> str:
    return " ".join(_f(x) for x in np.asarray(v, dtype=np.float64))


def gen3_urdf() -> str:
    """Return the primitive-only Gen3 URDF text (deterministic)."""
    child_of = {j.parent: [] for j in JOINTS}  # type: dict[str, list[JointSpec]]
    for j in JOINTS:
        child_of.setdefault(j.parent, []).append(j)
    parts = ['<?xml version="1.0"?>', '<robot name="gen3_primitive">']
    grey = '<material name="arm"><color rgba="0.62 0.64 0.67 1"/></material>'
    dark = '<material name="dark"><color rgba="0.12 0.12 0.13 1"/></material>'
    for link in LINKS:
        ixx, ixy, ixz, iyy, iyz, izz = link.inertia
        geo = []
        if link.name == "base_link":
            geo.append(
                (np.array([0, 0, 0.15643 / 2]), (0.0, 0.0, 0.0),
                 f'<cylinder radius="{_f(link.radius)}" length="{_f(0.15643)}"/>')
            )  # fmt: skip
        else:
            for j in child_of.get(link.name, []):
                if j.child in ("tool_frame", "camera_link"):
                    continue
                origin, rpy, length = _segment_origin(np.asarray(j.xyz, dtype=np.float64))
                if length > 0:
                    geo.append(
                        (origin, rpy,
                         f'<capsule radius="{_f(link.radius)}" length="{_f(length)}"/>')
                    )  # fmt: skip
        body = [f'<link name="{link.name}">']
        body.append(
            f'<inertial><origin xyz="{_v3(link.com)}" rpy="0 0 0"/><mass value="{_f(link.mass)}"/>'
            f'<inertia ixx="{_f(ixx)}" ixy="{_f(ixy)}" ixz="{_f(ixz)}" iyy="{_f(iyy)}" '
            f'iyz="{_f(iyz)}" izz="{_f(izz)}"/></inertial>'
        )
        for origin, rpy, g in geo:
            o = f'<origin xyz="{_v3(origin)}" rpy="{_v3(rpy)}"/>'
            body.append(f"<visual>{o}<geometry>{g}</geometry>{grey}</visual>")
            body.append(f"<collision>{o}<geometry>{g}</geometry></collision>")
        body.append("</link>")
        parts.append("".join(body))
    tiny = (
        '<inertial><mass value="0.001"/><inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" '
        'iyz="0" izz="1e-7"/></inertial>'
    )
    parts.append(f'<link name="end_effector_link">{tiny}</link>')
    parts.append(f'<link name="tool_frame">{tiny}</link>')
    box = f'<box size="{_v3(CAMERA_BOX)}"/>'
    parts.append(
        '<link name="camera_link"><inertial><mass value="0.072"/><inertia ixx="1e-5" ixy="0" '
        'ixz="0" iyy="5e-5" iyz="0" izz="5e-5"/></inertial>'
        f'<visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry>{box}</geometry>{dark}</visual>'
        f'<collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry>{box}</geometry></collision>'
        "</link>"
    )
    for j in JOINTS:
        o = f'<origin xyz="{_v3(j.xyz)}" rpy="{_v3(j.rpy)}"/>'
        x = f'<joint name="{j.name}" type="{j.kind}"><parent link="{j.parent}"/>'
        x += f'<child link="{j.child}"/>{o}'
        if j.kind != "fixed":
            x += '<axis xyz="0 0 1"/>'
            lim = j.limit if j.limit is not None else 0.0
            lo, hi = (-lim, lim) if j.limit is not None else (0.0, 0.0)
            x += (
                f'<limit lower="{_f(lo)}" upper="{_f(hi)}" effort="{_f(j.effort)}" '
                f'velocity="{_f(j.velocity)}"/>'
            )
        x += "</joint>"
        parts.append(x)
    parts.append("</robot>")
    return "\n".join(parts) + "\n"


def write_gen3_urdf(directory: Path) -> Path:
    """Write the URDF into ``directory`` (content-addressed name; atomic rename)."""
    text = gen3_urdf()
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    path = directory / f"gen3_primitive_{digest}.urdf"
    if not path.exists():
        directory.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{id(text)}")
        tmp.write_text(text)
        tmp.replace(path)
    return path


# -- reference kinematics (numpy) -------------------------------------------------------------


def urdf_forward_kinematics(q: ArrayLike) -> NDArray[np.float64]:
    """Tool-frame pose from the joint table, float64 (4, 4) homogeneous transform (base frame).

    Args:
        q: float64 (7,), joint positions [rad].
    """
    qa = np.asarray(q, dtype=np.float64).reshape(7)
    t = np.eye(4)
    for i, j in enumerate(JOINTS[:8]):
        step = np.eye(4)
        step[:3, :3] = _rot_rpy(j.rpy)
        step[:3, 3] = j.xyz
        t = t @ step
        if j.kind != "fixed":
            r = np.eye(4)
            r[:3, :3] = _rot_z(float(qa[i]))
            t = t @ r
    return t


def dh_forward_kinematics(q: ArrayLike) -> NDArray[np.float64]:
    """Tool pose from the published classical DH table (Kinova user guide, ``simulation.md`` §1.3).

    Each row is Rz(θ)·Tz(d)·Tx(a)·Rx(α) with all a = 0.

    Args:
        q: float64 (7,), joint positions [rad].

    Returns:
        float64 (4, 4) homogeneous transform.
    """
    qa = np.asarray(q, dtype=np.float64).reshape(7)
    rows = [
        (PI, 0.0, 0.0),
        (HALF, -0.2848, float(qa[0])),
        (HALF, -0.0118, float(qa[1]) + PI),
        (HALF, -0.4208, float(qa[2]) + PI),
        (HALF, -0.0128, float(qa[3]) + PI),
        (HALF, -0.3143, float(qa[4]) + PI),
        (HALF, 0.0, float(qa[5]) + PI),
        (PI, -0.1674, float(qa[6]) + PI),
    ]
    t = np.eye(4)
    for alpha, d, theta in rows:
        ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
        t = t @ np.array(
            [[ct, -st * ca, st * sa, 0.0], [st, ct * ca, -ct * sa, 0.0], [0.0, sa, ca, d],
             [0.0, 0.0, 0.0, 1.0]]
        )  # fmt: skip
    return t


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
