"""The lab scene family (lab1, lab2) and the paper's real obstacles in the wrist camera."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nrtool.sim import (
    BACKGROUNDS,
    AssetCache,
    CameraConfig,
    ObstacleSpec,
    SceneBuilder,
    SceneSpec,
    World,
    WristCamera,
)
from nrtool.sim._pybullet import pb
from nrtool.sim.lab import box_mesh, capsule_mesh, hand_mesh, hand_parts
from nrtool.sim.loop import TOOL_ROTATION
from nrtool.sim.raster import raster_scene

pytestmark = pytest.mark.sim

EYE = np.array([0.0, 0.0, 0.40])


def _render(asset_dir: Path, scene: SceneSpec) -> np.ndarray:
    with World() as world:
        builder = SceneBuilder(world.cid, AssetCache(asset_dir))
        built = builder.build(scene)
        raster = raster_scene(world.cid, builder.body_textures)
        cam = WristCamera(
            world.cid,
            CameraConfig(noise_std=0.0, renderer="raster"),
            built.lighting,
            np.random.default_rng(0),
            "raster",
            raster,
        )
        return cam.render(EYE, TOOL_ROTATION)


def _signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def test_lab_backgrounds_build_dim_and_bright(asset_dir: Path) -> None:
    assert {"lab1", "lab2"} <= set(BACKGROUNDS.names())
    lab1 = _render(asset_dir, SceneSpec(background="lab1"))
    lab2 = _render(asset_dir, SceneSpec(background="lab2"))
    # lab 1: dim natural light by a window; lab 2: much brighter artificial light
    assert lab1.mean() < 60 < lab2.mean()
    assert not np.array_equal(lab1, lab2)
    # the lab 2 table's wooden front panel fills the view behind the path (reddish brown)
    mid = lab2[70:90, 40:120].astype(float).mean(axis=(0, 1))  # BGR
    assert mid[2] > mid[1] > mid[0]


@pytest.mark.parametrize(
    ("background", "shape", "min_changed"),
    [("lab1", "wooden_block", 0.05), ("lab2", "wooden_block", 0.03), ("lab2", "hand", 0.02),
     ("lab2", "metal_bar", 0.01)],
)  # fmt: skip
def test_real_obstacles_render_visibly(
    asset_dir: Path, background: str, shape: str, min_changed: float
) -> None:
    ob = ObstacleSpec(shape=shape, position=(0.4, 0.0, 0.45))
    with_ob = _render(asset_dir, SceneSpec(background=background, obstacles=(ob,)))
    empty = _render(asset_dir, SceneSpec(background=background))
    diff = np.abs(with_ob.astype(int) - empty.astype(int)).max(axis=2)
    changed = diff > 10
    assert min_changed < changed.mean() < 0.6
    _, cols = np.nonzero(changed)
    assert 50 < cols.mean() < 110  # centred horizontally (the obstacle is on the optical axis)


def test_metal_bar_contrasts_and_wooden_block_blends_in_lab2(asset_dir: Path) -> None:
    """What the paper says of R3 and R4: the metal bar stands out, the wooden block blends in."""
    empty = _render(asset_dir, SceneSpec(background="lab2")).astype(int)
    contrast = {}
    for shape in ("metal_bar", "wooden_block"):
        ob = ObstacleSpec(shape=shape, position=(0.4, 0.0, 0.45))
        img = _render(asset_dir, SceneSpec(background="lab2", obstacles=(ob,))).astype(int)
        d = img - empty
        # M1's rule: all three channels change by more than θ with one sign (θ 45, paper-real)
        fires = np.all(d > 45, axis=2) | np.all(d < -45, axis=2)
        contrast[shape] = fires.sum() / max(1, (np.abs(d).max(axis=2) > 10).sum())
    assert contrast["metal_bar"] > 0.3 and contrast["wooden_block"] < 0.1


@pytest.mark.parametrize("shape", ["wooden_block", "hand", "metal_bar"])
def test_real_obstacles_have_collision_shapes_without_response(asset_dir: Path, shape: str) -> None:
    with World() as world:
        b = SceneBuilder(world.cid, AssetCache(asset_dir))
        body = b.obstacle(ObstacleSpec(shape=shape, position=(1.0, 0.0, 0.5)))
        lo, hi = pb.getAABB(body, physicsClientId=world.cid)
        assert 0.1 < float(np.subtract(hi, lo).max()) < 0.5
        probe = pb.createMultiBody(
            0,
            pb.createCollisionShape(pb.GEOM_SPHERE, radius=0.005, physicsClientId=world.cid),
            basePosition=(1.0, 0.0, 0.5),
            physicsClientId=world.cid,
        )
        pts = pb.getClosestPoints(body, probe, 0.0, physicsClientId=world.cid)
        assert pts and min(p[8] for p in pts) < 0
        pb.stepSimulation(physicsClientId=world.cid)
        assert not pb.getContactPoints(body, probe, physicsClientId=world.cid)


def test_hand_collision_follows_the_fingers(asset_dir: Path) -> None:
    """Between two fingers above the knuckles is free space; on a finger it is not."""
    parts = hand_parts(0.18)
    fingers = [p for p in parts if p.kind == "capsule"][:4]
    with World() as world:
        b = SceneBuilder(world.cid, AssetCache(asset_dir))
        body = b.obstacle(ObstacleSpec(shape="hand", position=(0.0, 0.0, 1.0)))

        def depth(y: float, z: float) -> float:
            probe = pb.createMultiBody(
                0,
                pb.createCollisionShape(pb.GEOM_SPHERE, radius=0.001, physicsClientId=world.cid),
                basePosition=(0.0, y, 1.0 + z),
                physicsClientId=world.cid,
            )
            pts = pb.getClosestPoints(body, probe, 0.05, physicsClientId=world.cid)
            return min(p[8] for p in pts)

        tip_z = fingers[1].center[2] + 0.01
        assert depth(fingers[1].center[1], tip_z) < 0
        gap_y = (fingers[1].center[1] + fingers[2].center[1]) / 2
        assert depth(gap_y, tip_z) > 0


def test_lab_meshes_are_closed_and_outward() -> None:
    box = box_mesh((0.1, 0.2, 0.3))
    assert _signed_volume(box.vertices, box.faces) == pytest.approx(0.2 * 0.4 * 0.6)
    cap = capsule_mesh(0.01, 0.04)
    assert _signed_volume(cap.vertices, cap.faces) > 0
    assert float(np.ptp(cap.vertices[:, 2])) == pytest.approx(0.06)
    hand = hand_mesh(0.18)
    assert _signed_volume(hand.vertices, hand.faces) > 0
    height = float(np.ptp(hand.vertices[:, 2]))
    assert 0.15 < height < 0.25
    assert hand_mesh(0.36).vertices == pytest.approx(2 * hand.vertices)


def test_stand_reaches_from_the_floor_to_the_obstacle(asset_dir: Path) -> None:
    ob = ObstacleSpec(shape="wooden_block", position=(0.4, 0.0, 0.41), stand=True)
    with World() as world:
        b = SceneBuilder(world.cid, AssetCache(asset_dir))
        built = b.build(SceneSpec(background="lab1", obstacles=(ob,)))
        stand = built.prop_ids[-1]
        (vis,) = pb.getVisualShapeData(stand, physicsClientId=world.cid)
        height = vis[3][2]  # a box's full extents
        z = pb.getBasePositionAndOrientation(stand, physicsClientId=world.cid)[0][2]
        olo, _ = pb.getAABB(built.obstacle_ids[0], physicsClientId=world.cid)
        assert z - height / 2 == pytest.approx(0.0, abs=1e-6)
        assert z + height / 2 == pytest.approx(olo[2], abs=0.01)  # AABB margin
        # visual only: never a collision candidate
        assert pb.getCollisionShapeData(stand, -1, physicsClientId=world.cid) == ()
