import hashlib
import importlib.util
from math import erf, sqrt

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
    camera,
)
from nrtool.sim._pybullet import pb
from nrtool.sim.assets import icosphere
from nrtool.sim.camera import (
    _IDENTITY,
    _bgr_with_noise,
    rounded_noise_table,
    start_renderer,
    tone_table,
)
from nrtool.sim.loop import TOOL_ROTATION
from nrtool.sim.raster import raster_scene
from nrtool.sim.scenes import ObstacleMotionSpec

pytestmark = pytest.mark.sim

EYE = np.array([0.0, 0.0, 0.40])


def _render(
    asset_dir,
    scene: SceneSpec,
    seed: int = 0,
    noise: float = 0.007,
    renderer: str = "raster",
    contrast: float = 1.0,
) -> np.ndarray:
    with World() as world:
        builder = SceneBuilder(world.cid, AssetCache(asset_dir))
        built = builder.build(scene)
        raster = raster_scene(world.cid, builder.body_textures) if renderer == "raster" else None
        cam = WristCamera(
            world.cid,
            CameraConfig(noise_std=noise, renderer=renderer, contrast=contrast),
            built.lighting,
            np.random.default_rng(seed),
            renderer,
            raster,
        )
        return cam.render(EYE, TOOL_ROTATION)


def test_camera_geometry():
    cfg = CameraConfig()
    assert (cfg.width, cfg.height, cfg.rate_hz) == (160, 120, 30.0)
    assert cfg.vfov_deg == pytest.approx(54.9, abs=0.05)


@pytest.mark.parametrize("renderer", ["raster", "tiny"])
def test_camera_renders_the_obstacle_deterministically(asset_dir, renderer):
    ob = ObstacleSpec(shape="buckyball", color="red", position=(0.38, 0.0, 0.4725))
    with_ob = SceneSpec(background="empty", obstacles=(ob,))
    a = _render(asset_dir, with_ob, seed=1, renderer=renderer)
    b = _render(asset_dir, with_ob, seed=1, renderer=renderer)
    c = _render(asset_dir, with_ob, seed=2, renderer=renderer)
    empty = _render(asset_dir, SceneSpec(background="empty"), seed=1, renderer=renderer)
    assert a.shape == (120, 160, 3)
    assert a.dtype == np.uint8
    assert hashlib.sha256(a.tobytes()).digest() == hashlib.sha256(b.tobytes()).digest()
    assert not np.array_equal(a, c)  # the pixel noise follows the seed
    # red obstacle in the image centre: BGR red channel high, blue low
    centre = a[50:70, 70:90].astype(int)
    assert centre[..., 2].mean() > 40  # a dark silhouette under the sun calibration (scenes.py)
    assert centre[..., 2].mean() > 4 * centre[..., 0].mean()
    changed = np.abs(a.astype(int) - empty.astype(int)).max(axis=2) > 40
    assert 0.05 < changed.mean() < 0.6


def test_backgrounds_build_and_brightness_order(asset_dir):
    assert {"empty", "office", "store", "bookstore", "kitchen"} <= set(BACKGROUNDS.names())
    means = {
        bg: float(_render(asset_dir, SceneSpec(background=bg), noise=0.0).mean())
        for bg in ("empty", "office", "store", "kitchen")
    }
    assert means["kitchen"] < means["office"] < means["store"]
    assert means["kitchen"] < 70


@pytest.mark.parametrize("shape", ["box", "buckyball", "spiky_sphere", "rock", "cracker_box"])
def test_obstacles_have_collision_shapes_without_response(asset_dir, shape):
    with World() as world:
        b = SceneBuilder(world.cid, AssetCache(asset_dir))
        body = b.obstacle(ObstacleSpec(shape=shape, color="brick", position=(1.0, 0.0, 0.5)))
        lo, hi = pb.getAABB(body, physicsClientId=world.cid)
        size = np.subtract(hi, lo)
        assert 0.1 < size.max() < 0.25
        probe = pb.createMultiBody(
            0,
            pb.createCollisionShape(pb.GEOM_SPHERE, radius=0.01, physicsClientId=world.cid),
            basePosition=(1.0, 0.0, 0.5),
            physicsClientId=world.cid,
        )
        pts = pb.getClosestPoints(body, probe, 0.0, physicsClientId=world.cid)
        assert pts
        assert min(p[8] for p in pts) < 0
        pb.stepSimulation(physicsClientId=world.cid)
        assert not pb.getContactPoints(body, probe, physicsClientId=world.cid)


def test_spiky_sphere_has_no_false_penetration_between_spikes(asset_dir):
    size = 0.18
    core = size / 2 / 1.6
    with World() as world:
        b = SceneBuilder(world.cid, AssetCache(asset_dir))
        body = b.obstacle(ObstacleSpec(shape="spiky_sphere", position=(0.0, 0.0, 1.0), size=size))
        # a direction between spikes: the centre of an icosphere(1) face
        ico = icosphere(1)
        d = ico.vertices[ico.faces[0]].mean(axis=0)
        d /= np.linalg.norm(d)
        probe_r = 0.004
        pos = np.array([0.0, 0.0, 1.0]) + d * (core * 1.3)
        probe = pb.createMultiBody(
            0,
            pb.createCollisionShape(pb.GEOM_SPHERE, radius=probe_r, physicsClientId=world.cid),
            basePosition=pos.tolist(),
            physicsClientId=world.cid,
        )
        pts = pb.getClosestPoints(body, probe, 0.05, physicsClientId=world.cid)
        assert pts
        assert min(p[8] for p in pts) > 0  # the convex hull would report a penetration


