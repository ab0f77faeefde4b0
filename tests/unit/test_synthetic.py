"""Procedural stimuli: shapes, determinism, and that they drive the emulators as intended."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from nrtool.emulate import emulate
from nrtool.synthetic import (
    LOOMING_BOX_DEMO,
    brightness_steps,
    frame_times_us,
    looming_box,
    main,
    moving_bar,
    write_video,
)


def test_frame_times_non_integer_fps() -> None:
    t = frame_times_us(4, 30000 / 1001)
    assert t.tolist() == [0, 33367, 66733, 100100]
    with pytest.raises(ValueError, match="fps"):
        frame_times_us(3, 0)


def test_looming_box_shape_and_seed() -> None:
    a = looming_box(64, 48, 10, seed=3)
    b = looming_box(64, 48, 10, seed=3)
    c = looming_box(64, 48, 10, seed=4)
    assert a.frames.shape == (10, 48, 64, 3)
    assert a.frames.dtype == np.uint8
    assert a.color == "bgr"
    np.testing.assert_array_equal(a.frames, b.frames)
    assert not np.array_equal(a.frames, c.frames)
    n1 = looming_box(64, 48, 3, seed=3, noise_std=2.0)
    n2 = looming_box(64, 48, 3, seed=3, noise_std=2.0)
    np.testing.assert_array_equal(n1.frames, n2.frames)


def test_looming_box_grows_and_gives_expanding_events() -> None:
    fs = looming_box(96, 72, 20)
    imgs = np.concatenate([s.images for s in emulate(fs, "m1")])
    counts = np.count_nonzero(imgs.reshape(len(imgs), -1), axis=1)
    assert counts[-1] > counts[0] > 0
    assert (imgs > 0).any()
    assert (imgs < 0).any()


def test_moving_bar_on_and_off_edges() -> None:
    fs = moving_bar(40, 10, 4, bar_width=5, speed_px=3)
    assert fs.frames.shape == (4, 10, 40, 3)
    img = next(emulate(fs, "m1")).images[0]
    # Bar at columns 0–4 then 3–7: 5–7 brighten (ON), 0–2 darken (OFF).
    assert (img[:, 5:8] == 1).all()
    assert (img[:, 0:3] == -1).all()
    assert (img[:, 8:] == 0).all()


def test_brightness_steps() -> None:
    fs = brightness_steps([10, 20, 300])
    assert fs.frames[:, 0, 0, 0].tolist() == [10, 20, 255]


def test_write_video_and_main(tmp_path: Path) -> None:
    fs = looming_box(32, 24, 5)
    out = write_video(fs, tmp_path / "a.mp4", 30.0)
    cap = cv2.VideoCapture(str(out))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    assert n == 5
    assert not list(tmp_path.glob(".*partial*"))
    assert LOOMING_BOX_DEMO["n_frames"] == 60
    assert main([str(tmp_path / "demo")]) == 0
    assert (tmp_path / "demo" / "looming_box.mp4").stat().st_size > 1000
