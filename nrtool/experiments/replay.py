"""Kinematic replay of a recorded EE trajectory: collisions and metrics offline.

``nrtool replay-trial --from-recording REC`` takes a recorded end-effector trajectory and an
obstacle path and recomputes, in pybullet, the EE/obstacle overlaps and every §10 metric without
running the controller. Inputs:

* a trajectory HDF5 written by ``replay-trial`` (``trajectory.h5``): the joint states ``q`` are
  replayed exactly (``resetJointState``), the obstacle is moved along the recorded path and the
  scenario is read from the file's metadata — the metrics equal the live trial's bit for bit;
* an ``.npz`` with ``t`` (n,) [s] and ``y`` (n, 3) [m] and optionally ``obstacle`` (n, 3) [m],
  ``q`` (n, 7) [rad], ``goal`` (3,) [m];
* a ``.csv`` with a header row naming the columns ``t, x, y, z`` and optionally
  ``ox, oy, oz`` (obstacle centre) — comma separated, one sample per row;
* a ROS1 bag, ROS2 bag or MCAP file with pose topics (``geometry_msgs/PoseStamped``,
  ``PoseWithCovarianceStamped``, ``TransformStamped``, ``PointStamped``, ``nav_msgs/Odometry``
  or ``tf2_msgs/TFMessage``): the EE topic is ``ee_topic`` (``--ee-topic``; default: the one
  pose topic whose name mentions ee / end_effector / tool / tcp / gripper, or the only pose
  topic), the obstacle topic ``obstacle_topic`` (default: the one whose name mentions
  obstacle, else none). A TF stream is named ``TOPIC@CHILD_FRAME``. Positions must be in the
  task frame (x towards the goal, y left, z up, metres); times are the header stamps (log time
  when unset), taken relative to the first EE sample; the obstacle is linearly interpolated
  onto the EE stamps (held constant outside its range).

Without joint states each pose is solved by IK with the camera orientation of the closed loop
(tool z along +x, camera up +z), seeded with the previous solution. Without an obstacle path the
scenario's scripted obstacle motion is used.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.documents import METRICS, ReplayDocument
from nrtool.core.trajectory import Trajectory
from nrtool.errors import ConfigError, ReaderError, SimError
from nrtool.experiments.scenarios import Scenario, get_scenario
from nrtool.experiments.trial_files import check_output_dir
from nrtool.experiments.trial_stats import perception_means
from nrtool.io import open_recording
from nrtool.io.ros.recording import MessageRecording
from nrtool.io.trajectory_h5 import (
    is_trajectory_h5,
    read_perception_h5,
    read_trajectory_h5,
    write_trajectory_h5,
)
from nrtool.metrics.trajectory import trial_metrics
from nrtool.reporting.trial_plots import plot_trajectory
from nrtool.sim._pybullet import pb
from nrtool.sim.assets import AssetCache
from nrtool.sim.collisions import pair_overlaps
from nrtool.sim.loop import TOOL_ROTATION
from nrtool.sim.robot import EE_COLLISION_LINKS, Gen3, write_gen3_urdf
from nrtool.sim.scenes import SceneBuilder
from nrtool.sim.world import World

__all__ = ["load_pose_recording", "replay_kinematic", "replay_recording"]


def _csv(path: Path) -> dict[str, NDArray[np.float64]]:
    try:
        text = path.read_text().strip().splitlines()
    except OSError as err:
        msg = f"{path}: cannot read: {err}"
        raise ReaderError(msg) from err
    if len(text) < 2:
        msg = f"{path}: expected a header row and at least one sample"
        raise ReaderError(msg)
    names = [c.strip().lower() for c in text[0].split(",")]
    need = {"t", "x", "y", "z"}
    if not need <= set(names):
        msg = f"{path}: header must name columns t, x, y, z (got {', '.join(names)})"
        raise ReaderError(msg)
    try:
        data = np.asarray([[float(v) for v in row.split(",")] for row in text[1:]], np.float64)
    except ValueError as err:
        msg = f"{path}: not numeric CSV: {err}"
        raise ReaderError(msg) from None
    if data.ndim != 2 or data.shape[1] != len(names):
        msg = f"{path}: every row needs {len(names)} values"
        raise ReaderError(msg)
    col = {n: data[:, i] for i, n in enumerate(names)}
    out = {"t": col["t"], "y": np.stack([col["x"], col["y"], col["z"]], axis=1)}
    if {"ox", "oy", "oz"} <= set(names):
        out["obstacle"] = np.stack([col["ox"], col["oy"], col["oz"]], axis=1)
    return out


_EE_NAME = re.compile(r"(^|[/_])(ee|end_effector|tool|tcp|gripper)([/_]|$)", re.I)
_BAG_SUFFIXES = (".bag", ".mcap", ".db3")


def _pick_topic(topics: list[str], given: str | None, pattern: re.Pattern[str]) -> str | None:
    if given is not None:
        return given
    named = [t for t in topics if pattern.search(t)]
    return named[0] if len(named) == 1 else None


def _bag_poses(
    path: Path, ee_topic: str | None, obstacle_topic: str | None, format: str | None = None
) -> tuple[dict[str, NDArray[Any]], dict[str, Any]] | None:
    """Arrays ``t``, ``y`` (and ``obstacle``) and the topics used, from a bag/MCAP file.

    Returns None when ``path`` is not a topic-based recording.
    """
    try:
        rec = open_recording(path, format=format)
    except ReaderError:
        if format is not None or path.is_dir() or path.suffix.lower() in _BAG_SUFFIXES:
            raise  # a damaged bag: its reader's message says what is wrong
        return None
    with rec:
        if not isinstance(rec, MessageRecording):
            return None
        topics = rec.pose_topics()
        ee = _pick_topic(topics, ee_topic, _EE_NAME)
        if ee is None and len(topics) == 1:
            ee = topics[0]
        if ee is None:
            listed = ", ".join(topics) or "none"
            msg = f"{path}: choose the EE pose topic with --ee-topic (pose topics: {listed})"
            raise ReaderError(msg)
        ob = _pick_topic(
            [t for t in topics if t != ee.partition("@")[0]], obstacle_topic,
            re.compile("obstacle", re.I),
        )  # fmt: skip

        def read(spec: str) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
            topic, _, child = spec.partition("@")
            t_us, xyz = rec.read_positions(topic, child or None)
            order = np.argsort(t_us, kind="stable")
            t_us, xyz = t_us[order], xyz[order]
            keep = np.append(np.diff(t_us) > 0, True)  # repeated stamps: the last sample wins
            return t_us[keep], xyz[keep]

        t_us, y = read(ee)
        out: dict[str, NDArray[Any]] = {"t": (t_us - t_us[0]) / 1e6, "y": y}
        if ob is not None:
            to, xo = read(ob)
            tt = t_us.astype(np.float64)
            out["obstacle"] = np.stack(
                [np.interp(tt, to.astype(np.float64), xo[:, k]) for k in range(3)], axis=1
            )
        return out, {"ee_topic": ee, "obstacle_topic": ob or ""}


def load_pose_recording(
    path: Path,
    *,
    ee_topic: str | None = None,
    obstacle_topic: str | None = None,
    format: str | None = None,
) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
    """Read a pose recording (module docstring) into arrays and metadata.

    ``ee_topic`` / ``obstacle_topic`` select the pose topics of a bag or MCAP file; ``format``
    names the reader of a topic-based recording (skipping the suffix rules).

    Returns:
        ``(arrays, meta)``: arrays ``t`` (n,), ``y`` (n, 3) and optionally ``obstacle``,
        ``q``, ``goal``, ``overlap``, ``safety_active``…; ``meta`` from a trajectory file.

    Raises:
        ReaderError: missing file, unknown format or bad content.
    """
    p = Path(path)
    if not p.exists():
        msg = f"--from-recording {p}: file not found"
        raise ReaderError(msg)
    suffix = p.suffix.lower()
    meta: dict[str, Any] = {}
    arrays: dict[str, NDArray[Any]]
    if format is not None:  # a reader named by the user: a topic-based recording
        bag = _bag_poses(p, ee_topic, obstacle_topic, format)
        if bag is None:
            msg = f"--from-recording {p}: the {format} reader found no pose topics"
            raise ReaderError(msg)
        arrays, meta = bag
    elif suffix in (".h5", ".hdf5") and is_trajectory_h5(p):
        tr = read_trajectory_h5(p)
        arrays = dict(tr.arrays())
        meta = {**tr.meta, "reason": tr.reason, "pair_names": list(tr.pair_names)}
    elif suffix == ".npz":
        try:
            with np.load(p) as z:
                arrays = {k: np.asarray(z[k]) for k in z.files}
        except (OSError, ValueError) as err:
            msg = f"{p}: cannot read NPZ: {err}"
            raise ReaderError(msg) from err
    elif suffix == ".csv":
        arrays = dict(_csv(p))
    else:
        bag = _bag_poses(p, ee_topic, obstacle_topic)
        if bag is None:
            msg = (
                f"--from-recording {p}: expected a replay-trial trajectory.h5, an .npz, a .csv "
                "of poses or a ROS bag / MCAP file with pose topics"
            )
            raise ReaderError(msg)
        arrays, meta = bag
    for k in ("t", "y"):
        if k not in arrays:
            msg = f"{p}: missing {k!r}"
            raise ReaderError(msg)
    t = np.asarray(arrays["t"], np.float64)
    y = np.asarray(arrays["y"], np.float64)
    if t.ndim != 1 or y.shape != (len(t), 3) or len(t) < 1:
        msg = f"{p}: expected t (n,) and y (n, 3), got {t.shape} and {y.shape}"
        raise ReaderError(msg)
    if len(t) > 1 and bool(np.any(np.diff(t) <= 0)):
        msg = f"{p}: t must be strictly increasing"
        raise ReaderError(msg)
    for k, width in (("obstacle", 3), ("q", 7)):
        if k in arrays and np.asarray(arrays[k]).shape not in ((len(t), width), (len(t), 0)):
            msg = f"{p}: {k} must have shape ({len(t)}, {width})"
            raise ReaderError(msg)
    return arrays, meta


def replay_kinematic(
    scenario: Scenario,
    arrays: dict[str, NDArray[Any]],
    *,
    asset_dir: Path | None = None,
    collision_tolerance: float = 0.0,
    meta: dict[str, Any] | None = None,
) -> Trajectory:
    """Place the arm and the obstacle at every recorded sample and recompute the overlaps.

    Args:
        scenario: the scene (background, obstacle shape, start/goal).
        arrays: from :func:`load_pose_recording`.
        asset_dir: asset cache root.
        collision_tolerance: penetration depth to count [m] (as the live loop's option).
        meta: metadata of the source, kept in the result.

    Returns:
        A trajectory with the recorded samples and the recomputed ``overlap`` (and ``q``).
    """
    spec = scenario.trial_spec()
    t = np.asarray(arrays["t"], np.float64)
    y = np.asarray(arrays["y"], np.float64)
    n = len(t)
    q_in = np.asarray(arrays.get("q", np.zeros((n, 0))), np.float64)
    has_q = q_in.shape == (n, 7) and bool(np.all(np.isfinite(q_in)))
    ob_in = arrays.get("obstacle")
    assets = AssetCache(asset_dir)
    with World() as world:
        cid = world.cid
        arm = Gen3(cid, write_gen3_urdf(assets.root), base_position=spec.scene.robot_base)
        scene = SceneBuilder(cid, assets).build(spec.scene)
        obstacles = list(zip(scene.obstacle_ids, spec.scene.obstacles, strict=True))
        pair_names = tuple(
            f"{ln}|{on}" for _, ln in EE_COLLISION_LINKS for on in scene.obstacle_names
        )
        flags = np.zeros((n, len(pair_names)), bool)
        qs = np.zeros((n, 7))
        obst = np.full((n, 3), np.nan)
        q_prev = None
        for k in range(n):
            for i, (body, ob) in enumerate(obstacles):
                # as the live loop: scripted obstacles are moved every sample, static ones stay
                # where the scene put them unless the recording moves them elsewhere
                rec_pos = ob_in[k] if i == 0 and ob_in is not None else None
                pos = np.asarray(ob.position_at(float(t[k])), np.float64)
                if rec_pos is not None and bool(np.all(np.isfinite(rec_pos))):
                    pos = np.asarray(rec_pos, np.float64)
                if ob.motion is not None or not np.array_equal(pos, ob.position_at(0.0)):
                    quat = pb.getQuaternionFromEuler([0, 0, math.radians(ob.yaw_deg)])
                    pb.resetBasePositionAndOrientation(
                        body, pos.tolist(), quat, physicsClientId=cid
                    )
                if i == 0:
                    obst[k] = pos
            if has_q:
                arm.set_joints(q_in[k])
            else:
                try:
                    if q_prev is None:
                        arm.solve_ik(y[k], TOOL_ROTATION)
                    else:
                        arm.solve_ik(y[k], TOOL_ROTATION, q_seed=q_prev)
                except SimError as err:
                    msg = f"recorded pose {k} (t = {t[k]:g} s): {err}"
                    raise SimError(msg) from None
            q_prev = arm.q.copy()
            qs[k] = arm.q
            flags[k] = pair_overlaps(
                cid, arm.body, EE_COLLISION_LINKS, scene.obstacle_ids, collision_tolerance
            )
    zeros3 = np.zeros((n, 3))

    def get(name: str, default: NDArray[Any]) -> NDArray[Any]:
        a = arrays.get(name)
        return np.asarray(a) if a is not None and np.shape(a)[:1] == (n,) else default

    goal = np.asarray(arrays.get("goal", spec.goal), np.float64).reshape(3)
    start = np.asarray(arrays.get("start", y[0]), np.float64).reshape(3)
    reason = str((meta or {}).get("reason", "goal"))
    return Trajectory(
        t=t,
        y=y,
        y_target=get("y_target", y.copy()),
        v_cmd=get("v_cmd", zeros3),
        phi=get("phi", zeros3),
        phi_decoded=get("phi_decoded", zeros3),
        safety_active=get("safety_active", np.zeros(n, bool)),
        overlap=flags,
        q=qs,
        obstacle=obst,
        start=start,
        goal=goal,
        reason=reason,
        pair_names=pair_names,
        meta={**{k: v for k, v in (meta or {}).items() if k not in ("reason", "pair_names")},
              "replayed": "kinematic"},
    )  # fmt: skip


def _scenario_from(meta: dict[str, Any], scenario: Scenario | None, path: Path) -> Scenario:
    if scenario is not None:
        return scenario
    doc = meta.get("scenario_json")
    if isinstance(doc, str):
        return Scenario.model_validate(json.loads(doc))
    sid = meta.get("scenario")
    if isinstance(sid, str):
        return get_scenario(sid)
    msg = f"--from-recording {path}: the file names no scenario; pass --scenario"
    raise ConfigError(msg)


def replay_recording(
    path: Path,
    out_dir: Path,
    *,
    scenario: Scenario | None = None,
    delta_g: float | None = None,
    asset_dir: Path | None = None,
    plot: bool = True,
    force: bool = False,
    ee_topic: str | None = None,
    obstacle_topic: str | None = None,
    format: str | None = None,
) -> ReplayDocument:
    """Replay a pose recording kinematically; write ``metrics.json``, ``trajectory.h5``, a plot.

    Args:
        path: the recording (module docstring).
        out_dir: output directory (a finished one needs ``force``).
        scenario: the scene; default: the one named in the recording's metadata.
        delta_g: goal tolerance [m] (default: the recording's loop settings, else 0.03).
        asset_dir: asset cache root.
        plot: write the 3D plot.
        force: overwrite a finished ``out_dir``.
        ee_topic: EE pose topic of a bag / MCAP (``TOPIC`` or ``TOPIC@CHILD_FRAME`` for TF).
        obstacle_topic: obstacle pose topic of a bag / MCAP (same syntax).
        format: a reader name (:data:`nrtool.io.READERS`) to open ``path`` with, skipping the
            suffix rules (a bag or MCAP file under another name).

    Returns:
        The content of ``metrics.json`` (``source_metrics`` too when the source has overlaps).
    """
    arrays, meta = load_pose_recording(
        path, ee_topic=ee_topic, obstacle_topic=obstacle_topic, format=format
    )
    sc = _scenario_from(meta, scenario, path)
    check_output_dir(out_dir, force)
    dg = float(delta_g if delta_g is not None else meta.get("delta_g", 0.03))
    traj = replay_kinematic(sc, arrays, asset_dir=asset_dir, meta=meta)
    metrics = trial_metrics(traj, delta_g=dg)
    if is_trajectory_h5(path):
        # a live trial's perception means come from its /perception table: same numbers
        perception = read_perception_h5(path)
        if perception:
            metrics.update(perception_means(perception))
    extra: dict[str, Any] = {}
    src_overlap = arrays.get("overlap")
    if src_overlap is not None and np.shape(src_overlap) == traj.overlap.shape:
        extra["overlap_agreement"] = float(np.mean(np.asarray(src_overlap) == traj.overlap))
    doc = ReplayDocument(
        source=str(path),
        scenario=sc.model_dump(mode="json"),
        mode="from-recording",
        joint_states="recorded" if np.shape(arrays.get("q", ()))[1:] == (7,) else "ik",
        metrics=metrics,
        trajectory_sha256=traj.digest(),
        **extra,
    )
    write_trajectory_h5(out_dir / "trajectory.h5", traj)
    if plot:
        plot_trajectory(out_dir / "trajectory.png", traj)
    doc.write(out_dir / METRICS)
    return doc
