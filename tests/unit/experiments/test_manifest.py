"""Run manifests: versions, git revision, atomic round trip, clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from nrtool import __version__
from nrtool.core.documents.manifest import (
    MANIFEST,
    RunManifest,
    package_versions,
    read_manifest,
    write_manifest,
)
from nrtool.errors import ReaderError
from nrtool.experiments.manifest import RENDERER, RENDERERS, renderer_label


def test_round_trip_and_finish(tmp_path: Path) -> None:
    m = RunManifest(
        scope="run", recipe_name="r", recipe_hash="ab" * 8, run_id="c" * 12, kind="trials",
        seeds={"seed": 3, "weight_seed": 1}, inputs={"/x": "0" * 64},
    )  # fmt: skip
    assert m.status == "running"
    assert m.nrtool_version == __version__
    assert m.packages["numpy"]
    write_manifest(tmp_path, m)
    assert not list(tmp_path.glob(".*.tmp"))
    back = read_manifest(tmp_path)
    assert back == m
    done = m.finish("finished", 1.5, {"render": 0.5})
    assert (done.status, done.wall_s, done.stage_wall_s) == ("finished", 1.5, {"render": 0.5})
    assert done.finished_at is not None
    assert m.finished_at is None  # a copy


def test_versions_without_importing() -> None:
    v = package_versions()
    assert set(v) >= {"numpy", "torch", "pybullet", "numba", "opencv-python-headless"}
    assert v["numpy"] is not None


def test_read_errors(tmp_path: Path) -> None:
    with pytest.raises(ReaderError, match="no run manifest"):
        read_manifest(tmp_path)
    (tmp_path / MANIFEST).write_text("{not json")
    with pytest.raises(ReaderError, match="cannot read"):
        read_manifest(tmp_path)
    (tmp_path / MANIFEST).write_text(json.dumps({"format": "other"}))
    with pytest.raises(ReaderError, match="not an nrtool run manifest"):
        read_manifest(tmp_path)


def test_renderer_label_follows_the_camera_setting() -> None:
    assert renderer_label(None) == RENDERER == RENDERERS["raster"]
    assert renderer_label("paper-sim", ["camera.renderer=tiny"]) == "pybullet ER_TINY_RENDERER"
    assert renderer_label("no-such-set") == RENDERER  # the run itself reports the bad set
