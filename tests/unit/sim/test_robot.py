import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from nrtool.errors import SimError
from nrtool.sim import ArmConfig, AssetCache, World
from nrtool.sim.gen3_model import (
    HOME_Q,
    JOINTS,
    dh_forward_kinematics,
    gen3_urdf,
    rotvec_from_matrix,
    urdf_forward_kinematics,
)
from nrtool.sim.loop import TOOL_ROTATION
from nrtool.sim.robot import Gen3, write_gen3_urdf

pytestmark = pytest.mark.sim


def test_urdf_joint_table_and_limits():
    root = ET.fromstring(gen3_urdf())
    joints = root.findall("joint")
    assert len(joints) == 10
    movable = [j for j in joints if j.get("type") != "fixed"]
    assert [j.get("name") for j in movable] == [f"joint_{i}" for i in range(1, 8)]
    limits = {j.get("name"): j.find("limit") for j in movable}
    for name, lim in (("joint_2", 2.24), ("joint_4", 2.57), ("joint_6", 2.09)):
        assert float(limits[name].get("upper")) == lim
        assert float(limits[name].get("lower")) == -lim
    assert float(limits["joint_1"].get("velocity")) == 1.3963
    assert float(limits["joint_7"].get("effort")) == 9
    assert not root.findall(".//mesh")  # primitives only
    masses = [float(m.get("value")) for m in root.findall("link/inertial/mass")]
    arm_mass = sum(m for m in masses if m > 0.01) - 0.072  # without the camera box
    assert arm_mass == pytest.approx(8.19, abs=0.01)


def test_forward_kinematics_named_poses_match_spec():
    zero = urdf_forward_kinematics(np.zeros(7))
    np.testing.assert_allclose(zero[:3, 3], [0.0, -0.0249, 1.1874], atol=1e-4)
    np.testing.assert_allclose(zero[:3, 2], [0, 0, 1], atol=1e-6)
    home = urdf_forward_kinematics(HOME_Q)
    np.testing.assert_allclose(home[:3, 3], [0.456, 0.002, 0.434], atol=1e-3)
    # approach (tool z) = base +x; tool x = base +y; tool y ("top") = base +z
    np.testing.assert_allclose(home[:3, 2], [1, 0, 0], atol=5e-3)
    np.testing.assert_allclose(home[:3, 0], [0, 1, 0], atol=5e-3)
    np.testing.assert_allclose(home[:3, 1], [0, 0, 1], atol=5e-3)


def test_dh_cross_check(rng):
    pos, rot = [], []
    for _ in range(300):
        q = rng.uniform(-math.pi, math.pi, 7)
        a, b = urdf_forward_kinematics(q), dh_forward_kinematics(q)
        pos.append(np.linalg.norm(a[:3, 3] - b[:3, 3]))
        rot.append(np.abs(a[:3, :3] - b[:3, :3]).max())
    assert max(pos) < 0.5e-3  # spec: ≤ 0.45 mm from DH rounding
    assert max(rot) < 1e-4


@pytest.fixture
def arm(asset_dir):
    with World() as world:
        yield world, Gen3(world.cid, write_gen3_urdf(AssetCache(asset_dir).root))


def test_pybullet_fk_matches_numpy(arm, rng):
    _, robot = arm
    for _ in range(20):
        q = rng.uniform(-2.0, 2.0, 7)
        robot.set_joints(q)
        p, r = robot.tool_pose()
        ref = urdf_forward_kinematics(q)
        np.testing.assert_allclose(p, ref[:3, 3], atol=5e-6)
        np.testing.assert_allclose(r, ref[:3, :3], atol=1e-6)


def test_dls_tracks_a_commanded_twist(asset_dir):
    with World() as world:
        robot = Gen3(world.cid, write_gen3_urdf(AssetCache(asset_dir).root))
        robot.solve_ik([-0.1, 0.3, 0.4], TOOL_ROTATION)
        p0, _ = robot.tool_pose()
        v = np.array([0.05, -0.04, 0.03])
        for _ in range(240):  # 2 s at 120 Hz
            robot.command(v, 1 / 120)
            robot.apply(1 / 240)
            robot.apply(1 / 240)
        p, r = robot.tool_pose()
        # first-order twist lag τ = 0.1 s: displacement = v (T − τ(1 − e^{−T/τ}))
        expected = v * (2.0 - 0.1)
        # open loop; the DLS damping (λ = 0.05) lags by a few per cent, the PID closes the loop
        np.testing.assert_allclose(p - p0, expected, rtol=0.06, atol=1e-3)
        assert math.degrees(np.linalg.norm(rotvec_from_matrix(TOOL_ROTATION @ r.T))) < 0.5
        assert np.all(np.abs(robot.qdot) <= robot.qdot_max + 1e-9)


def test_kortex_mode_is_undamped_at_the_workspace_edge(asset_dir):
    peaks = {}
    for control in ("dls", "kortex_sim"):
        with World() as world:
            robot = Gen3(
                world.cid, write_gen3_urdf(AssetCache(asset_dir).root), ArmConfig(control=control)
            )
            robot.solve_ik([0.55, 0.3, 0.4], TOOL_ROTATION)
            peak = 0.0
            for _ in range(360):  # push 0.2 m/s outward for 3 s
                robot.command([0.2, 0.0, 0.0], 1 / 120)
                robot.apply(1 / 120)
                peak = max(peak, float(np.abs(robot.qdot).max()))
            peaks[control] = peak
    assert peaks["dls"] <= 1.3963 + 1e-9
    assert peaks["kortex_sim"] > peaks["dls"]


def test_unreachable_start_raises(arm):
    _, robot = arm
    with pytest.raises(SimError, match="cannot reach"):
        robot.solve_ik([2.0, 0.0, 0.4], TOOL_ROTATION)


def test_joint_table_matches_spec_rows():
    assert JOINTS[0].xyz == (0, 0, 0.15643)
    assert JOINTS[6].xyz == (0, -0.10593, -0.00017505)
    assert JOINTS[7].xyz == (0, 0, -0.061525)


def test_dls_clamps_a_joint_at_its_limit_and_re_solves_with_the_others(asset_dir):
    # The elbow (joint 4) at its limit with a twist that the plain DLS solution would drive
    # further past it: the clamped solver stops the joint at the limit and lets the other six
    # joints carry the twist, so the executed twist is at least as close to the command as
    # plain DLS followed by clipping (the behaviour before joint clamping).
    with World() as world:
        robot = Gen3(world.cid, write_gen3_urdf(AssetCache(asset_dir).root))
        robot.set_joints([0.56, -0.34, 0.78, -2.57, -1.87, 1.43, 1.95])
        jl, ja = robot.jacobian()
        j = np.vstack([jl, ja])
        twist = np.array([0.077, -0.126, -0.03, 0.0, 0.0, 0.0])
        dt = 1 / 120
        lam2 = robot.config.damping**2
        plain = j.T @ np.linalg.solve(j @ j.T + lam2 * np.eye(6), twist)
        assert robot.q[3] + plain[3] * dt < robot.lower[3]  # the case being tested
        clipped = (np.clip(robot.q + plain * dt, robot.lower, robot.upper) - robot.q) / dt
        qdot = robot._dls_clamped(j, twist, dt)
        q_new = robot.q + qdot * dt
        assert np.all(q_new >= robot.lower - 1e-12)
        assert np.all(q_new <= robot.upper + 1e-12)
        assert qdot[3] == pytest.approx((robot.lower[3] - robot.q[3]) / dt)
        err = np.linalg.norm(j @ qdot - twist)
        assert err < np.linalg.norm(j @ clipped - twist)
