import json

import numpy as np
import pytest

from nrtool.core.documents import ReplayDocument, StageTime, TrialDocument, read_document
from nrtool.errors import ReaderError, WriterError
from nrtool.experiments.replay import load_pose_recording, replay_recording
from nrtool.experiments.scenarios import get_scenario
from nrtool.experiments.trial import replay_trial
from nrtool.experiments.trial_stats import PERCEPTION_FIELDS, PERCEPTION_STAGES
from nrtool.io import open_recording
from nrtool.io.trajectory_h5 import read_perception_h5, read_trajectory_h5

pytestmark = pytest.mark.sim

SHORT = ("motion.timeout_s=0.5",)


@pytest.fixture(scope="module")
def assets(tmp_path_factory):
    return tmp_path_factory.mktemp("assets")


@pytest.mark.parametrize("feedback", ["snn", "raw-events", "random-events"])
@pytest.mark.parametrize("sid", ["1", "17", "3", "2"])  # Tasks 1, 2, 3, 4
@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_every_feedback_mode_runs_on_every_task(tmp_path, assets, feedback, sid):
    doc = replay_trial(
        get_scenario(sid), tmp_path / "t", feedback=feedback, seed=1, overrides=SHORT,
        asset_dir=assets, plot=False, record=False,
    )  # fmt: skip
    assert doc.metrics["reason"] == "timeout"
    ct = {k: v for k, v in doc.compute_times.items() if isinstance(v, StageTime)}
    assert ct["render"].calls > 0
    assert ct["emulate"].calls == doc.perception_calls == 4  # 0, 0.15, 0.30, 0.45 s
    assert ct["perception"].mean_s > 0
    assert read_document(tmp_path / "t") == doc  # metrics.json reads back as what was built
    perc = read_perception_h5(tmp_path / "t" / "trajectory.h5")
    assert set(perc) == set(PERCEPTION_FIELDS)
    assert len(perc["t_s"]) == 4
    if feedback == "snn":
        assert ct["snn"].total_s > 0
    else:
        assert np.nansum(perc["n_spikes"]) == 0


@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_snn_trial_is_bit_identical_for_the_same_seed(tmp_path, assets):
    kw = {
        "feedback": "snn",
        "overrides": ("motion.timeout_s=1.2", "snn.erosion=0"),
        "asset_dir": assets,
        "plot": False,
    }
    a = replay_trial(get_scenario("1"), tmp_path / "a", seed=7, **kw)
    b = replay_trial(get_scenario("1"), tmp_path / "b", seed=7, **kw)
    c = replay_trial(get_scenario("1"), tmp_path / "c", seed=8, **kw)
    assert a.trajectory_sha256 == b.trajectory_sha256
    assert a.metrics == b.metrics
    pa = read_perception_h5(tmp_path / "a" / "trajectory.h5")
    pb = read_perception_h5(tmp_path / "b" / "trajectory.h5")
    timed = {f"{k}_s" for k in PERCEPTION_STAGES}  # wall-clock times: never identical
    for k in PERCEPTION_FIELDS:
        if k not in timed:
            np.testing.assert_array_equal(pa[k], pb[k])
    assert all(np.nanmin(pa[k]) >= 0 for k in timed)
    assert np.nansum(pa["n_spikes"]) > 0
    pc = read_perception_h5(tmp_path / "c" / "trajectory.h5")
    assert not np.array_equal(pa["n_spikes"], pc["n_spikes"])  # Poisson and noise follow it
    assert a.trajectory_sha256 != c.trajectory_sha256


@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_outputs_read_back_and_from_recording_matches(tmp_path, assets):
    out = tmp_path / "trial"
    doc = replay_trial(
        get_scenario("12"), out, feedback="snn", seed=3, method="M1",
        overrides=("motion.timeout_s=3.0",), asset_dir=assets, video=True,
    )  # fmt: skip
    for name in ("metrics.json", "trajectory.h5", "recording.h5", "trajectory.png",
                 "camera_events.mp4"):  # fmt: skip
        assert (out / name).stat().st_size > 0, name
    assert not list(out.glob(".*tmp"))
    assert not list(out.glob(".*partial*"))
    with open_recording(out / "recording.h5") as rec:
        assert rec.metadata["method"] == "m1"
        assert rec.metadata["scenario"] == "12"
        frames = list(rec.frames())
        n_frames = sum(len(f) for f in frames)
        assert n_frames == 91  # --video renders every 30 Hz tick of the 3 s trial
        ev = rec.read_events()
        assert len(ev) > 0
        assert ev.sensor.shape == (240, 320)  # paper-sim (the default) renders at 320×240
        assert rec.metadata["params_set"] == "paper-sim"
        pres = (
            json.loads(rec.metadata["presentations_t_us"])
            if isinstance(rec.metadata["presentations_t_us"], str)
            else rec.metadata["presentations_t_us"]
        )
        assert set(np.unique(ev.t).tolist()) <= set(pres)
    # the video does not change the trajectory (pixel noise is drawn per camera tick)
    plain = replay_trial(
        get_scenario("12"), tmp_path / "plain", feedback="snn", seed=3, method="M1",
        overrides=("motion.timeout_s=3.0",), asset_dir=assets, plot=False, record=False,
    )  # fmt: skip
    assert plain.trajectory_sha256 == doc.trajectory_sha256
    # kinematic replay of the recorded joint states gives the live metrics exactly
    rep = replay_recording(out / "trajectory.h5", tmp_path / "rep", asset_dir=assets, plot=False)
    # bit for bit, the perception means included (read from the /perception table)
    assert {"input_pixels_mean", "obstacle_points_mean"} <= set(rep.metrics)
    assert rep.metrics == doc.metrics
    assert rep.overlap_agreement == 1.0
    assert isinstance(read_document(tmp_path / "rep"), ReplayDocument)
    live = read_trajectory_h5(out / "trajectory.h5")
    assert live.meta["scenario"] == "12"


