"""``summary.json`` of compare-methods: validated when written and when read."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from nrtool.core import EventArray
from nrtool.core.documents.compare import CompareSummary, read_compare_summary
from nrtool.emulate import emulate_events
from nrtool.errors import ReaderError
from nrtool.experiments import compare as cmp
from nrtool.experiments.compare_core import CompareResult, compare_frames
from nrtool.synthetic import moving_bar


@pytest.fixture(scope="module")
def result() -> CompareResult:
    bar = moving_bar(48, 32, 6, bar_width=6, speed_px=3)
    ref = EventArray.concat(list(emulate_events(bar, "dvs", None, np.random.default_rng(1))))
    return compare_frames(bar, ref, methods=["m1", "m4"], calibrate="active")


def test_written_summary_reads_back_as_the_model(result: CompareResult, tmp_path: Path) -> None:
    cmp.write_results(result, tmp_path / "out", figures=False)
    doc = read_compare_summary(tmp_path / "out")
    assert list(doc.methods) == ["m1", "m4"]
    m1 = doc.methods["m1"]
    assert m1.calibration is not None and m1.calibration.stat == "active_pixels"
    assert m1.theta == pytest.approx(m1.calibration.theta)
    assert doc.intervals.n == 5
    assert doc.pairwise.names == ["m1", "m4", "real"]
    assert doc.tool is None  # an in-memory comparison has no input block
    # The file is the writer's own text (insertion order, NaN as null), not a re-dump.
    text = (tmp_path / "out" / "summary.json").read_text()
    assert text == cmp.summary_json(result)
    assert list(json.loads(text)) == list(result.summary)


def test_a_malformed_summary_is_refused_on_write(result: CompareResult) -> None:
    bad = dict(result.summary, intervals={**result.summary["intervals"], "n": "five"})
    broken = CompareResult(bad, result.rows, result.runs, result.reference, result.edges_us)
    with pytest.raises(ValidationError):
        cmp.summary_json(broken)


def test_a_bad_file_is_one_line_naming_the_field(result: CompareResult, tmp_path: Path) -> None:
    data = json.loads(cmp.summary_json(result))
    data["methods"]["m4"]["totals"] = "many"
    path = tmp_path / "summary.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ReaderError) as exc:
        read_compare_summary(path)
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg and "methods.m4.totals" in msg
    path.write_text("[1, 2]")
    with pytest.raises(ReaderError, match="expected a JSON object"):
        read_compare_summary(path)
    # Unknown keys are kept (files of newer versions still read).
    data = json.loads(cmp.summary_json(result))
    data["added_later"] = {"x": 1}
    path.write_text(json.dumps(data))
    assert read_compare_summary(path).model_extra == {"added_later": {"x": 1}}
    assert isinstance(read_compare_summary(path), CompareSummary)
