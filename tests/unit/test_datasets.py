"""datasets/manifest.toml matches the files, and datasets/README.md lists them all."""

from __future__ import annotations

import hashlib
import tomllib
from pathlib import Path

import pytest

DATASETS = Path(__file__).resolve().parents[2] / "datasets"
MANIFEST = tomllib.loads((DATASETS / "manifest.toml").read_text())
ENTRIES = MANIFEST.get("file", [])


def test_manifest_has_entries() -> None:
    assert ENTRIES
    assert any(e["path"] == "synthetic/looming_box.mp4" for e in ENTRIES)


@pytest.mark.parametrize("entry", ENTRIES, ids=[e["path"] for e in ENTRIES])
def test_file_size_and_hash(entry: dict[str, object]) -> None:
    path = DATASETS / str(entry["path"])
    assert path.is_file(), f"{path} listed in manifest.toml is missing"
    data = path.read_bytes()
    assert len(data) == entry["size"]
    assert hashlib.sha256(data).hexdigest() == entry["sha256"]
    for key in ("generator", "licence"):
        assert entry.get(key), f"{entry['path']}: no {key}"


def test_every_file_is_listed_and_documented() -> None:
    listed = {str(e["path"]) for e in ENTRIES}
    present = {
        p.relative_to(DATASETS).as_posix()
        for p in DATASETS.rglob("*")
        if p.is_file() and p.name not in ("README.md", "manifest.toml")
    }
    assert present == listed
    readme = (DATASETS / "README.md").read_text()
    for e in ENTRIES:
        assert str(e["path"]) in readme
        assert str(e["sha256"]) in readme
        assert str(e["size"]) in readme


def test_demo_clip_content() -> None:
    import cv2

    entry = next(e for e in ENTRIES if e["path"] == "synthetic/looming_box.mp4")
    cap = cv2.VideoCapture(str(DATASETS / "synthetic" / "looming_box.mp4"))
    n = 0
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            assert frame.shape == (entry["height"], entry["width"], 3)
            n += 1
    finally:
        cap.release()
    assert n == entry["frames"]
    assert int(entry["size"]) < 300_000
