"""Typed result documents: round trips, files of older versions, one-line errors."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nrtool.core.documents import (
    CompareRunDocument,
    EmulateRunDocument,
    MethodsRunDocument,
    ReplayDocument,
    RunDocument,
    RunManifest,
    RunParams,
    SnnRunDocument,
    StageTime,
    TrialDocument,
    json_text,
    read_document,
    read_manifest,
    write_manifest,
)
from nrtool.errors import ReaderError


def _write(d: Path, obj: Any, name: str = "metrics.json") -> Path:
    d.mkdir(parents=True, exist_ok=True)
    (d / name).write_text(json.dumps(obj))
    return d / name


def test_a_trial_document_round_trips_with_only_the_fields_given(tmp_path: Path) -> None:
    doc = TrialDocument(
        scenario={"id": "13", "task": 1, "background": "store"},
        feedback="snn",
        seed=np.int64(2),
        metrics={"S": 1, "T": np.float64(6.5), "reason": "goal", "hit": np.bool_(False)},
        compute_times={"snn": {"total_s": 1.0, "calls": 4, "mean_s": 0.25, "share": 0.5},
                       "total_s": 2.0},
        perception_times={"all": {"snn": {"calls": 4, "mean_s": 0.25, "std_s": 0.0}}},
        wall_s=3.0,
    )  # fmt: skip
    path = doc.write(tmp_path / "metrics.json")
    raw = json.loads(path.read_text())
    assert set(raw) == {"scenario", "feedback", "seed", "metrics", "compute_times",
                        "perception_times", "wall_s"}  # fmt: skip
    assert raw["scenario"]["background"] == "store"  # an undeclared field is kept
    assert raw["metrics"] == {"S": 1, "T": 6.5, "reason": "goal", "hit": False}
    assert type(raw["metrics"]["S"]) is int and type(raw["metrics"]["T"]) is float
    back = read_document(tmp_path)
    assert isinstance(back, TrialDocument)
    assert back == doc
    assert back.run_kind == "trials"
    assert isinstance(back.compute_times["snn"], StageTime)
    assert back.compute_times["snn"].mean_s == 0.25


def test_files_of_older_versions_still_read(tmp_path: Path) -> None:
    # the smallest trial file nrtool ever wrote, plus a key no model declares
    old = {"scenario": {"id": "3", "task": 1}, "feedback": "none", "seed": 5,
           "metrics": {"S": 0, "T": 9.0}, "wall_s": 2.0, "legacy_key": [1, 2]}  # fmt: skip
    doc = read_document(_write(tmp_path / "a", old))
    assert isinstance(doc, TrialDocument)
    assert doc.perception_times is None and doc.baseline is None and doc.meta == {}
    assert doc.to_json() == old  # written back unchanged
    doc = read_document(_write(tmp_path / "b", {"kind": "emulate", "metrics": {"n_events": 3}}))
    assert isinstance(doc, EmulateRunDocument)
    assert doc.params == {} and doc.output is None
    empty = read_document(_write(tmp_path / "c", {}))
    assert type(empty) is RunDocument and empty.run_kind == "unknown"


@pytest.mark.parametrize(
    ("content", "model"),
    [
        ({"kind": "snn"}, SnnRunDocument),
        ({"kind": "emulate"}, EmulateRunDocument),
        ({"kind": "compare", "calibrate": "rate"}, CompareRunDocument),
        ({"kind": "methods", "pairs": [0, 3]}, MethodsRunDocument),
        ({"kind": "trials", "scenario": {"id": "1"}}, TrialDocument),
        ({"mode": "from-recording", "scenario": {"id": "1"}, "source": "x.csv"}, ReplayDocument),
        ({"scenario": {"id": "1"}}, TrialDocument),
        ({"kind": "someone-elses"}, RunDocument),
    ],
)
def test_the_model_follows_the_file(tmp_path: Path, content: dict[str, Any], model: type) -> None:
    assert type(read_document(_write(tmp_path, content))) is model


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ([1], "expected a JSON object, got list"),
        ({"metrics": [1, 2]}, "'metrics' must be a JSON object, got list"),
        ({"compute_times": "fast"}, "'compute_times' must be a JSON object, got str"),
        ({"compute_times": {"snn": {"calls": "x"}}}, "'compute_times.snn.calls': "),
        ({"metrics": {"T": {"v": 1}}}, "'metrics.T': dict {\"v\": 1} is not a valid boolean"),
        ({"wall_s": "soon"}, "'wall_s': Input should be a valid number"),
        ({"kind": "snn", "window_us": 1.5}, "'window_us': "),
        ({"scenario": "13"}, "'scenario' must be a JSON object, got str"),
        ({"scenario": {"id": "1"}, "baseline": {"metrics": {}}}, "'baseline.source': Field"),
    ],
)
def test_a_bad_file_is_one_line_naming_file_and_field(
    tmp_path: Path, content: Any, message: str
) -> None:
    path = _write(tmp_path, content)
    with pytest.raises(ReaderError) as exc:
        read_document(path)
    text = str(exc.value)
    assert text.startswith(f"{path}: ")
    assert message in text
    assert "\n" not in text


def test_unreadable_json_names_the_file(tmp_path: Path) -> None:
    (tmp_path / "metrics.json").write_text('{"metrics": {')
    with pytest.raises(ReaderError, match=r"metrics\.json: cannot read JSON"):
        read_document(tmp_path)


def test_the_json_helper_writes_numpy_and_chooses_the_nan_policy() -> None:
    obj = {"b": np.float64("nan"), "a": np.arange(3), "c": (np.int32(1), math.inf)}
    loose = json.loads(json_text(obj))  # Python's json reads NaN/Infinity back
    assert math.isnan(loose["b"]) and loose["a"] == [0, 1, 2] and loose["c"] == [1, math.inf]
    strict = json_text(obj, finite=True)
    assert "NaN" not in strict and "Infinity" not in strict
    assert json.loads(strict) == {"a": [0, 1, 2], "b": None, "c": [1, None]}
    assert list(json.loads(strict)) == ["a", "b", "c"]  # sorted keys


def test_a_manifest_round_trips_and_keeps_what_the_writer_gave(tmp_path: Path) -> None:
    recipe = RunManifest(scope="recipe", recipe_name="r", recipe_hash="0" * 16, kind="trials")
    run = RunManifest(
        scope="run", recipe_name="r", recipe_hash="0" * 16, kind="trials", run_id="a" * 12,
        params=RunParams(axes={"feedback": "snn"}, options={"scenario": "13"}, params=None,
                         overrides=[], values={}),
        seeds={"seed": 1}, index=3,
    )  # fmt: skip
    write_manifest(tmp_path, recipe)
    assert json.loads((tmp_path / "manifest.json").read_text())["params"] == {}
    assert read_manifest(tmp_path) == recipe
    write_manifest(tmp_path, run)
    raw = json.loads((tmp_path / "manifest.json").read_text())
    assert raw["params"] == {"axes": {"feedback": "snn"}, "options": {"scenario": "13"},
                             "params": None, "overrides": [], "values": {}}  # fmt: skip
    assert raw["index"] == 3  # an undeclared field is kept
    back = read_manifest(tmp_path)
    assert back == run and back.params.options == {"scenario": "13"}


def test_an_old_manifest_does_not_describe_the_reading_machine(tmp_path: Path) -> None:
    _write(tmp_path, {"format": "nrtool-run-manifest", "scope": "run", "recipe_name": "r",
                      "recipe_hash": "1" * 16, "kind": "emulate"}, "manifest.json")  # fmt: skip
    m = read_manifest(tmp_path)
    assert (m.git, m.python, m.host, m.machine, m.packages, m.nrtool_version) == (None,) * 6


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ({"format": "other"}, "not an nrtool run manifest"),
        ({"format": "nrtool-run-manifest", "scope": "run", "kind": "x", "params": "p"},
         "'params' must be a JSON object, got str"),
        ({"format": "nrtool-run-manifest", "scope": "run", "kind": "x", "recipe_name": "r",
          "recipe_hash": "h", "seeds": {"seed": [1]}}, "'seeds.seed': list [1] is not a valid"),
        ({"format": "nrtool-run-manifest", "scope": "lab", "kind": "x", "recipe_name": "r",
          "recipe_hash": "h"}, "'scope': Input should be 'recipe' or 'run'"),
        ({"format": "nrtool-run-manifest", "scope": "run", "kind": "x"},
         "'recipe_name': Field required"),
    ],
)  # fmt: skip
def test_a_bad_manifest_is_one_line(tmp_path: Path, content: Any, message: str) -> None:
    path = _write(tmp_path, content, "manifest.json")
    with pytest.raises(ReaderError) as exc:
        read_manifest(tmp_path)
    assert str(exc.value).startswith(f"{path}: ")
    assert message in str(exc.value)
