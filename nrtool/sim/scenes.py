"""Procedural scenes: backgrounds, obstacles and props, registered by name (``simulation.md`` §7).

World frame = task frame: x forward (toward the goal, the camera's optical axis), y left, z up,
floor at z = 0. The Gen3 base is placed at :attr:`SceneSpec.robot_base` so that the task path
(by default from (0, 0, 0.40) to (0.65, 0, 0.40)) runs through a comfortable part of its
workspace. Room geometry (floor, walls, furniture) is visual only (collision shape −1), so it
costs nothing in physics and can never be counted as a collision. Obstacles have a collision
shape with the collision *response* disabled (filter group/mask 0, §3); overlaps are found by
:mod:`nrtool.sim.collisions`, which ignores the filter.

Backgrounds (the paper's Appendix A): ``empty`` (grey floor, grey backdrop), ``office`` (carpet,
plaster walls, desks with monitors, bookshelf, bright window), ``store`` (bright bookstore: tiled
floor, five bookshelves of coloured spines, boxes) and ``kitchen``
(dim: tiled walls and floor, wooden counter, dark worktop, wall cabinets, fridge; warm light
(1, 0.85, 0.65)). ``bookstore`` is an alias of ``store``. The paper's real lab: ``lab1`` (dim,
by a window) and ``lab2`` (bright, a large wooden table), with the real obstacles
``wooden_block``, ``hand`` and ``metal_bar`` (:mod:`nrtool.sim.lab`).

Lighting calibration (deviation from ``simulation.md`` §7.2's coefficients, measured in
``reports/fidelity/NOTE.md``): M1 (``algorithms.md`` §2.2) fires only where **all three**
channels change by more than θ **with the same sign**. An obstacle is therefore visible only if
it is darker (or brighter) than what it occludes in R, G *and* B. A red or brick obstacle is
always darker in G and B than a grey/beige background, so it needs a darker R too; a
camera-facing lit red face (R ≈ 220 vs ≈ 100–180 behind it) gives opposite-sign channel changes
and no event at all, which is why front lighting cannot make every colour visible. The spec's
coefficients (ambient 0.55–0.8 ≫ diffuse 0.3–0.5, light from above/behind) left the obstacle face
and the floor at nearly the same R, so red obstacles gave 0 events in the empty, office and
store scenes. nrtool now uses Gazebo's default sun: a directional light from above at ~30° off
the vertical, from ahead of the robot (``SUN_DIRECTION``, the reverse of Gazebo's
``-0.5 0.1 -0.9`` travel direction), with Gazebo-like diffuse ≫ ambient (empty/office 0.25 /
0.9, store 0.3 / 1.0 (bright), kitchen 0.1 / 0.5 warm (dim)). The sunlit floor is then bright
and every camera-facing obstacle face, which gets ambient light only, is a dark silhouette in
all three channels: every colour × type gives ≥ 369 M1 events along the Task 1 approach against
every background at 160×120 (was 0–30 for red in empty/office/store), while the background's
ego-motion events stay as before (0 / 762 / 2132 / 299 vs 0 / 668 / 2144 / 294). The empty
scene's sky is a plane rising at 30° from the floor's far edge: it faces the sun and renders
Gazebo's grey background (≈ 178). A vertical backdrop would face the camera like the obstacles
and stay dark, which hides obstacles above the horizon.
Limitation: room walls also face the camera, so obstacles seen against a wall differ from it
by albedo only (e.g. red vs plaster R 0.85 vs 0.86). A directional light cannot change that.
The old lighting is in the git history (direction (0.4, −0.3, 1) / (0, 0, 1) in the store;
ambient / diffuse 0.6/0.35, 0.55/0.4, 0.8/0.5, 0.22/0.3).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from nrtool.core.config import StageConfig
from nrtool.core.registry import Registry
from nrtool.errors import SimError
from nrtool.sim._pybullet import pb
from nrtool.sim.assets import (
    AssetCache,
    buckyball_mesh,
    rock_mesh,
    spike_cone,
    spike_frames,
    spiky_sphere_mesh,
)
from nrtool.sim.lab import (
    LAB_LIGHTING,
    bar_half_extents,
    block_half_extents,
    hand_mesh,
    hand_parts,
    lab_props,
)

__all__ = [
    "BACKGROUNDS",
    "COLORS",
    "INTRINSIC_COLORS",
    "OBSTACLE_SHAPES",
    "Background",
    "BuiltScene",
    "Lighting",
    "ObstacleMotionSpec",
    "ObstacleSpec",
    "SceneBuilder",
    "SceneSpec",
    "TableSpec",
]

Vec3 = tuple[float, float, float]
ObstacleShape = Literal[
    "box", "buckyball", "spiky_sphere", "rock", "cracker_box", "wooden_block", "hand", "metal_bar"
]
ObstacleColor = Literal["white", "red", "yellow_black", "brick", "cracker", "wood", "skin", "metal"]

OBSTACLE_SHAPES: tuple[str, ...] = (
    "box", "buckyball", "spiky_sphere", "rock", "cracker_box", "wooden_block", "hand", "metal_bar"
)  # fmt: skip
#: Shapes whose look is their own (the colour option is ignored for them).
INTRINSIC_COLORS: dict[str, str] = {
    "cracker_box": "cracker",
    "wooden_block": "wood",
    "hand": "skin",
    "metal_bar": "metal",
}
# flat colours via rgbaColor, patterns via a PNG texture (§7.4)
COLORS: dict[str, tuple[str | None, tuple[float, float, float, float]]] = {
    "white": (None, (0.95, 0.95, 0.95, 1.0)),
    "red": (None, (0.85, 0.05, 0.05, 1.0)),
    "yellow_black": ("yellow_black", (1.0, 1.0, 1.0, 1.0)),
    "brick": ("brick", (1.0, 1.0, 1.0, 1.0)),
    "cracker": ("cracker", (1.0, 1.0, 1.0, 1.0)),
    "wood": ("light_wood", (1.0, 1.0, 1.0, 1.0)),
    "skin": (None, (0.90, 0.70, 0.58, 1.0)),  # sRGB (229, 178, 148): light skin
    "metal": ("brushed_metal", (1.0, 1.0, 1.0, 1.0)),
}


class ObstacleMotionSpec(StageConfig):
    """Straight-line constant-speed obstacle motion, starting at the execution trigger (§7.5).

    The obstacle starts at :attr:`ObstacleSpec.position` and moves to ``end``.
    """

    end: Vec3 = Field(description="end position of the obstacle centre [m]")
    speed: float = Field(gt=0, description="speed [m/s] (Low 0.09, Medium 0.17, High 0.36)")
    delay_s: float = Field(0.0, ge=0, description="wait after the trigger [s]")


class ObstacleSpec(StageConfig):
    """One obstacle."""

    shape: ObstacleShape = "box"
    color: ObstacleColor = "white"
    size: float = Field(0.18, gt=0, le=1.0, description="overall diameter / edge length [m]")
    position: Vec3 = Field(description="centre at the trigger [m]")
    yaw_deg: float = Field(0.0, description="rotation about z [deg]")
    motion: ObstacleMotionSpec | None = None
    mesh_seed: int = Field(7, ge=0, description="rock shape seed (a scenario constant)")
    stand: bool = Field(
        False, description="a visual-only stand from the floor up to the obstacle (real R1)"
    )

    def position_at(self, t_s: float) -> NDArray[np.float64]:
        """Centre at trial time ``t_s`` [s], float64 (3,) [m]."""
        p0 = np.asarray(self.position, dtype=np.float64)
        if self.motion is None:
            return p0
        p1 = np.asarray(self.motion.end, dtype=np.float64)
        dist = float(np.linalg.norm(p1 - p0))
        if dist == 0.0:
            return p0
        s = min(1.0, max(0.0, (t_s - self.motion.delay_s) * self.motion.speed / dist))
        out: NDArray[np.float64] = p0 + s * (p1 - p0)
        return out

    @property
    def motion_end_s(self) -> float:
        """Trial time at which the scripted motion ends [s] (0 for a static obstacle)."""
        if self.motion is None:
            return 0.0
        dist = float(np.linalg.norm(np.subtract(self.motion.end, self.position)))
        return self.motion.delay_s + dist / self.motion.speed


class TableSpec(StageConfig):
    """Task 3 table with the object to reach (visual only)."""

    top_z: float = Field(0.20, gt=0, description="table-top height [m]")
    x_range: tuple[float, float] = (0.30, 1.00)
    y_range: tuple[float, float] = (-0.45, 0.45)
    object_position: Vec3 = Field((0.72, 0.0, 0.25), description="object centre [m]")
    object_size: Vec3 = Field((0.06, 0.06, 0.10), description="object box size [m]")


class SceneSpec(StageConfig):
    """What to build: background, obstacles, optional table, robot placement."""

    background: str = "empty"
    obstacles: tuple[ObstacleSpec, ...] = ()
    table: TableSpec | None = None
    # (0.10, -0.30) until round 4 of the fidelity report: a 0.12 m swerve to -y then put the
    # target inside the arm's inner workspace boundary (elbow at its limit, trial stuck); here
    # the reach at the Task 1 obstacle is -0.22 … +0.30 m in y.
    robot_base: Vec3 = Field((0.10, -0.42, 0.0), description="Gen3 base position [m]")


@dataclass(frozen=True, slots=True)
class Lighting:
    """TinyRenderer light settings for ``getCameraImage`` (§7.2)."""

    direction: Vec3 = (0.4, -0.3, 1.0)
    color: Vec3 = (1.0, 1.0, 1.0)
    ambient: float = 0.6
    diffuse: float = 0.35
    specular: float = 0.05


@dataclass(slots=True)
class Background:
    """What a background builder made."""

    lighting: Lighting
    bodies: list[int] = field(default_factory=list)


@dataclass(slots=True)
class BuiltScene:
    """Bodies of a built scene.

    Attributes:
        spec: what was built.
        lighting: render lighting.
        obstacle_ids: pybullet body ids, in ``spec.obstacles`` order.
        obstacle_names: ``"<shape>#<index>"`` per obstacle.
        prop_ids: every visual-only body.
    """

    spec: SceneSpec
    lighting: Lighting
    obstacle_ids: list[int]
    obstacle_names: list[str]
    prop_ids: list[int]


class SceneBuilder:
    """Creates bodies in one client, in a fixed order, with cached textures.

    Args:
        cid: pybullet client id.
        assets: asset cache.
    """

    def __init__(self, cid: int, assets: AssetCache) -> None:
        self.cid = cid
        self.assets = assets
        self._tex: dict[str, int] = {}
        #: body → name of the texture put on it (pybullet does not report it back)
        self.body_textures: dict[int, str] = {}

    def texture_id(self, name: str) -> int:
        """Load (once per client) a named texture; returns the pybullet texture id."""
        if name not in self._tex:
            tid = pb.loadTexture(str(self.assets.texture_png(name)), physicsClientId=self.cid)
            if tid < 0:
                msg = f"pybullet could not load texture {name!r}"
                raise SimError(msg)
            self._tex[name] = int(tid)
        return self._tex[name]

    def box(
        self,
        center: Vec3,
        size: Vec3,
        tex: str | None = None,
        rgba: tuple[float, float, float, float] = (1, 1, 1, 1),
        yaw_deg: float = 0.0,
    ) -> int:
        """A visual-only box (no collision shape)."""
        half = [s / 2.0 for s in size]
        vis = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=self.cid
        )
        body = pb.createMultiBody(
            baseMass=0,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=vis,
            basePosition=center,
            baseOrientation=pb.getQuaternionFromEuler([0, 0, math.radians(yaw_deg)]),
            physicsClientId=self.cid,
        )
        if tex is not None:
            pb.changeVisualShape(
                body, -1, textureUniqueId=self.texture_id(tex), physicsClientId=self.cid
            )
            self.body_textures[int(body)] = tex
        return int(body)

    # -- obstacles ------------------------------------------------------------------------

    def obstacle(self, spec: ObstacleSpec) -> int:
        """Create an obstacle with collision geometry and the collision response disabled."""
        cid = self.cid
        r = spec.size / 2.0
        if spec.shape in ("box", "cracker_box", "wooden_block", "metal_bar"):
            half = list(_box_half_extents(spec.shape, spec.size))
            vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=cid)
        elif spec.shape == "hand":
            vis, col = self._hand_shapes(spec.size)
        elif spec.shape == "buckyball":
            path = str(self.assets.mesh_obj("buckyball", buckyball_mesh(1.0)))
            scale = [r, r, r]
            vis = pb.createVisualShape(
                pb.GEOM_MESH, fileName=path, meshScale=scale, physicsClientId=cid
            )
            col = pb.createCollisionShape(
                pb.GEOM_MESH, fileName=path, meshScale=scale, physicsClientId=cid
            )
        elif spec.shape == "spiky_sphere":
            core = r / 1.6
            path = str(self.assets.mesh_obj(f"spiky_{core:.4f}", spiky_sphere_mesh(core)))
            vis = pb.createVisualShape(pb.GEOM_MESH, fileName=path, physicsClientId=cid)
            cone = str(self.assets.mesh_obj(f"spike_{core:.4f}", spike_cone(core)))
            pos, rots = spike_frames(core)
            quats = [_quat_from_matrix(m) for m in rots]
            n = len(pos)
            col = pb.createCollisionShapeArray(
                shapeTypes=[pb.GEOM_SPHERE] + [pb.GEOM_MESH] * n,
                radii=[core] + [0.0] * n,
                fileNames=[""] + [cone] * n,
                meshScales=[[1, 1, 1]] * (n + 1),
                collisionFramePositions=[[0, 0, 0], *pos.tolist()],
                collisionFrameOrientations=[[0, 0, 0, 1], *quats],
                physicsClientId=cid,
            )
        elif spec.shape == "rock":
            path = str(
                self.assets.mesh_obj(f"rock_s{spec.mesh_seed}", rock_mesh(1.0, spec.mesh_seed))
            )
            scale = [r, r, r]
            vis = pb.createVisualShape(
                pb.GEOM_MESH, fileName=path, meshScale=scale, physicsClientId=cid
            )
            col = pb.createCollisionShape(
                pb.GEOM_MESH, fileName=path, meshScale=scale, physicsClientId=cid
            )
        else:  # pragma: no cover - Literal exhausts the cases
            msg = f"unknown obstacle shape {spec.shape!r}"  # type: ignore[unreachable]
            raise SimError(msg)
        if vis < 0 or col < 0:
            msg = f"pybullet could not create the {spec.shape} obstacle"
            raise SimError(msg)
        body = int(
            pb.createMultiBody(
                baseMass=0,
                baseCollisionShapeIndex=col,
                baseVisualShapeIndex=vis,
                basePosition=spec.position,
                baseOrientation=pb.getQuaternionFromEuler([0, 0, math.radians(spec.yaw_deg)]),
                physicsClientId=cid,
            )
        )
        # No collision response: the EE passes through and overlaps are counted (§3).
        pb.setCollisionFilterGroupMask(body, -1, 0, 0, physicsClientId=cid)
        color = INTRINSIC_COLORS.get(spec.shape, spec.color)
        tex, rgba = COLORS[color]
        pb.changeVisualShape(body, -1, rgbaColor=rgba, physicsClientId=cid)
        if tex is not None:
            pb.changeVisualShape(
                body, -1, textureUniqueId=self.texture_id(tex), physicsClientId=cid
            )
            self.body_textures[body] = tex
        return body

    def _hand_shapes(self, size: float) -> tuple[int, int]:
        """Visual (one mesh) and collision (boxes + capsules) shapes of the hand."""
        cid = self.cid
        path = str(self.assets.mesh_obj(f"hand_{size:.4f}", hand_mesh(size)))
        vis = pb.createVisualShape(pb.GEOM_MESH, fileName=path, physicsClientId=cid)
        parts = hand_parts(size)
        col = pb.createCollisionShapeArray(
            shapeTypes=[pb.GEOM_BOX if p.kind == "box" else pb.GEOM_CAPSULE for p in parts],
            radii=[p.dims[0] if p.kind == "capsule" else 0.0 for p in parts],
            halfExtents=[list(p.dims) if p.kind == "box" else [0.0] * 3 for p in parts],
            lengths=[p.dims[1] if p.kind == "capsule" else 0.0 for p in parts],
            collisionFramePositions=[list(p.center) for p in parts],
            collisionFrameOrientations=[list(p.quaternion()) for p in parts],
            physicsClientId=cid,
        )
        return int(vis), int(col)

    def stand(self, body: int, spec: ObstacleSpec) -> int:
        """A visual-only stand from the floor up to the bottom of obstacle ``body``."""
        lo, hi = pb.getAABB(body, physicsClientId=self.cid)
        top = float(lo[2])
        foot = (0.8 * (hi[0] - lo[0]), 0.8 * (hi[1] - lo[1]))
        x, y, _ = spec.position
        return self.box((x, y, top / 2), (foot[0], foot[1], top), "dark_wood")

    def table(self, spec: TableSpec) -> list[int]:
        """Table (top + legs) and the object on it; visual only."""
        x0, x1 = spec.x_range
        y0, y1 = spec.y_range
        th = 0.03
        ids = [
            self.box(
                ((x0 + x1) / 2, (y0 + y1) / 2, spec.top_z - th / 2), (x1 - x0, y1 - y0, th), "wood"
            )
        ]
        leg_h = spec.top_z - th
        ids += [
            self.box((lx, ly, leg_h / 2), (0.04, 0.04, leg_h), "dark_wood")
            for lx in (x0 + 0.04, x1 - 0.04)
            for ly in (y0 + 0.04, y1 - 0.04)
        ]
        ids.append(self.box(spec.object_position, spec.object_size, "cardboard"))
        return ids

    # -- whole scene ----------------------------------------------------------------------

    def build(self, spec: SceneSpec) -> BuiltScene:
        """Build background, table and obstacles (in that order)."""
        bg = BACKGROUNDS.get(spec.background)(self)
        props = list(bg.bodies)
        if spec.table is not None:
            props += self.table(spec.table)
        ids, names = [], []
        for i, ob in enumerate(spec.obstacles):
            ids.append(self.obstacle(ob))
            names.append(f"{ob.shape}#{i}")
            if ob.stand:
                props.append(self.stand(ids[-1], ob))
        return BuiltScene(spec, bg.lighting, ids, names, props)


def _box_half_extents(shape: str, size: float) -> tuple[float, float, float]:
    """Half extents [m] of the box-shaped obstacles of overall size ``size`` [m]."""
    if shape == "cracker_box":
        k = size / 0.18
        return (0.03 * k, 0.079 * k, 0.105 * k)
    if shape == "wooden_block":
        return block_half_extents(size)
    if shape == "metal_bar":
        return bar_half_extents(size)
    r = size / 2.0
    return (r, r, r)


def _quat_from_matrix(m: NDArray[np.float64]) -> list[float]:
    """(x, y, z, w) quaternion of a rotation matrix (Shepperd's method)."""
    tr = float(np.trace(m))
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = (
            0.25 * s,
            (m[2, 1] - m[1, 2]) / s,
            (m[0, 2] - m[2, 0]) / s,
            (m[1, 0] - m[0, 1]) / s,
        )
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        w, x, y, z = (
            (m[2, 1] - m[1, 2]) / s,
            0.25 * s,
            (m[0, 1] + m[1, 0]) / s,
            (m[0, 2] + m[2, 0]) / s,
        )
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        w, x, y, z = (
            (m[0, 2] - m[2, 0]) / s,
            (m[0, 1] + m[1, 0]) / s,
            0.25 * s,
            (m[1, 2] + m[2, 1]) / s,
        )
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        w, x, y, z = (
            (m[1, 0] - m[0, 1]) / s,
            (m[0, 2] + m[2, 0]) / s,
            (m[1, 2] + m[2, 1]) / s,
            0.25 * s,
        )
    return [float(x), float(y), float(z), float(w)]


# -- backgrounds ---------------------------------------------------------------------------

BackgroundFn = Callable[[SceneBuilder], Background]
BACKGROUNDS: Registry[BackgroundFn] = Registry("background", group="nrtool.backgrounds")

_ROOM_X = 2.8  # back wall
#: Direction *towards* the light: Gazebo's default sun (``<direction>-0.5 0.1 -0.9``, the
#: direction the light travels) reversed, with the robot facing +x (the calibration in the
#: module docstring).
SUN_DIRECTION: Vec3 = (0.5, -0.1, 0.9)
_COS30 = math.cos(math.radians(30.0))
_ROOM_Y = 1.9  # side walls at ±


def _floor(b: SceneBuilder, tex: str) -> int:
    return b.box((1.0, 0.0, -0.01), (8.0, 6.0, 0.02), tex)


def _walls(b: SceneBuilder, tex: str, height: float = 2.6) -> list[int]:
    return [
        b.box((_ROOM_X, 0.0, height / 2), (0.05, 2 * _ROOM_Y, height), tex),
        b.box((1.0, _ROOM_Y, height / 2), (4.0, 0.05, height), tex),
        b.box((1.0, -_ROOM_Y, height / 2), (4.0, 0.05, height), tex),
        b.box((1.0, 0.0, height + 0.01), (4.0, 2 * _ROOM_Y, 0.02), tex),
    ]


@BACKGROUNDS.register("empty")
def _empty(b: SceneBuilder) -> Background:
    # The sky: Gazebo draws an unlit grey background (0.7); a vertical backdrop would face the
    # camera like the obstacles and so get ambient light only (dark, R ≈ 46), hiding every
    # obstacle above the horizon. A plane rising at 30° from the floor's far edge faces the sun
    # (n·l ≈ 0.51), so the sky renders ≈ (177, 179, 181) RGB.
    centre = (5.0 + 60.0 * _COS30, 0.0, 30.0)  # the plane's near edge on (5, y, 0)
    sky = b.box(centre, (0.1, 400.0, 120.0), "sky")
    tilt = pb.getQuaternionFromEuler([0.0, math.radians(60.0), 0.0])
    pb.resetBasePositionAndOrientation(sky, centre, tilt, physicsClientId=b.cid)
    # 10 m wide (the rooms' 6 m floor would show its side edges once the arm swerves)
    floor = b.box((1.0, 0.0, -0.01), (8.0, 10.0, 0.02), "floor_grey")
    ids = [floor, sky]
    return Background(Lighting(direction=SUN_DIRECTION, ambient=0.25, diffuse=0.9), ids)


@BACKGROUNDS.register("office")
def _office(b: SceneBuilder) -> Background:
    ids = [_floor(b, "carpet"), *_walls(b, "plaster")]
    ids.append(b.box((_ROOM_X - 0.03, 0.55, 1.45), (0.02, 0.9, 0.8), "window"))
    for dy in (-1.0, 0.0, 1.0):
        x = 2.1
        ids.append(b.box((x, dy, 0.74), (0.7, 0.8, 0.04), "wood"))
        ids += [
            b.box((lx, ly, 0.36), (0.04, 0.04, 0.72), "black")
            for lx in (x - 0.3, x + 0.3)
            for ly in (dy - 0.35, dy + 0.35)
        ]
        ids.append(b.box((x + 0.15, dy, 0.98), (0.04, 0.5, 0.32), "black"))
    ids.append(b.box((1.6, -_ROOM_Y + 0.2, 1.0), (0.8, 0.35, 2.0), "spines", yaw_deg=0.0))
    return Background(Lighting(direction=SUN_DIRECTION, ambient=0.25, diffuse=0.9), ids)


@BACKGROUNDS.register("store")
def _store(b: SceneBuilder) -> Background:
    ids = [_floor(b, "store_tiles"), *_walls(b, "plaster")]
    ids += [
        b.box((_ROOM_X - 0.2, dy, 1.0), (0.35, 0.78, 2.0), "spines")
        for dy in (-1.2, -0.4, 0.4, 1.2)
    ]
    ids.append(b.box((1.6, _ROOM_Y - 0.2, 1.0), (1.4, 0.35, 2.0), "spines"))
    rng = np.random.default_rng(23)
    for _ in range(5):
        x = float(rng.uniform(1.6, 2.3))
        y = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.9, 1.5))
        s = float(rng.uniform(0.2, 0.4))
        ids.append(b.box((x, y, s / 2), (s, s, s), "cardboard", yaw_deg=float(rng.uniform(0, 90))))
    return Background(Lighting(direction=SUN_DIRECTION, ambient=0.3, diffuse=1.0), ids)


