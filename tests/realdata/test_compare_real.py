"""Real-vs-emulated comparison on the DAVIS recordings in ../shared/realdata (read in place)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from nrtool.cli import main
from nrtool.experiments.compare import compare_methods

pytestmark = pytest.mark.realdata


def test_slider_depth_frames_0_to_4_against_real_events(realdata: Any) -> None:
    """APS frames 0–4 of slider_depth (ECD folder: frames and events in one recording).

    Measured (numpy 2.4, OpenCV 5.1, seed 0): net-polarity correlation dvs 0.695, M1 (θ = 3)
    0.459, M3 0.547, M4 0.540, M5 0.528, M2 0.487; the per-interval values of dvs and M1
    match those of tests/realdata/test_emulate_real.py (0.68–0.71 and 0.45–0.47).
    """
    src = realdata.path("ecd_txt/slider_depth")
    res = compare_methods(src, stop_s=0.16, set_items=["m1.theta=3"])
    s = res.summary
    assert s["intervals"]["n"] == 4
    assert s["reference"]["source"] == "input"
    assert s["reference"]["format"] == "ecd"
    m = s["methods"]
    assert m["dvs"]["agreement"]["corr"] >= 0.5
    assert m["m1"]["agreement"]["corr"] >= 0.4
    for name in ("m2", "m3", "m4", "m5"):
        assert m[name]["agreement"]["corr"] > 0.3, name
        assert m[name]["agreement"]["polarity_agreement"] > 0.8, name


def test_slider_depth_events_file_as_separate_reference(realdata: Any) -> None:
    folder = realdata.path("ecd_txt/slider_depth")
    events = realdata.path("ecd_txt/slider_depth/events_chunk.txt")
    a = compare_methods(folder, stop_s=0.16, methods=["dvs"])
    b = compare_methods(folder, reference_path=events, stop_s=0.16, methods=["dvs"])
    assert b.summary["reference"]["source"] == "--reference"
    assert a.summary["methods"]["dvs"]["agreement"] == b.summary["methods"]["dvs"]["agreement"]


def test_slider_depth_calibrated_rate(realdata: Any) -> None:
    res = compare_methods(
        realdata.path("ecd_txt/slider_depth"), stop_s=0.16, methods=["m4", "dvs"], calibrate="rate"
    )
    for name in ("m4", "dvs"):
        m = res.summary["methods"][name]
        assert m["calibration"]["converged"], m["calibration"]
        assert m["agreement"]["count_ratio"] == pytest.approx(1.0, abs=0.02)
        assert m["agreement"]["corr"] > 0.5


def test_davis_aedat4_end_to_end(
    realdata: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = realdata.path("aedat4/davis.aedat4")
    out = tmp_path / "davis"
    with pytest.raises(SystemExit) as exc:
        main(["compare-methods", str(src), "-o", str(out), "--calibrate", "rate", "--json"])
    stdout, err = capsys.readouterr()
    assert exc.value.code in (0, None), err
    s = json.loads(stdout)
    assert s["intervals"]["n"] == 2  # three APS frames
    assert s["reference"]["format"] == "aedat4"
    assert s["reference"]["totals"]["n_events"] > 0
    assert (out / "examples.png").exists()
    for name, m in s["methods"].items():
        assert m["totals"]["n_events"] > 0, name
        assert m["agreement"]["corr"] is not None, name
