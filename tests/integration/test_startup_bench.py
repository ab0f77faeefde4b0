"""``nrtool bench startup`` (:mod:`nrtool.cli.startup_bench`): measured rows, real subprocesses."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

from nrtool.cli import startup_bench
from nrtool.errors import NrtoolError

KEYS = {"command", "wall_s", "baseline", "baseline_wall_s", "ratio", "goal_s", "meets_goal"}


def test_measure_times_real_processes() -> None:
    # A child that sleeps 0.2 s cannot be timed faster than that: the times are measured.
    sleep = [sys.executable, "-c", "import time; time.sleep(0.2)"]
    bare = [sys.executable, "-c", "pass"]
    warm, ours, base = startup_bench._measure(sleep, bare, 2)
    assert len(ours) == len(base) == 2
    assert warm >= 0.2
    assert min(ours) >= 0.2
    assert 0 < max(base) < min(ours)


def test_a_failing_command_is_an_error() -> None:
    with pytest.raises(NrtoolError, match="exited with 3: boom"):
        startup_bench._time_once(
            [sys.executable, "-c", "import sys; sys.stderr.write('boom\\n'); sys.exit(3)"]
        )


@pytest.mark.slow
def test_quick_run_rows() -> None:
    rows = startup_bench.run(quick=True)
    assert [r["command"].split()[:2] for r in rows] == [
        ["nrtool", "--help"],
        ["nrtool", "inspect"],
        ["nrtool", "emulate"],
    ]
    for r in rows:
        assert set(r) >= KEYS
        assert r["runs"] == 3
        assert r["wall_s"] > 0
        assert r["baseline_wall_s"] > 0
        assert r["min_s"] <= r["wall_s"]
        assert math.isclose(r["ratio"], r["baseline_wall_s"] / r["wall_s"], rel_tol=0.02)
        assert r["meets_goal"] == (r["wall_s"] <= r["goal_s"])
        assert r["goal_s"] == startup_bench.GOALS_S[r["command"].split()[1].lstrip("-")]
        # every nrtool command does more than start an interpreter
        assert r["wall_s"] > r["interpreter_wall_s"]
    help_row, inspect_row, emulate_row = rows
    assert help_row["baseline"] == emulate_row["baseline"] == "python -c pass"
    assert "h5py" in inspect_row["baseline"]
    assert "recording.h5" in inspect_row["input"] or "looming_box_m1.h5" in inspect_row["input"]
    assert "looming_box.mp4" in emulate_row["input"]
    assert help_row["input"] is None
    assert emulate_row["wall_s"] > help_row["wall_s"]  # emulation imports numba, cv2, h5py…


def test_clip_is_generated_without_the_datasets(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import cv2

    monkeypatch.setattr(startup_bench, "_CLIP", tmp_path / "absent.mp4")
    clip = startup_bench._clip(tmp_path)
    assert clip.parent == tmp_path
    cap = cv2.VideoCapture(str(clip))
    try:
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    finally:
        cap.release()
    assert (n, size) == (60, (320, 240))


def test_a_small_ratio_keeps_its_significant_digits() -> None:
    # CI once measured 0.0359 s against 2.0634 s: a ratio rounded to three decimals (0.017) was
    # 2.3 % off the times it came from; the row keeps four significant digits.
    row = startup_bench._row(
        "emulate",
        "nrtool emulate x",
        None,
        "python -c pass",
        2.1,
        [2.0634] * 3,
        [0.0359] * 3,
        [0.03] * 3,
        None,
    )
    assert math.isclose(row["ratio"], 0.0359 / 2.0634, rel_tol=1e-3)
