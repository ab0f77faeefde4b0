"""The lab scene family and the paper's real obstacles (its "Real Experiments", R1–R4).

The paper ran its real arm in two places of its lab: "Lab Background 1 is situated in an area
near a window providing a natural but dim light" and "Lab Background 2 has a much brighter
artificial lighting and contains a large table and other objects". The obstacles were a wooden
block (R1 on a surface, R4 moving; in R4 it "blended with the background"), a person's hand
(R2) and a metal bar (R3, "significantly higher color contrast"). This module holds what is
specific to them; :mod:`nrtool.sim.scenes` registers the backgrounds ``lab1`` and ``lab2``
(floor and walls from its room helpers, the furniture from :func:`lab_props`) and builds the
obstacles (shapes ``wooden_block``, ``hand``, ``metal_bar``) with the geometry given here.

Scene design (task frame: camera from (0, 0, 0.40) looking along +x; the room's back wall at
x = 2.8 m):

* ``lab1`` — grey linoleum floor, off-white walls, a large window in the back wall left of the
  path, a steel shelving unit with binders on the right, a table with a monitor on the left.
  Dim daylight from the window: a cool directional light from ahead-left-above, ambient 0.15,
  diffuse 0.6 (the darkest scene after the kitchen).
* ``lab2`` — the same room with a large wooden table across the view 1.4–2.4 m ahead, a
  wooden front panel below its top (camera-facing, behind the obstacles' path), monitors and
  boxes on it, bookshelves along the back wall. Bright overhead artificial light: from above,
  ambient 0.55, diffuse 0.7 — fluorescent ceiling light reaches vertical faces too, so ambient
  is high here, unlike the sun-lit Gazebo scenes.

Why R4 blends in: the block (texture ``light_wood``) and the table's front panel
(``bench_wood``) are the same wood at albedos 5 % apart, and both face the camera (ambient
light only), so M1's per-channel differences between them are ≈ 5 % of a dark pixel value,
far below θ; the block makes events only where it covers something else (the table top, the
floor, the shelves). The metal bar (``brushed_metal``, ≈ 0.9 grey) is brighter than the panel
in all three channels by ≥ 0.33 of the ambient-lit value (M1 needs all three of the same
sign, :mod:`nrtool.sim.scenes`), hence its high contrast.

The hand is a simple articulated shape, not a scan: a palm box, four finger capsules, a thumb
capsule angled 40° outwards and a short wrist capsule (the forearm is left out), palm facing
the camera, fingers up; ``size`` is its height from the wrist stub to the middle fingertip.
Its visual is one mesh (:func:`hand_mesh`: the raster renderer draws boxes, spheres and
meshes, not capsules) in a flat skin colour; its collision shape is the compound of the same
boxes and capsules (:func:`hand_parts`). The wooden block is a 0.5 × 1 × 0.75 ``size`` cuboid
(depth, width, height); the metal bar a 2.5 cm square section, 2.5 ``size`` long, upright.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from nrtool.sim.assets import MeshData, icosphere

if TYPE_CHECKING:
    from nrtool.sim.scenes import SceneBuilder

__all__ = [
    "LAB_LIGHTING",
    "HandPart",
    "bar_half_extents",
    "block_half_extents",
    "box_mesh",
    "capsule_mesh",
    "hand_mesh",
    "hand_parts",
    "lab_props",
]

Vec3 = tuple[float, float, float]

#: Render lighting per lab variant: (direction towards the light, colour, ambient, diffuse).
LAB_LIGHTING: dict[str, tuple[Vec3, Vec3, float, float]] = {
    "lab1": ((0.6, 0.35, 0.7), (0.95, 0.97, 1.0), 0.15, 0.6),
    "lab2": ((0.2, 0.0, 1.0), (1.0, 1.0, 1.0), 0.55, 0.7),
}

_HAND_REF = 0.18  # m: the hand's height at which the dimensions below are given


def block_half_extents(size: float) -> Vec3:
    """Half extents of the wooden block [m] (depth x, width y, height z)."""
    return (0.25 * size, 0.5 * size, 0.375 * size)


def bar_half_extents(size: float) -> Vec3:
    """Half extents of the upright metal bar [m] (2.5 cm square section, 2.5 ``size`` long)."""
    return (0.0125, 0.0125, 1.25 * size)


@dataclass(frozen=True, slots=True)
class HandPart:
    """One primitive of the hand, in the hand frame (palm centre at the origin) [m].

    Attributes:
        kind: ``box`` or ``capsule`` (a capsule's axis is its local z).
        center: position of its centre.
        dims: box half extents, or (radius, cylinder length, 0) for a capsule.
        tilt_deg: rotation about the hand's x axis (palm normal) [deg]; + tilts +z towards +y.
    """

    kind: Literal["box", "capsule"]
    center: Vec3
    dims: Vec3
    tilt_deg: float = 0.0

    def quaternion(self) -> tuple[float, float, float, float]:
        """(x, y, z, w) of the rotation about x by −``tilt_deg`` (z turns towards +y)."""
        h = -math.radians(self.tilt_deg) / 2.0
        return (math.sin(h), 0.0, 0.0, math.cos(h))


def hand_parts(size: float) -> tuple[HandPart, ...]:
    """The hand's primitives for a hand ``size`` metres high (module docstring)."""
    k = size / _HAND_REF
    parts = [HandPart("box", (0.0, 0.0, -0.02 * k), (0.012 * k, 0.042 * k, 0.048 * k))]
    top = 0.028 * k  # the knuckle line
    r = 0.0085 * k
    for y, length in ((-0.03, 0.038), (-0.01, 0.048), (0.01, 0.052), (0.03, 0.045)):
        ln = length * k
        parts.append(HandPart("capsule", (0.0, y * k, top + ln / 2), (r, ln, 0.0)))
    # the thumb leans out at 40° from the palm's side; the wrist stub below the palm
    tl = 0.035 * k
    tilt = math.radians(40.0)
    base = (0.0, 0.045 * k, -0.045 * k)
    parts.append(
        HandPart(
            "capsule",
            (0.0, base[1] + math.sin(tilt) * tl / 2, base[2] + math.cos(tilt) * tl / 2),
            (0.011 * k, tl, 0.0),
            40.0,
        )
    )
    parts.append(HandPart("capsule", (0.0, 0.0, -0.093 * k), (0.024 * k, 0.03 * k, 0.0)))
    return tuple(parts)


def box_mesh(half: Vec3, center: Vec3 = (0.0, 0.0, 0.0)) -> MeshData:
    """An axis-aligned box (8 vertices, 12 triangles counter-clockwise from outside)."""
    sx, sy, sz = half
    corners = np.array(
        [[x, y, z] for x in (-sx, sx) for y in (-sy, sy) for z in (-sz, sz)], dtype=np.float64
    )
    # vertex index = 4·(x>0) + 2·(y>0) + (z>0); two triangles per face, outward winding
    faces = np.array(
        [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
         [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], dtype=np.int64
    )  # fmt: skip
    return MeshData(corners + np.asarray(center), faces)


def capsule_mesh(radius: float, length: float) -> MeshData:
    """A capsule along z centred at the origin: an icosphere(2) split at its equator."""
    s = icosphere(2)
    v = s.vertices * radius
    v[:, 2] += np.sign(v[:, 2]) * length / 2.0  # equator vertices (z = 0) stay: a seam ring
    return MeshData(v, s.faces.copy())


def _placed(mesh: MeshData, part: HandPart) -> NDArray[np.float64]:
    a = math.radians(part.tilt_deg)
    # row vectors: v @ rot turns +z towards +y (the same rotation as HandPart.quaternion)
    rot = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    out: NDArray[np.float64] = mesh.vertices @ rot + np.asarray(part.center)
    return out


def hand_mesh(size: float) -> MeshData:
    """The hand's visual mesh: every part of :func:`hand_parts` merged into one mesh."""
    verts: list[NDArray[np.float64]] = []
    faces: list[NDArray[np.int64]] = []
    n = 0
    for part in hand_parts(size):
        box = part.kind == "box"
        m = box_mesh(part.dims) if box else capsule_mesh(part.dims[0], part.dims[1])
        verts.append(_placed(m, part))
        faces.append(m.faces + n)
        n += m.vertices.shape[0]
    return MeshData(np.vstack(verts), np.vstack(faces))


# -- furniture -------------------------------------------------------------------------------


def _table(
    b: SceneBuilder, center: tuple[float, float], size: tuple[float, float], top_z: float,
    top_tex: str, leg_tex: str,
) -> list[int]:  # fmt: skip
    cx, cy = center
    dx, dy = size
    ids = [b.box((cx, cy, top_z - 0.02), (dx, dy, 0.04), top_tex)]
    leg = top_z - 0.04
    ids += [
        b.box((lx, ly, leg / 2), (0.05, 0.05, leg), leg_tex)
        for lx in (cx - dx / 2 + 0.05, cx + dx / 2 - 0.05)
        for ly in (cy - dy / 2 + 0.05, cy + dy / 2 - 0.05)
    ]
    return ids


def _shelving(b: SceneBuilder, x: float, y: float, width: float) -> list[int]:
    """A steel shelving unit (two uprights, four shelves) holding binders."""
    ids = [b.box((x, y, 0.9), (0.35, width - 0.06, 1.76), "spines")]
    ids += [b.box((x - 0.17, y + s * width / 2, 0.9), (0.03, 0.03, 1.8), "shelf_metal")
            for s in (-1, 1)]  # fmt: skip
    ids += [b.box((x - 0.1, y, z), (0.4, width, 0.02), "shelf_metal") for z in (0.3, 0.75, 1.2)]
    return ids


def lab_props(b: SceneBuilder, variant: str, room_x: float) -> list[int]:
    """The furniture of lab background ``variant`` (``lab1`` or ``lab2``); visual only.

    Args:
        b: the scene builder.
        variant: ``lab1`` or ``lab2``.
        room_x: x of the back wall [m].
    """
    if variant == "lab1":
        ids = [b.box((room_x - 0.03, 0.6, 1.35), (0.02, 1.5, 1.2), "window")]
        ids += _shelving(b, room_x - 0.25, -1.1, 1.0)
        ids += _table(b, (1.9, 1.2), (1.2, 0.7), 0.75, "bench_wood", "shelf_metal")
        ids.append(b.box((2.0, 1.2, 0.95), (0.04, 0.55, 0.36), "black"))
        return ids
    ids = _table(b, (1.9, 0.0), (1.0, 2.4), 0.75, "bench_wood", "black")
    # the front panel below the top: camera-facing wood right behind the obstacles' path
    ids.append(b.box((1.42, 0.0, 0.4), (0.02, 2.3, 0.66), "bench_wood"))
    for dy in (-0.6, 0.5):
        ids.append(b.box((2.1, dy, 0.98), (0.04, 0.55, 0.36), "black"))
    ids.append(b.box((1.75, -0.1, 0.86), (0.3, 0.3, 0.22), "cardboard", yaw_deg=20.0))
    ids.append(b.box((1.8, 0.95, 0.81), (0.25, 0.4, 0.12), "cardboard"))
    ids += [b.box((room_x - 0.2, dy, 1.0), (0.35, 0.78, 2.0), "spines") for dy in (-0.8, 0.8)]
    ids += _shelving(b, 2.0, -1.55, 0.9)
    return ids
