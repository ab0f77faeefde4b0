"""``replay-trial --from-recording`` of ROS1/ROS2 bags and MCAP files with pose topics.

The bags are written in tmp_path by rosbags' writers (an independent serialiser): an EE path
straight through scenario 15's obstacle, and the obstacle's pose on a second topic.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from nrtool.errors import ReaderError
from nrtool.experiments.replay import load_pose_recording, replay_recording
from nrtool.experiments.scenarios import get_scenario
from nrtool.io import open_recording

T = np.arange(0.0, 3.0, 0.05)
PATH = np.stack([np.linspace(0.0, 0.65, len(T)), np.zeros(len(T)), np.full(len(T), 0.40)], 1)
T0_NS = 1_700_000_000_000_000_000
OBSTACLE = (0.38, 0.02, 0.41)  # scenario 15's obstacle centre


@pytest.fixture(scope="module")
def assets(tmp_path_factory):
    return tmp_path_factory.mktemp("assets")


def _msgs(ts, kind: str, obstacle=OBSTACLE):
    """(topic, type, [(t_ns, message)]) of the EE path and the obstacle pose."""
    Time = ts.types["builtin_interfaces/msg/Time"]
    Header = ts.types["std_msgs/msg/Header"]
    hkw = {"seq": 0} if "seq" in [f for f, _ in ts.fielddefs["std_msgs/msg/Header"][1]] else {}
    Point = ts.types["geometry_msgs/msg/Point"]
    Quat = ts.types["geometry_msgs/msg/Quaternion"]
    Vec = ts.types["geometry_msgs/msg/Vector3"]

    def header(t_ns, frame="world"):
        return Header(stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id=frame, **hkw)

    ee = []
    for t, p in zip(T, PATH, strict=True):
        t_ns = T0_NS + round(t * 1e9)
        if kind == "pose":
            m = ts.types["geometry_msgs/msg/PoseStamped"](
                header=header(t_ns),
                pose=ts.types["geometry_msgs/msg/Pose"](
                    position=Point(x=p[0], y=p[1], z=p[2]), orientation=Quat(x=0, y=0, z=0, w=1)
                ),
            )
        else:  # a TF stream with the tool and an unrelated frame in one message
            tf = ts.types["geometry_msgs/msg/TransformStamped"]
            rot = Quat(x=0, y=0, z=0, w=1)
            m = ts.types["tf2_msgs/msg/TFMessage"](
                transforms=[
                    tf(header=header(t_ns), child_frame_id="base",
                       transform=ts.types["geometry_msgs/msg/Transform"](
                           translation=Vec(x=9.0, y=9.0, z=9.0), rotation=rot)),
                    tf(header=header(t_ns), child_frame_id="tool_frame",
                       transform=ts.types["geometry_msgs/msg/Transform"](
                           translation=Vec(x=p[0], y=p[1], z=p[2]), rotation=rot)),
                ]
            )  # fmt: skip
        ee.append((t_ns, m))
    ob = [
        (
            T0_NS + round(t * 1e9),
            ts.types["geometry_msgs/msg/PointStamped"](
                header=header(T0_NS + round(t * 1e9)), point=Point(*obstacle)
            ),
        )
        for t in (0.0, 3.0)
    ]
    if kind == "pose":
        ee_topic = ("/arm/ee_pose", "geometry_msgs/msg/PoseStamped")
    else:
        ee_topic = ("/tf", "tf2_msgs/msg/TFMessage")
    return [(*ee_topic, ee), ("/obstacle/point", "geometry_msgs/msg/PointStamped", ob)]


def _write(tmp_path, fmt: str, kind: str = "pose", obstacle=OBSTACLE):
    tmp_path.mkdir(parents=True, exist_ok=True)
    if fmt == "ros1":
        ts = get_typestore(Stores.ROS1_NOETIC)
        # rosbags' Noetic store has no tf2_msgs; its definition is one line
        ts.register(
            get_types_from_msg(
                "geometry_msgs/TransformStamped[] transforms\n", "tf2_msgs/msg/TFMessage"
            )
        )
        path = tmp_path / "poses.bag"
        with Writer1(path) as w:
            for topic, typ, msgs in _msgs(ts, kind, obstacle):
                conn = w.add_connection(topic, typ, typestore=ts)
                for t_ns, m in msgs:
                    w.write(conn, t_ns, ts.serialize_ros1(m, typ))
        return path
    ts = get_typestore(Stores.ROS2_HUMBLE)
    path = tmp_path / f"poses_{fmt}"
    plugin = StoragePlugin.SQLITE3 if fmt == "ros2" else StoragePlugin.MCAP
    with Writer2(path, version=9, storage_plugin=plugin) as w:
        for topic, typ, msgs in _msgs(ts, kind, obstacle):
            conn = w.add_connection(topic, typ, typestore=ts)
            for t_ns, m in msgs:
                w.write(conn, t_ns, ts.serialize_cdr(m, typ))
    return path


@pytest.mark.parametrize("fmt", ["ros1", "ros2", "ros2-mcap"])
def test_bag_pose_topics_are_read_in_the_task_frame(tmp_path, fmt):
    path = _write(tmp_path, fmt)
    with open_recording(path) as rec:
        assert sorted(rec.pose_topics()) == ["/arm/ee_pose", "/obstacle/point"]
        t_us, xyz = rec.read_positions("/arm/ee_pose")
    np.testing.assert_array_equal(t_us - t_us[0], np.round(T * 1e6).astype(np.int64))
    np.testing.assert_allclose(xyz, PATH)
    arrays, meta = load_pose_recording(path)  # both topics picked by name
    assert meta == {"ee_topic": "/arm/ee_pose", "obstacle_topic": "/obstacle/point"}
    np.testing.assert_allclose(arrays["t"], T, atol=1e-9)
    np.testing.assert_allclose(arrays["obstacle"], np.tile(OBSTACLE, (len(T), 1)))


@pytest.mark.parametrize("fmt", ["ros1", "ros2-mcap"])
def test_a_bag_replays_to_collisions_and_a_clear_path_does_not(tmp_path, assets, fmt):
    sc = get_scenario("15")
    hit = replay_recording(
        _write(tmp_path / "a", fmt), tmp_path / "out_a", scenario=sc, asset_dir=assets, plot=False
    )
    assert hit.joint_states == "ik"
    assert hit.metrics["N_collisions"] >= 1
    assert hit.metrics["l_Y"] == pytest.approx(0.65, abs=1e-3)
    # the same EE path with the recorded obstacle 3 m to the side: no collision, success
    away = (OBSTACLE[0], OBSTACLE[1] + 3.0, OBSTACLE[2])
    clear = replay_recording(
        _write(tmp_path / "b", fmt, obstacle=away), tmp_path / "out_b", scenario=sc,
        asset_dir=assets, plot=False,
    )  # fmt: skip
    assert clear.metrics["N_collisions"] == 0
    assert clear.metrics["S"] == 1


def test_tf_streams_need_and_follow_a_child_frame(tmp_path, assets):
    path = _write(tmp_path, "ros2", kind="tf")
    with pytest.raises(ReaderError, match="name the child frame"):
        load_pose_recording(path, ee_topic="/tf")
    with pytest.raises(ReaderError, match="no pose messages for child frame 'nope'"):
        load_pose_recording(path, ee_topic="/tf@nope")
    arrays, meta = load_pose_recording(path, ee_topic="/tf@tool_frame")
    np.testing.assert_allclose(arrays["y"], PATH)
    assert meta["obstacle_topic"] == "/obstacle/point"


def test_cli_replays_a_bag_and_reports_bad_topics(tmp_path, cli):
    path = _write(tmp_path, "ros1", kind="tf")
    args = ["replay-trial", "--from-recording", str(path), "--scenario", "15", "--no-plot"]
    code, out, err = cli(
        [*args, "--ee-topic", "/tf@tool_frame", "-o", str(tmp_path / "r1"), "--json"]
    )
    assert code == 0, err
    assert json.loads(out)["N_collisions"] >= 1
    # a TF bag without --ee-topic: two pose topics and neither is named like an EE
    code, _, err = cli([*args, "-o", str(tmp_path / "r2")])
    assert code == 1
    assert "--ee-topic" in err and "/tf" in err and "Traceback" not in err
    code, _, err = cli(
        ["replay-trial", "--scenario", "15", "--ee-topic", "/x", "-o", str(tmp_path / "r3")]
    )
    assert code == 2  # a usage error (an option that needs another)
    assert "--from-recording" in err


@pytest.mark.parametrize(
    "typ", ["nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseWithCovarianceStamped",
            "geometry_msgs/msg/TransformStamped"],
)  # fmt: skip
def test_every_pose_type_gives_its_position(tmp_path, typ):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    Point = ts.types["geometry_msgs/msg/Point"]
    Quat = ts.types["geometry_msgs/msg/Quaternion"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    hdr = ts.types["std_msgs/msg/Header"](stamp=Time(sec=0, nanosec=0), frame_id="world")
    pose = ts.types["geometry_msgs/msg/Pose"](
        position=Point(x=0.1, y=-0.2, z=0.3), orientation=Quat(x=0, y=0, z=0, w=1)
    )
    cov = np.zeros(36)
    pwc = ts.types["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov)
    if typ == "nav_msgs/msg/Odometry":
        Vec = ts.types["geometry_msgs/msg/Vector3"]
        tw = ts.types["geometry_msgs/msg/Twist"](
            linear=Vec(x=0, y=0, z=0), angular=Vec(x=0, y=0, z=0)
        )
        twc = ts.types["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=cov)
        m = ts.types[typ](header=hdr, child_frame_id="tool", pose=pwc, twist=twc)
    elif typ == "geometry_msgs/msg/PoseWithCovarianceStamped":
        m = ts.types[typ](header=hdr, pose=pwc)
    else:
        Vec = ts.types["geometry_msgs/msg/Vector3"]
        tr = ts.types["geometry_msgs/msg/Transform"](
            translation=Vec(x=0.1, y=-0.2, z=0.3), rotation=Quat(x=0, y=0, z=0, w=1)
        )
        m = ts.types[typ](header=hdr, child_frame_id="tool", transform=tr)
    path = tmp_path / "bag"
    with Writer2(path, version=9) as w:
        conn = w.add_connection("/p", typ, typestore=ts)
        for k in range(3):  # header stamp unset: the log time is used
            w.write(conn, T0_NS + k * 50_000_000, ts.serialize_cdr(m, typ))
    with open_recording(path) as rec:
        t_us, xyz = rec.read_positions("/p")
    np.testing.assert_array_equal(t_us - t_us[0], [0, 50_000, 100_000])
    np.testing.assert_allclose(xyz, [[0.1, -0.2, 0.3]] * 3)
    with open_recording(path) as rec, pytest.raises(ReaderError, match="no topic"):
        rec.read_positions("/nope")
