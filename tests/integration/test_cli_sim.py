import json
import subprocess
import sys

import numpy as np
import pytest


def test_scenarios_json(cli):
    code, out, _ = cli(["scenarios", "--json"])
    assert code == 0
    doc = json.loads(out)
    assert len(doc["scenarios"]) == 36  # 0-31 and R1-R4
    assert doc["task_variables"]["n_grid"] == 416
    code, out, _ = cli(["scenarios", "--json", "--grid"])
    assert len(json.loads(out)["scenarios"]) == 36 + 416


def test_scenarios_table(cli):
    code, out, _ = cli(["scenarios"])
    assert code == 0
    assert "testing" in out
    assert "416" in out


@pytest.mark.sim
@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_replay_trial_writes_artefacts(tmp_path, monkeypatch, cli):
    monkeypatch.setenv("NRTOOL_CACHE_DIR", str(tmp_path / "cache"))
    out_dir = tmp_path / "trial"
    code, out, err = cli(
        ["replay-trial", "--scenario", "15", "--seed", "2", "-o", str(out_dir), "--json"]
    )
    assert code == 0, err
    metrics = json.loads(out)
    assert metrics["N_collisions"] >= 1
    assert metrics["S"] == 0
    doc = json.loads((out_dir / "metrics.json").read_text())
    assert doc["scenario"]["id"] == "15"
    assert doc["seed"] == 2
    assert set(doc["compute_times"]) >= {"render", "emulate", "snn", "decode", "control", "physics"}
    assert (out_dir / "trajectory.png").stat().st_size > 1000
    from nrtool.io.trajectory_h5 import read_trajectory_h5

    traj = read_trajectory_h5(out_dir / "trajectory.h5")
    assert traj.digest() == doc["trajectory_sha256"]
    np.testing.assert_allclose(traj.y[0], [0.0, 0.0, 0.4], atol=1e-6)
    assert not list(out_dir.glob(".*tmp"))


def test_replay_trial_errors(tmp_path, cli):
    # usage errors (exit 2, one line): a bad option value, a missing or conflicting option
    code, _, err = cli(["replay-trial", "--scenario", "99", "-o", str(tmp_path)])
    assert code == 2
    assert err.startswith("error: --scenario '99': unknown scenario")
    code, _, err = cli(
        ["replay-trial", "--scenario", "12", "-o", str(tmp_path), "--feedback", "snnx"]
    )
    assert code == 2
    assert err.startswith("error: --feedback snnx: unknown feedback mode; expected one of ")
    assert "did you mean snn" in err
    code, _, err = cli(["replay-trial", "--scenario", "12", "-o", str(tmp_path), "--method", "m7"])
    assert code == 2
    assert err.startswith("error: --method m7: unknown emulation method")
    code, _, err = cli(["replay-trial", "-o", str(tmp_path / "x"), "--feedback", "snn"])
    assert code == 2
    assert "--scenario is required" in err
    code, _, err = cli(
        ["replay-trial", "--scenario", "12", "-o", str(tmp_path / "x"), "--ee-topic", "/ee"]
    )
    assert code == 2
    assert "need --from-recording" in err
    assert not (tmp_path / "x").exists()
    # config errors stay exit 1
    code, _, err = cli(
        ["replay-trial", "--scenario", "12", "-o", str(tmp_path), "--set", "emulate.thetaa=3"],
    )
    assert code == 1
    assert "emulate" in err
    assert "unknown key" in err
    code, _, err = cli(
        ["replay-trial", "--scenario", "12", "-o", str(tmp_path), "--params", "nope"]
    )
    assert code == 1
    assert "--params 'nope'" in err
    code, _, err = cli(
        ["replay-trial", "--scenario", "12", "-o", str(tmp_path), "--set", "motion.x=1"]
    )
    assert code == 1
    assert "--set motion.x: unknown key" in err
    code, _, _ = cli(["replay-trial"])
    assert code == 2


@pytest.mark.sim
@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_replay_trial_snn_recording_and_from_recording(tmp_path, monkeypatch, cli):
    monkeypatch.setenv("NRTOOL_CACHE_DIR", str(tmp_path / "cache"))
    out_dir = tmp_path / "snn"
    args = [
        "replay-trial", "--scenario", "13", "--feedback", "snn", "--method", "M1", "--seed", "3",
        "-o", str(out_dir), "--set", "motion.timeout_s=1.0", "--set", "emulate.theta=30",
        "--set", "snn.erosion=0",
    ]  # fmt: skip
    code, out, err = cli(args)
    assert code == 0, err
    assert "feedback snn" in out
    doc = json.loads((out_dir / "metrics.json").read_text())
    assert doc["feedback_config"]["method"] == "m1"
    assert doc["feedback_config"]["emulate"] == {"theta": 30}
    assert doc["compute_times"]["snn"]["calls"] == doc["presentations"]
    assert doc["presentations"] == doc["perception_calls"] - 1  # the first has one frame
    # a finished directory is not overwritten without --force
    code, _, err = cli(args)
    assert code == 1
    assert "--force" in err
    code, _, err = cli([*args, "--force", "--compression", "gzip"])
    assert code == 0, err
    import h5py

    with h5py.File(out_dir / "recording.h5") as f:  # gzip: readable without hdf5plugin
        assert f["events/t"].compression == "gzip"
        assert f["frames/data"].compression == "gzip"
    # the recording is read back by inspect and snn
    code, out, err = cli(["inspect", str(out_dir / "recording.h5")])
    assert code == 0, err
    assert "frames" in out
    code, _, err = cli(
        ["snn", str(out_dir / "recording.h5"), "--frames", "-o", str(tmp_path / "s.h5")]
    )
    assert code == 0, err
    code, out, err = cli(["replay-trial", "--from-recording", str(out_dir / "trajectory.h5"),
         "-o", str(tmp_path / "rep"), "--json"],
    )  # fmt: skip
    assert code == 0, err
    assert json.loads(out) == doc["metrics"]


def test_bench_trial_is_registered(cli):
    code, out, _ = cli(["bench", "--help"])
    assert code == 0
    assert "trial" in out


def test_import_cli_does_not_import_pybullet():
    code = (
        "import sys, nrtool.cli, nrtool.plan, nrtool.metrics, nrtool.experiments; "
        "bad = [m for m in ('pybullet', 'matplotlib', 'h5py', 'torch', 'cv2') "
        "if m in sys.modules]; print(','.join(bad))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert out == ""


@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_replay_trial_progress_bar_on_a_terminal_only(tmp_path):
    # FORCE_COLOR/TTY_INTERACTIVE make rich treat the captured stderr as a terminal
    import os
    from pathlib import Path

    repo = Path(__file__).resolve().parents[2]
    src = str(repo / "datasets" / "synthetic" / "trial_s1_snn" / "trajectory.h5")
    env = dict(os.environ, FORCE_COLOR="1", TTY_INTERACTIVE="1")
    runs = {}
    for name, extra, e in (("tty", [], env), ("quiet", ["-q"], env), ("pipe", [], None)):
        runs[name] = subprocess.run(
            [sys.executable, "-m", "nrtool", "replay-trial", "--from-recording", src,
             "-o", str(tmp_path / name), "--no-plot", *extra],
            capture_output=True, text=True, timeout=120, env=e, check=False,
        )  # fmt: skip
        assert runs[name].returncode == 0, runs[name].stderr
    assert "replay trajectory.h5" in runs["tty"].stderr  # the bar's description
    assert "\x1b[?25l" in runs["tty"].stderr  # rich's live display (cursor hidden)
    assert runs["quiet"].stderr == ""
    assert runs["pipe"].stderr == ""
