from __future__ import annotations

import numpy as np
import pytest

from nrtool.core import EventImageStack, FrameStream, SensorGeometry, parse_size


def test_framestream_validation_and_conversions() -> None:
    f = np.zeros((2, 4, 5, 3), np.uint8)
    f[..., 2] = 7  # R in BGR
    fs = FrameStream(f, np.array([0, 10], np.int64), "bgr")
    assert fs.geometry == SensorGeometry(5, 4)
    assert fs.to_bgr() is fs
    rgb = FrameStream(np.ascontiguousarray(f[..., ::-1]), fs.t, "rgb")
    assert np.array_equal(rgb.to_bgr().frames, f)
    gray = FrameStream(np.full((1, 4, 5), 9, np.uint8), np.array([0], np.int64), "gray")
    assert gray.to_bgr().frames.shape == (1, 4, 5, 3)
    assert len(fs.window(5, None)) == 1
    with pytest.raises(TypeError, match="uint8"):
        FrameStream(f.astype(np.float32), fs.t)
    with pytest.raises(ValueError, match=r"\(n, H, W, 3\)"):
        FrameStream(np.zeros((2, 4, 5), np.uint8), fs.t, "bgr")
    with pytest.raises(ValueError, match="int64"):
        FrameStream(f, np.array([0, 10], np.int32))
    with pytest.raises(ValueError, match="non-decreasing"):
        FrameStream(f, np.array([10, 0], np.int64))
    with pytest.raises(ValueError, match="color"):
        FrameStream(f, fs.t, "hsv")  # type: ignore[arg-type]


def test_event_image_stack() -> None:
    im = np.zeros((2, 3, 4), np.int8)
    im[0, 0, 0] = 1
    im[1, 1, 1] = -1
    st = EventImageStack(im, np.array([1, 2], np.int64))
    assert (st.n_on, st.n_off, len(st)) == (1, 1, 2)
    assert st.geometry == SensorGeometry(4, 3)
    with pytest.raises(ValueError, match="int8"):
        EventImageStack(im.astype(np.int16), st.t)


def test_parse_size() -> None:
    assert parse_size("160x120") == SensorGeometry(160, 120)
    assert parse_size(" 346 X 260 ").shape == (260, 346)
    for bad in ("160", "axb", "160x", "0x10"):
        with pytest.raises(ValueError, match=r"WIDTHxHEIGHT|pixels"):
            parse_size(bad)
