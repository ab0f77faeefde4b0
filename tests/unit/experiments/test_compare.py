"""Comparison harness on a synthetic moving bar: self-agreement, dvs reference, calibration."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from nrtool.core import EventArray
from nrtool.emulate import emulate_events
from nrtool.errors import ConfigError, ReaderError, UnknownPluginError, WriterError
from nrtool.experiments import calibration as cal
from nrtool.experiments import compare as cmp
from nrtool.experiments import compare_core as core
from nrtool.synthetic import looming_box, moving_bar


@pytest.fixture(scope="module")
def bar():  # type: ignore[no-untyped-def]
    return moving_bar(64, 48, 7, bar_width=8, speed_px=3)


def _events(fs, method: str, **params: object) -> EventArray:  # type: ignore[no-untyped-def]
    return EventArray.concat(list(emulate_events(fs, method, params, np.random.default_rng(5))))


def test_m1_against_its_own_events_agrees_perfectly(bar) -> None:  # type: ignore[no-untyped-def]
    ref = _events(bar, "m1")
    res = core.compare_frames(bar, ref, methods=["m1"])
    m = res.summary["methods"]["m1"]
    a = m["agreement"]
    assert a["corr"] == pytest.approx(1.0)
    assert (a["iou"], a["precision"], a["recall"], a["polarity_agreement"]) == (1, 1, 1, 1)
    assert a["count_ratio"] == 1.0
    assert m["totals"]["n_events"] == len(ref)
    assert res.summary["intervals"]["n"] == len(bar) - 1
    np.testing.assert_array_equal(res.runs["m1"].net, res.reference.net)  # type: ignore[union-attr]


def test_dvs_reference_correlates_with_every_method(bar) -> None:  # type: ignore[no-untyped-def]
    ref = _events(bar, "dvs")
    res = core.compare_frames(bar, ref, methods=[*core.DEFAULT_METHODS, "m0"])
    for name, m in res.summary["methods"].items():
        assert m["agreement"]["corr"] > 0.3, name
        assert m["agreement"]["polarity_agreement"] > 0.8, name
    pw = res.summary["pairwise"]
    assert pw["names"][-1] == "real"
    k = len(pw["names"])
    assert all(pw["iou"][i][i] == 1.0 for i in range(k))
    # Per-interval rows: the reference and every method, once per interval.
    assert len(res.rows) == (len(res.runs) + 1) * (len(bar) - 1)


def test_size_and_pool(bar) -> None:  # type: ignore[no-untyped-def]
    from nrtool.core import SensorGeometry

    ref = _events(bar, "m1")
    res = core.compare_frames(bar, ref, methods=["m1", "m4"], size=SensorGeometry(32, 24), pool=2)
    iv = res.summary["intervals"]
    assert (iv["output_size"], iv["pooled_size"]) == ("32x24", "16x12")
    assert res.runs["m1"].net.shape[1:] == (24, 32)
    assert res.summary["methods"]["m1"]["agreement"]["iou"] == 1.0


@pytest.fixture(scope="module")
def noisy():  # type: ignore[no-untyped-def]
    # Sensor noise makes the event count a graded function of θ (a clean bar is a step).
    return looming_box(64, 48, 6, 30.0, seed=2, noise_std=3.0)


@pytest.mark.parametrize(("method", "tol"), [("m4", 0.02), ("m1", 0.1), ("dvs", 0.02)])
def test_calibration_reaches_the_target_count(noisy, method: str, tol: float) -> None:  # type: ignore[no-untyped-def]
    target_rate = 30_000.0
    res = core.compare_frames(
        noisy, None, methods=[method], calibrate="rate", target_rate=target_rate
    )
    m = res.summary["methods"][method]
    cal = m["calibration"]
    target = target_rate * res.summary["intervals"]["duration_s"]
    assert cal["target"] == pytest.approx(target)
    assert abs(m["totals"]["n_events"] - target) <= tol * target
    assert m["theta"] == pytest.approx(cal["theta"])
    assert cal["achieved"] == m["totals"]["n_events"]
    assert m["agreement"] is None


def test_calibrate_theta_on_a_known_curve() -> None:
    # count(θ) = 1e5 · e^(−10 θ): the exact answer for 5000 is ln(20) / 10.
    res = cal.calibrate_theta(lambda th: round(1e5 * math.exp(-10 * th)), "m4", 5000)
    assert res.converged
    assert res.theta == pytest.approx(math.log(20) / 10, rel=0.01)
    # Integer search: count = 255 − θ, target 100 → θ = 155.
    res = cal.calibrate_theta(lambda th: int(255 - th), "m1", 100)
    assert (res.theta, res.achieved, res.converged) == (155.0, 100, True)
    # Unreachable target: stops at the bound, flagged.
    res = cal.calibrate_theta(lambda th: 10, "m3", 1000)
    assert not res.converged
    assert res.evaluations == 2
    with pytest.raises(ConfigError, match="target"):
        cal.calibrate_theta(lambda th: 1, "m1", 0)


def test_calibrate_active_matches_reference_pixels(noisy) -> None:  # type: ignore[no-untyped-def]
    ref = _events(noisy, "dvs")
    res = core.compare_frames(noisy, ref, methods=["m3"], calibrate="active")
    cal = res.summary["methods"]["m3"]["calibration"]
    assert cal["stat"] == "active_pixels"
    assert cal["target"] == res.reference.total_active  # type: ignore[union-attr]
    assert abs(cal["achieved"] - cal["target"]) <= 0.1 * cal["target"]


def test_same_seed_same_summary_different_seed_differs(bar) -> None:  # type: ignore[no-untyped-def]
    ref = _events(bar, "m2")
    a = core.compare_frames(bar, ref, methods=["dvs", "m1"], seed=4)
    b = core.compare_frames(bar, ref, methods=["dvs", "m1"], seed=4)
    c = core.compare_frames(bar, ref, methods=["dvs", "m1"], seed=5)
    assert json.dumps(a.summary, sort_keys=True, default=str) == json.dumps(
        b.summary, sort_keys=True, default=str
    )
    np.testing.assert_array_equal(a.runs["dvs"].net, b.runs["dvs"].net)
    assert not np.array_equal(a.runs["dvs"].count, c.runs["dvs"].count)


def test_option_errors(bar) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(UnknownPluginError, match="m9"):
        core.compare_frames(bar, None, methods=["m9"])
    with pytest.raises(ConfigError, match="target-rate"):
        core.compare_frames(bar, None, methods=["m1"], calibrate="rate")
    with pytest.raises(ConfigError, match="--calibrate"):
        core.compare_frames(bar, None, methods=["m1"], calibrate="fast")
    with pytest.raises(ConfigError, match="twice"):
        core.compare_frames(bar, None, methods=["m1", "M1"])
    with pytest.raises(ReaderError, match="two frames"):
        core.compare_frames(bar[:1], None, methods=["m1"])
    with pytest.raises(ConfigError, match=r"METHOD\.KEY"):
        core.parse_method_overrides(["theta=3"], ["m1"])
    with pytest.raises(ConfigError, match="m4"):
        core.parse_method_overrides(["m4.theta=3"], ["m1"])
    assert core.parse_method_overrides(["M1.theta=3"], ["m1", "m2"]) == {
        "m1": ["theta=3"],
        "m2": [],
    }


def test_m5_harness_default_and_override(bar) -> None:  # type: ignore[no-untyped-def]
    res = core.compare_frames(bar, None, methods=["m5"])
    assert res.runs["m5"].params["m5_ref_init"] == "first_frame"
    res = core.compare_frames(bar, None, methods=["m5"], overrides={"m5": ["m5_ref_init=constant"]})
    assert res.runs["m5"].params["m5_ref_init"] == "constant"


def test_write_results_files_and_refusal(bar, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    ref = _events(bar, "dvs")
    res = core.compare_frames(bar, ref, methods=["m1", "dvs"])
    out = tmp_path / "cmp"
    written = cmp.write_results(res, out)
    assert {p.name for p in written} == set(cmp.RESULT_FILES)
    assert not list(out.glob(".*partial*"))
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["methods"]) == {"m1", "dvs"}
    lines = (out / "per_interval.csv").read_text().splitlines()
    assert lines[0].startswith("interval,t_start_us,t_end_us,source")
    assert len(lines) == 1 + 3 * (len(bar) - 1)
    assert (out / "examples.png").read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(WriterError, match="--force"):
        cmp.write_results(res, out)
    cmp.write_results(res, out, force=True)


def test_a_file_reference_keeps_the_events_of_the_last_interval(bar, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    # An emulated reference stamps every event of interval (t_{n-1}, t_n] with t_n, the last
    # frame time; reading the reference up to t_n exclusive used to drop that whole interval.
    from nrtool.io.hdf5 import Hdf5EventWriter

    ref = _events(bar, "m1")
    last = int(bar.t[-1])
    assert np.count_nonzero(ref.t == last) > 0
    path = tmp_path / "ref.h5"
    with Hdf5EventWriter(path, bar.geometry, {"source": "test"}) as wr:
        wr.write_events(ref)
        wr.write_frames(bar)
    res = cmp.compare_methods(path, methods=["m1"])
    m = res.summary["methods"]["m1"]
    assert m["agreement"]["count_ratio"] == 1.0
    assert m["agreement"]["corr"] == pytest.approx(1.0)
    assert int(res.reference.n_events[-1]) == np.count_nonzero(ref.t == last)  # type: ignore[union-attr]