@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_refuses_to_overwrite_a_finished_trial(tmp_path, assets):
    out = tmp_path / "t"
    kw = {"overrides": ("motion.timeout_s=0.3",), "asset_dir": assets, "plot": False}
    replay_trial(get_scenario("15"), out, **kw)
    with pytest.raises(WriterError, match="finished trial"):
        replay_trial(get_scenario("15"), out, **kw)
    (out / "stale").write_text("x")
    doc = replay_trial(get_scenario("15"), out, force=True, seed=1, **kw)
    assert json.loads((out / "metrics.json").read_text())["seed"] == doc.seed == 1
    assert isinstance(read_document(out), TrialDocument)
    # an interrupted run (no metrics.json) is simply redone
    (out / "metrics.json").unlink()
    replay_trial(get_scenario("15"), out, **kw)


@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_baseline_comparison_and_plot(tmp_path, assets):
    out = tmp_path / "t"
    doc = replay_trial(
        get_scenario("12"), out, feedback="raw-events", overrides=("motion.timeout_s=1.0",),
        asset_dir=assets, run_baseline=True, record=False,
    )  # fmt: skip
    assert (out / "baseline" / "metrics.json").exists()
    assert doc.vs_baseline is not None
    assert set(doc.vs_baseline) == {"T_ratio", "l_Y_ratio"}
    doc2 = replay_trial(
        get_scenario("12"), tmp_path / "u", overrides=("motion.timeout_s=1.0",),
        asset_dir=assets, baseline=out / "baseline", record=False,
    )  # fmt: skip
    assert doc2.vs_baseline is not None
    assert doc2.vs_baseline["T_ratio"] == pytest.approx(1.0)
    with pytest.raises(ReaderError, match="--baseline"):
        replay_trial(
            get_scenario("12"), tmp_path / "v", asset_dir=assets,
            baseline=tmp_path / "missing", overrides=("motion.timeout_s=0.2",),
        )  # fmt: skip


def test_from_csv_and_npz_poses(tmp_path, assets):
    # a straight pass through the Task 1 obstacle, solved by IK: it must collide
    t = np.arange(0, 3.0, 0.05)
    x = np.linspace(0.0, 0.65, len(t))
    y = np.stack([x, np.zeros_like(x), np.full_like(x, 0.40)], axis=1)
    csv = tmp_path / "poses.csv"
    rows = "\n".join(f"{a:.3f},{b:.6f},{c:.6f},{d:.6f}" for a, (b, c, d) in zip(t, y, strict=True))
    csv.write_text("t,x,y,z\n" + rows + "\n")
    sc = get_scenario("15")
    a = replay_recording(csv, tmp_path / "a", scenario=sc, asset_dir=assets, plot=False)
    assert a.joint_states == "ik"
    assert a.metrics["N_collisions"] >= 1
    assert a.metrics["l_Y"] == pytest.approx(0.65, abs=1e-3)
    npz = tmp_path / "poses.npz"
    far = y + np.array([0.0, 0.18, 0.0])  # 18 cm to the left: clear of the obstacle
    np.savez(npz, t=t, y=far, goal=far[-1])
    b = replay_recording(npz, tmp_path / "b", scenario=sc, asset_dir=assets, plot=False)
    assert b.metrics["N_collisions"] == 0
    assert b.metrics["S"] == 1
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(ReaderError, match="header must name"):
        load_pose_recording(bad)
    txt = tmp_path / "poses.txt"
    txt.write_text("")
    with pytest.raises(ReaderError, match="expected a replay-trial"):
        load_pose_recording(txt)
