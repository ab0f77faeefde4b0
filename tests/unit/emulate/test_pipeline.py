"""Streaming driver: erosion before resize, OR-pooling, events from images, chunking."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nrtool.core import EventArray, EventImageStack, FrameStream, SensorGeometry
from nrtool.emulate import (
    emulate,
    emulate_chunks,
    emulate_events,
    images_to_events,
    make_emulator,
    resize_image,
)
from nrtool.errors import ConfigError, EmulationError
from nrtool.synthetic import looming_box, moving_bar
from nrtool.transforms import binary_erosion, resize_event_image


@st.composite
def label_images(draw: st.DrawFn) -> tuple[np.ndarray, tuple[int, int]]:
    oh, ow, f = draw(st.integers(1, 6)), draw(st.integers(1, 6)), draw(st.integers(1, 5))
    img = draw(arrays(np.int8, (oh * f, ow * f), elements=st.sampled_from([-1, 0, 0, 1])))
    return img, (oh, ow)


@settings(max_examples=60, deadline=None)
@given(case=label_images())
def test_or_pool_equals_transforms_resize(case: tuple[np.ndarray, tuple[int, int]]) -> None:
    img, out = case
    np.testing.assert_array_equal(resize_image(img, out), resize_event_image(img, out))


def test_non_integer_factor_falls_back(rng: np.random.Generator) -> None:
    img = rng.choice(np.array([-1, 0, 1], np.int8), (37, 53))
    np.testing.assert_array_equal(resize_image(img, (12, 20)), resize_event_image(img, (12, 20)))
    np.testing.assert_array_equal(
        resize_image(img, (12, 20), "nearest"), resize_event_image(img, (12, 20), "nearest")
    )


def test_erosion_at_input_resolution_then_resize() -> None:
    fs = moving_bar(64, 48, 6, bar_width=6, speed_px=4)
    size = SensorGeometry(16, 12)
    got = np.concatenate([s.images for s in emulate(fs, "m1", erosion=2, size=size)])
    raw = np.concatenate([s.images for s in emulate(fs, "m1")])
    want = np.stack([resize_event_image(binary_erosion(im, 2), (12, 16)) for im in raw])
    np.testing.assert_array_equal(got, want)
    assert got.shape[1:] == (12, 16)
    # At the input resolution erosion clears row 0 / column 0 of each band: fewer events.
    eroded = np.concatenate([s.images for s in emulate(fs, "m1", erosion=2)])
    assert 0 < np.count_nonzero(eroded) < np.count_nonzero(raw)


def test_images_to_events_one_per_pixel_at_frame_time() -> None:
    imgs = np.zeros((2, 3, 4), np.int8)
    imgs[0, 1, 2] = 1
    imgs[1, 0, 0] = -1
    imgs[1, 2, 3] = 1
    ev = images_to_events(EventImageStack(imgs, np.asarray([10, 20], np.int64)))
    assert ev.sensor == SensorGeometry(4, 3)
    assert ev.t.tolist() == [10, 20, 20]
    assert ev.x.tolist() == [2, 0, 3]
    assert ev.y.tolist() == [1, 0, 2]
    assert ev.p.tolist() == [1, 0, 1]


@pytest.mark.parametrize("method", ["m1", "m5", "dvs"])
def test_chunking_does_not_change_output(method: str) -> None:
    fs = looming_box(40, 30, 10, noise_std=2.0)
    chunks = [fs[0:3], fs[3:4], fs[4:10]]
    whole = list(emulate_chunks(fs, method, rng=np.random.default_rng(1)))
    parts = list(emulate_chunks(chunks, method, rng=np.random.default_rng(1)))
    assert sum(c.n_frames for c in parts) == len(fs)
    a = np.concatenate([c.images.images for c in whole])
    b = np.concatenate([c.images.images for c in parts])
    np.testing.assert_array_equal(a, b)
    ea = EventArray.concat([c.events for c in whole])
    eb = EventArray.concat([c.events for c in parts])
    assert ea.equals(eb)
    n_img = len(fs) if method == "m5" else len(fs) - 1
    assert len(a) == n_img


def test_events_match_images_and_timestamps() -> None:
    fs = looming_box(40, 30, 6)
    stacks = list(emulate(fs, "m1"))
    events = EventArray.concat(list(emulate_events(fs, "m1")))
    total = sum(int(np.count_nonzero(s.images)) for s in stacks)
    assert len(events) == total
    assert set(events.t.tolist()) <= set(fs.t[1:].tolist())
    assert stacks[0].t.tolist() == fs.t[1:].tolist()


def test_dvs_resize_maps_events_and_erosion_filters() -> None:
    fs = looming_box(40, 30, 6)
    rng = np.random.default_rng
    full = EventArray.concat(list(emulate_events(fs, "dvs", rng=rng(0))))
    small = EventArray.concat(
        list(emulate_events(fs, "dvs", rng=rng(0), size=SensorGeometry(20, 15)))
    )
    assert len(small) == len(full)
    np.testing.assert_array_equal(small.x, full.x // 2)
    np.testing.assert_array_equal(small.t, full.t)
    eroded = EventArray.concat(list(emulate_events(fs, "dvs", rng=rng(0), erosion=3)))
    assert 0 < len(eroded) < len(full)


def test_gray_and_rgb_streams_are_converted() -> None:
    fs = looming_box(24, 18, 4)
    rgb = FrameStream(np.ascontiguousarray(fs.frames[..., ::-1]), fs.t, "rgb")
    a = np.concatenate([s.images for s in emulate(fs, "m1")])
    b = np.concatenate([s.images for s in emulate(rgb, "m1")])
    np.testing.assert_array_equal(a, b)
    gray = FrameStream(np.ascontiguousarray(fs.frames[..., 1]), fs.t, "gray")
    assert next(emulate(gray, "m0")).images.shape == (3, 18, 24)


def test_option_errors() -> None:
    fs = looming_box(24, 18, 3)
    with pytest.raises(ConfigError, match="erosion"):
        list(emulate(fs, "m1", erosion=-1))
    with pytest.raises(ConfigError, match="resize"):
        list(emulate(fs, "m1", resize_mode="bogus"))  # type: ignore[arg-type]
    later = FrameStream(fs.frames[:1], np.asarray([100], np.int64), "bgr")
    earlier = FrameStream(fs.frames[1:2], np.asarray([50], np.int64), "bgr")
    with pytest.raises(EmulationError, match="decrease"):
        list(emulate([later, earlier], "m1"))


def test_emulator_instance_and_overrides() -> None:
    fs = looming_box(24, 18, 4)
    emu = make_emulator("M1", {"theta": 10})
    a = np.concatenate([s.images for s in emulate(fs, emu)])
    b = np.concatenate([s.images for s in emulate(fs, "m1", overrides=["theta=10"])])
    np.testing.assert_array_equal(a, b)