def test_obstacle_motion():
    ob = ObstacleSpec(
        position=(0.4, 1.0, 0.4),
        motion=ObstacleMotionSpec(end=(0.4, -0.6, 0.4), speed=0.36, delay_s=0.5),
    )
    np.testing.assert_allclose(ob.position_at(0.0), [0.4, 1.0, 0.4])
    np.testing.assert_allclose(ob.position_at(1.5), [0.4, 1.0 - 0.36, 0.4])
    np.testing.assert_allclose(ob.position_at(100.0), [0.4, -0.6, 0.4])
    assert ob.motion_end_s == pytest.approx(0.5 + 1.6 / 0.36)


def test_rounded_noise_table_matches_the_rounded_gaussian():
    """The table draws rint(N(0, σ)) exactly (to 2⁻¹⁶ per level): old and new noise agree."""
    sigma = 0.007 * 255.0
    table = rounded_noise_table(sigma)
    assert table.shape == (65536,)
    assert table.dtype == np.int16
    assert not table.flags.writeable
    levels, counts = np.unique(table, return_counts=True)
    for k, c in zip(levels, counts, strict=True):
        p = 0.5 * (erf((k + 0.5) / (sigma * sqrt(2))) - erf((k - 0.5) / (sigma * sqrt(2))))
        assert abs(c / 65536 - p) <= 2.0 / 65536
    assert abs(float(np.mean(table))) < 1e-3
    assert float(np.std(table)) == pytest.approx(sqrt(sigma**2 + 1 / 12), rel=0.01)


def test_camera_noise_statistics_and_clipping(asset_dir):
    scene = SceneSpec(background="empty")
    clean = _render(asset_dir, scene, noise=0.0).astype(int)
    noisy = _render(asset_dir, scene, seed=3).astype(int)
    diff = noisy - clean
    inner = (clean > 10) & (clean < 245)
    assert abs(diff[inner].mean()) < 0.05
    assert diff[inner].std() == pytest.approx(np.sqrt((0.007 * 255) ** 2 + 1 / 12), rel=0.05)
    assert noisy.min() >= 0
    assert noisy.max() <= 255
    # camera.contrast maps the clean frame through the tone curve, with and without noise
    tone = tone_table(1.5)
    assert tone is not None
    steep = _render(asset_dir, scene, noise=0.0, contrast=1.5)
    assert np.array_equal(steep, tone[clean.astype(np.uint8)])
    steep_noisy = _render(asset_dir, scene, seed=3, contrast=1.5).astype(int)
    assert np.abs(steep_noisy - tone[clean.astype(np.uint8)].astype(int)).max() <= 10


def test_renderer_choice_is_validated():
    with pytest.raises(ValueError, match="renderer"):
        CameraConfig(renderer="vulkan")


def test_egl_falls_back_to_tiny_with_one_warning(monkeypatch):
    monkeypatch.setattr(camera, "_FAILED", set())
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda n, *a: None if n == "eglRenderer" else real(n, *a)
    )
    with World() as world:
        with pytest.warns(RuntimeWarning, match="eglRenderer"):
            assert camera.start_renderer(world.cid, "egl") == "tiny"
        assert camera.start_renderer(world.cid, "egl") == "tiny"  # no second warning
    assert camera.start_renderer(-1, "tiny") == "tiny"


def test_egl_renderer_sees_the_scene(asset_dir):
    """Started before the bodies (as run_trial does), EGL renders the obstacle."""
    ob = ObstacleSpec(shape="buckyball", color="red", position=(0.38, 0.0, 0.4725))
    images = {}
    for with_ob in (False, True):
        with World() as world:
            name = start_renderer(world.cid, "egl")
            if name != "egl":
                pytest.skip("pybullet's eglRenderer plugin does not start here")
            scene = SceneSpec(background="empty", obstacles=(ob,) if with_ob else ())
            built = SceneBuilder(world.cid, AssetCache(asset_dir)).build(scene)
            cfg = CameraConfig(renderer="egl", noise_std=0.0)
            cam = WristCamera(world.cid, cfg, built.lighting, np.random.default_rng(0), name)
            assert cam.renderer == "egl"
            images[with_ob] = cam.render(EYE, TOOL_ROTATION).astype(int)
    changed = np.abs(images[True] - images[False]).max(axis=2) > 40
    assert 0.05 < changed.mean() < 0.6


def test_noise_pass_equals_the_numpy_reference():
    table = rounded_noise_table(0.007 * 255.0)
    rng = np.random.default_rng(5)
    rgba = rng.integers(0, 256, (12, 16, 4), dtype=np.uint8)
    u = rng.integers(0, 65536, (12, 16, 3), dtype=np.uint16)
    ref = np.clip(rgba[..., 2::-1].astype(np.int16) + table[u], 0, 255).astype(np.uint8)
    assert np.array_equal(_bgr_with_noise(rgba, u, table, _IDENTITY), ref)
    tone = tone_table(1.6)
    assert tone is not None
    ref = np.clip(tone[rgba[..., 2::-1]].astype(np.int16) + table[u], 0, 255).astype(np.uint8)
    assert np.array_equal(_bgr_with_noise(rgba, u, table, tone), ref)


def test_the_tone_curve_scales_differences_about_mid_grey():
    assert tone_table(1.0) is None  # contrast 1 leaves the rendered frames untouched
    t = tone_table(1.5)
    assert t is not None
    assert t[128] == 128
    assert int(t[138]) - int(t[118]) == 30  # a 20-level difference becomes 30
    assert t[0] == 0 and t[255] == 255 and t[40] == 0  # clipped, monotone
    assert np.all(np.diff(t.astype(int)) >= 0)
    low = tone_table(0.5)
    assert low is not None and int(low[138]) - int(low[118]) == 10
