r"""The Kinova Gen3 7-DOF model: joint table, primitive-only URDF and reference kinematics.

**Model** (``simulation.md`` §1): the URDF is generated at run time from the ros_kortex joint
table (snapshot 6cd75d45, BSD-3-Clause numbers, §1.1–§1.2). Each link is a capsule from its
frame origin to its child joint (radius by link), the base a cylinder, the camera a D435-sized
box (90 × 25 × 25 mm) on tool +y, 72.5 mm above the tool axis, looking along tool +z. No meshes
are used. Tool frame = ``end_effector_link`` (no gripper, the paper's setup).

Pure numpy, no pybullet: :mod:`nrtool.sim.robot` loads this model into a simulator and executes
twists with it; :func:`urdf_forward_kinematics` and :func:`dh_forward_kinematics` are the
references its tests check pybullet's kinematics against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "CAMERA_BOX",
    "HOME_Q",
    "JOINTS",
    "LINKS",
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


CAMERA_BOX = (0.090, 0.025, 0.025)  # D435 body [m]: width (tool x), height (tool y), depth (z)

HOME_Q = (0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57)  # SRDF "home" [rad]


# -- small rotation helpers (numpy) --------------------------------------------------------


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
