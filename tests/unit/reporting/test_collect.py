"""collect_runs: tidy rows from manifests + metrics, discovery, errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from nrtool.errors import ReaderError
from nrtool.io._chunks import ReaderWarning
from nrtool.reporting.collect import collect_runs, find_run_dirs, swept_keys


def test_one_row_per_finished_run(trial_runs: Path) -> None:
    df = collect_runs([trial_runs])
    assert len(df) == 10
    assert list(df.columns[:7]) == [
        "recipe", "recipe_hash", "run_id", "label", "kind", "status", "run_dir",
    ]  # fmt: skip
    assert set(df["status"]) == {"finished"}
    assert set(df["kind"]) == {"trials"}
    s12 = df[(df["scenario"] == "12") & (df["feedback"] == "snn")].sort_values("seed")
    assert list(s12["T"]) == [10.0, 12.0, 14.0, 16.0]
    assert list(s12["seed"]) == [0, 1, 2, 3]
    assert list(s12["time.snn.mean_s"]) == pytest.approx([0.002, 0.003, 0.004, 0.005])
    assert set(df["task"]) == {1}
    assert "T" in df.attrs["metric_columns"]
    assert swept_keys(df) == ["scenario", "feedback"]
    assert len(collect_runs([trial_runs], finished_only=False)) == 11


def test_discovery_dedupes_and_accepts_run_dirs(trial_runs: Path) -> None:
    one = sorted(p for p in trial_runs.iterdir() if p.is_dir())[0]
    dirs = find_run_dirs([trial_runs, one, trial_runs.parent])
    assert len(dirs) == 11
    assert len(collect_runs([one])) == 1


def test_replay_trial_output_without_manifest(tmp_path: Path) -> None:
    d = tmp_path / "trial"
    d.mkdir()
    (d / "metrics.json").write_text(json.dumps({
        "scenario": {"id": "3", "task": 1}, "feedback": "snn", "seed": 5,
        "metrics": {"S": 1, "T": 9.0, "l_Y": 0.7}, "wall_s": 2.0,
    }))  # fmt: skip
    df = collect_runs([d])
    row = df.iloc[0]
    assert (row["kind"], row["scenario"], row["feedback"], row["seed"]) == ("trials", "3", "snn", 5)


def test_errors(tmp_path: Path) -> None:
    with pytest.raises(ReaderError, match="no such run directory"):
        collect_runs([tmp_path / "nope"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReaderError, match="no finished runs"):
        collect_runs([tmp_path / "empty"])
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "metrics.json").write_text("{")
    # the damaged run is skipped with a warning; nothing valid left → the error names the file
    with (
        pytest.warns(ReaderWarning, match="metrics.json: cannot read JSON"),
        pytest.raises(ReaderError, match=r"1 damaged.*metrics.json: cannot read JSON"),
    ):
        collect_runs([bad])
