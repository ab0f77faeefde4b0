import json
import subprocess
import sys

import numpy as np
import pytest

from nrtool.cli import main


def _run(capsys, args):
    code = 0
    try:
        main(args)
    except SystemExit as e:
        code = int(e.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_scenarios_json(capsys):
    code, out, _ = _run(capsys, ["scenarios", "--json"])
    assert code == 0
    doc = json.loads(out)
    assert len(doc["scenarios"]) == 32
    assert doc["task_variables"]["n_grid"] == 416
    code, out, _ = _run(capsys, ["scenarios", "--json", "--grid"])
    assert len(json.loads(out)["scenarios"]) == 32 + 416


def test_scenarios_table(capsys):
    code, out, _ = _run(capsys, ["scenarios"])
    assert code == 0
    assert "testing" in out
    assert "416" in out


@pytest.mark.sim
def test_replay_trial_writes_artefacts(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("NRTOOL_CACHE_DIR", str(tmp_path / "cache"))
    out_dir = tmp_path / "trial"
    code, out, err = _run(
        capsys, ["replay-trial", "--scenario", "15", "--seed", "2", "-o", str(out_dir), "--json"]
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
    from nrtool.experiments.trial import read_trajectory_h5

    traj = read_trajectory_h5(out_dir / "trajectory.h5")
    assert traj.digest() == doc["trajectory_sha256"]
    np.testing.assert_allclose(traj.y[0], [0.0, 0.0, 0.4], atol=1e-6)
    assert not list(out_dir.glob(".*tmp"))


def test_replay_trial_errors(capsys, tmp_path):
    code, _, err = _run(capsys, ["replay-trial", "--scenario", "99", "-o", str(tmp_path)])
    assert code == 1
    assert "unknown scenario" in err
    code, _, err = _run(
        capsys, ["replay-trial", "--scenario", "12", "-o", str(tmp_path), "--feedback", "snn"]
    )
    assert code == 1
    assert "feedback mode 'snn'" in err
    code, _, err = _run(
        capsys, ["replay-trial", "--scenario", "12", "-o", str(tmp_path), "--set", "motion.x=1"]
    )
    assert code == 1
    assert "--set motion.x: unknown key" in err
    code, _, _ = _run(capsys, ["replay-trial", "-o", str(tmp_path)])
    assert code == 2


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