BACKGROUNDS.register("bookstore")(_store)


@BACKGROUNDS.register("kitchen")
def _kitchen(b: SceneBuilder) -> Background:
    ids = [_floor(b, "kitchen_tiles"), *_walls(b, "wall_tiles")]
    ids.append(b.box((_ROOM_X - 0.35, 0.0, 0.45), (0.65, 2.6, 0.9), "wood"))
    ids.append(b.box((_ROOM_X - 0.35, 0.0, 0.915), (0.68, 2.62, 0.03), "dark_wood"))
    ids.append(b.box((_ROOM_X - 0.2, 0.0, 1.75), (0.35, 2.6, 0.7), "wood"))
    ids.append(b.box((_ROOM_X - 0.4, -1.55, 0.95), (0.7, 0.6, 1.9), "steel"))
    return Background(
        Lighting(
            direction=SUN_DIRECTION,
            color=(1.0, 0.85, 0.65),
            ambient=0.1,
            diffuse=0.5,
            specular=0.02,
        ),
        ids,
    )


def _lab(b: SceneBuilder, variant: str) -> Background:
    ids = [_floor(b, "lab_floor"), *_walls(b, "lab_wall"), *lab_props(b, variant, _ROOM_X)]
    direction, color, ambient, diffuse = LAB_LIGHTING[variant]
    light = Lighting(direction=direction, color=color, ambient=ambient, diffuse=diffuse)
    return Background(light, ids)


@BACKGROUNDS.register("lab1")
def _lab1(b: SceneBuilder) -> Background:
    return _lab(b, "lab1")


@BACKGROUNDS.register("lab2")
def _lab2(b: SceneBuilder) -> Background:
    return _lab(b, "lab2")
