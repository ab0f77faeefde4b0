"""Event Camera Dataset text layout written in tmp_path."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from nrtool.errors import ReaderError
from nrtool.io import ReaderWarning, open_recording


def _write(folder, rng, n=500, frames=3):
    folder.mkdir(exist_ok=True)
    t = np.sort(rng.integers(0, 2_000_000, n)) + 13_000_000
    x, y, p = rng.integers(0, 240, n), rng.integers(0, 180, n), rng.integers(0, 2, n)
    lines = [
        f"{ti // 1_000_000}.{ti % 1_000_000:06d}000 {a} {b} {c}"
        for ti, a, b, c in zip(t, x, y, p, strict=True)
    ]
    (folder / "events.txt").write_text("\n".join(lines) + "\n")
    (folder / "images").mkdir(exist_ok=True)
    rows = []
    for k in range(frames):
        cv2.imwrite(
            str(folder / "images" / f"frame_{k:08d}.png"), np.full((180, 240), 10 * k, np.uint8)
        )
        rows.append(f"{k * 0.05:.9f} images/frame_{k:08d}.png")
    (folder / "images.txt").write_text("\n".join(rows) + "\n")
    (folder / "calib.txt").write_text("199.1 198.8 132.2 110.2 -0.36 0.18 0.0 0.0 0.0\n")
    return t, x, y, p


def test_ecd_folder(tmp_path, rng):
    t, x, _y, p = _write(tmp_path / "seq", rng)
    with open_recording(tmp_path / "seq") as rec:
        ev = rec.read_events()
        fr = rec.read_frames()
        assert rec.metadata["calib"][0] == pytest.approx(199.1)
        info = rec.streams_of("events")[0]
        chunks = list(rec.events(chunk_size=128, start_us=int(t[100]), stop_us=int(t[400])))
    assert ev.t.tolist() == t.tolist()
    assert ev.x.tolist() == x.tolist()
    assert ev.p.tolist() == p.tolist()
    assert (info.t_start_us, info.t_end_us) == (int(t[0]), int(t[-1]))
    assert fr.t.tolist() == [0, 50_000, 100_000]
    assert fr.frames[2].max() == 20
    assert all(len(c) <= 128 for c in chunks)
    assert sum(len(c) for c in chunks) == len(ev.window(int(t[100]), int(t[400])))


def test_ecd_rounds_to_microseconds(tmp_path):
    (tmp_path / "events.txt").write_text("0.003811000 1 2 1\n13.582595999 3 4 0\n")
    with open_recording(tmp_path / "events.txt") as rec:
        assert rec.read_events().t.tolist() == [3811, 13582596]


def test_ecd_bad_lines(tmp_path):
    (tmp_path / "events.txt").write_text("0.1 1 2 1\n0.2 1 x 1\n")
    with (
        open_recording(tmp_path / "events.txt") as rec,
        pytest.raises(ReaderError, match=r"events\.txt"),
    ):
        rec.read_events()
    (tmp_path / "events.txt").write_text("0.1 1 2 1\n0.2 1 2 0\n0.3 1\n")
    with (
        open_recording(tmp_path / "events.txt") as rec,
        pytest.warns(ReaderWarning, match="truncated last line 3"),
    ):
        assert len(rec.read_events()) == 2


def test_ecd_larger_sensor_from_data(tmp_path):
    (tmp_path / "events.txt").write_text("0.1 300 2 1\n0.2 1 400 0\n")
    with (
        pytest.warns(ReaderWarning, match="exceed the DAVIS240C"),
        open_recording(tmp_path / "events.txt") as rec,
    ):
        assert rec.read_events().sensor.width == 301


def test_missing_image(tmp_path):
    (tmp_path / "images.txt").write_text("0.0 images/none.png\n")
    with open_recording(tmp_path) as rec, pytest.raises(ReaderError, match=r"none\.png: missing"):
        rec.read_frames()
