"""The ``raster`` renderer draws TinyRenderer's frames (issue 11 §1)."""

import numpy as np
import pytest

from nrtool.errors import SimError
from nrtool.experiments.scenarios import get_scenario
from nrtool.experiments.trial import build_trial, run_setup
from nrtool.sim import AssetCache, CameraConfig, SceneBuilder, SceneSpec, World, WristCamera
from nrtool.sim.geometry import cube_geometry, read_obj
from nrtool.sim.loop import TOOL_ROTATION
from nrtool.sim.raster import RasterScene, raster_scene
from nrtool.sim.robot import ArmConfig, Gen3, write_gen3_urdf

pytestmark = pytest.mark.sim


def _frames(scenario: str, renderer: str, sim_s: float, params: str = "paper-sim") -> np.ndarray:
    """Noise-free frames of every camera tick along the baseline path (renderer-independent)."""
    setup = build_trial(
        get_scenario(scenario), "none", params, 0,
        overrides=[f"motion.timeout_s={sim_s}", "camera.noise_std=0",
                   f"camera.renderer={renderer}"],
    )  # fmt: skip
    res = run_setup(setup, record_frames=True, render_all_ticks=True)
    assert res.trajectory.meta["renderer"] == renderer
    return np.asarray(res.frames.frames)


def _assert_same(a: np.ndarray, b: np.ndarray) -> None:
    assert a.shape == b.shape
    differ = np.any(a != b, axis=-1)
    # identical on this machine; a few edge pixels may round differently on another CPU
    assert differ.mean() <= 1e-3, f"{differ.mean():.2e} of the pixels differ"
    assert np.abs(a.astype(int) - b.astype(int)).mean() < 0.05


@pytest.mark.parametrize(
    ("scenario", "params"),
    [("12", "paper-sim"), ("20", "tuned_task1")],  # empty + static spiky; kitchen + moving box
)
@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_raster_draws_tinyrenderer_frames(scenario, params):
    _assert_same(_frames(scenario, "raster", 1.0, params), _frames(scenario, "tiny", 1.0, params))


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["1", "5", "8", "14", "24", "26", "29", "31"])
def test_raster_draws_tinyrenderer_frames_along_whole_paths(scenario):
    """Every background, obstacle shape, colour and motion, and Task 3's table."""
    _assert_same(_frames(scenario, "raster", 6.0), _frames(scenario, "tiny", 6.0))


def test_cube_geometry_is_pybullets_textured_box():
    g = cube_geometry((1.0, 2.0, 3.0))
    assert g.pos.shape == (12, 3, 3)
    assert np.allclose(np.abs(g.pos).max(axis=(0, 1)), [1.0, 2.0, 3.0])
    # outward normals, counter-clockwise winding seen from outside
    n = np.cross(g.pos[:, 1] - g.pos[:, 0], g.pos[:, 2] - g.pos[:, 0])
    assert np.all(np.einsum("ij,ij->i", n, g.nrm[:, 0]) > 0)
    assert g.uv.min() >= 0
    assert g.uv.max() <= 1


def test_read_obj_fans_polygons_and_keeps_attributes(tmp_path):
    obj = tmp_path / "quad.obj"
    obj.write_text(
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 2\n"
        "f 1/1/1 2/2/1 3/3/1 4/4/1\n"
    )
    g = read_obj(obj, scale=(2.0, 1.0, 1.0))
    assert g.pos.shape == (2, 3, 3)
    assert np.allclose(g.pos[0], [[0, 0, 0], [2, 0, 0], [2, 1, 0]])
    assert np.allclose(g.nrm, [0, 0, 1])  # normalised
    assert np.allclose(g.uv[1], [[0, 0], [1, 1], [0, 1]])
    (tmp_path / "empty.obj").write_text("v 0 0 0\n")
    with pytest.raises(SimError, match=r"empty\.obj: no faces"):
        read_obj(tmp_path / "empty.obj")
    with pytest.raises(SimError, match="cannot read"):
        read_obj(tmp_path / "missing.obj")


def test_raster_needs_its_scene_and_rejects_unsupported_shapes(asset_dir):
    with World() as world:
        built = SceneBuilder(world.cid, AssetCache(asset_dir)).build(SceneSpec(background="empty"))
        with pytest.raises(SimError, match="needs the scene"):
            WristCamera(world.cid, CameraConfig(), built.lighting, np.random.default_rng(0))
        arm = Gen3(world.cid, write_gen3_urdf(AssetCache(asset_dir).root), ArmConfig())
        with pytest.raises(SimError, match=r"not supported|links"):
            RasterScene(world.cid, {})  # the arm's links: not drawn, must be skipped
        scene = raster_scene(world.cid, {}, skip_bodies=(arm.body,))
        with pytest.raises(SimError, match="shadow"):
            WristCamera(
                world.cid, CameraConfig(shadow=True), built.lighting,
                np.random.default_rng(0), "raster", scene,
            )  # fmt: skip
        cam = WristCamera(
            world.cid, CameraConfig(noise_std=0.0), built.lighting,
            np.random.default_rng(0), "raster", scene,
        )  # fmt: skip
        img = cam.render(np.array([0.0, 0.0, 0.4]), TOOL_ROTATION)
        assert img.shape == (120, 160, 3)
        assert img.dtype == np.uint8
