from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nrtool.core import EventArray, SensorGeometry
from nrtool.transforms import (
    binary_erosion,
    event_images_from_events,
    events_to_image,
    rate_map,
    resize_event_image,
)

labels = arrays(
    np.int8, st.tuples(st.integers(1, 40), st.integers(1, 40)), elements=st.sampled_from([-1, 0, 1])
)


def erosion_reference(img: np.ndarray, s: int) -> np.ndarray:
    """SciPy binary_erosion semantics, written out: centre s//2, border 0."""
    h, w = img.shape
    mask = img != 0
    c = s // 2
    pad = np.zeros((h + s, w + s), bool)
    pad[c : c + h, c : c + w] = mask  # pixel (r, q) at pad (r + c, q + c)
    keep = np.ones((h, w), bool)
    for dr in range(s):
        for dq in range(s):
            keep &= pad[dr : dr + h, dq : dq + w]
    return np.where(keep, img, 0).astype(np.int8)


def test_erosion_s2_keeps_2x2_blocks_and_clears_row0_col0() -> None:
    img = np.zeros((5, 6), np.int8)
    img[0:3, 0:3] = 1
    img[4, 5] = -1
    out = binary_erosion(img, 2)
    expect = np.zeros_like(img)
    expect[1:3, 1:3] = 1
    assert np.array_equal(out, expect)
    assert np.array_equal(binary_erosion(img, 1), img)
    assert np.array_equal(binary_erosion(img, 0), img)


@given(labels, st.integers(2, 5))
def test_erosion_matches_reference(img: np.ndarray, s: int) -> None:
    out = binary_erosion(img, s)
    assert np.array_equal(out, erosion_reference(img, s))
    assert set(np.unique(out)) <= {-1, 0, 1}
    assert np.all((out == 0) | (out == img))  # labels kept, subset of input


def test_or_pooling_integer_factor_on_wins() -> None:
    img = np.zeros((8, 8), np.int8)
    img[0, 0] = -1
    img[1, 1] = 1  # same 4x4 cell: ON wins
    img[7, 7] = -1
    out = resize_event_image(img, (2, 2), "max")
    assert out.tolist() == [[1, 0], [0, -1]]
    near = resize_event_image(img, (2, 2), "nearest")
    assert near.tolist() == [[-1, 0], [0, 0]]  # subsampling drops 1-px events
    lin = resize_event_image(img, (4, 4), "linear_label")
    assert lin.dtype == np.int8 and lin.shape == (4, 4)
    with pytest.raises(ValueError, match="resize mode"):
        resize_event_image(img, (2, 2), "cubic")


@given(labels.filter(lambda a: a.shape[0] % 2 == 0 and a.shape[1] % 2 == 0))
def test_or_pooling_equals_block_any(img: np.ndarray) -> None:
    h, w = img.shape
    out = resize_event_image(img, (h // 2, w // 2), "max")
    blocks = img.reshape(h // 2, 2, w // 2, 2)
    on = (blocks > 0).any(axis=(1, 3))
    off = (blocks < 0).any(axis=(1, 3))
    assert np.array_equal(out, np.where(on, 1, np.where(off, -1, 0)))


def test_rate_map() -> None:
    img = np.array([[1, -1, 0]], np.int8)
    r = rate_map(img)
    assert r.dtype == np.float32 and r.shape == (1, 1, 3)
    assert r.ravel().tolist() == [100.0, 50.0, 0.0]
    assert rate_map(img, 200.0, 10.0).ravel().tolist() == [200.0, 10.0, 0.0]


def test_accumulation_rules_and_binning() -> None:
    s = SensorGeometry(4, 2)
    ev = EventArray.from_arrays(
        [0, 0, 1, 1, 1, 3], [0, 0, 0, 0, 0, 1], [0, 1, 2, 3, 4, 15], [1, 0, 0, 0, 1, 0], s
    )
    assert events_to_image(ev, "on_wins")[0].tolist() == [1, 1, 0, 0]
    assert events_to_image(ev, "last")[0].tolist() == [-1, 1, 0, 0]
    assert events_to_image(ev, "net")[0].tolist() == [0, -1, 0, 0]
    stack = event_images_from_events(ev, np.array([0, 2, 10, 20], np.int64))
    assert stack.t.tolist() == [2, 10, 20]
    assert stack.images[0, 0].tolist() == [1, 0, 0, 0]
    assert stack.images[1, 0].tolist() == [0, 1, 0, 0]
    assert stack.images[2, 1].tolist() == [0, 0, 0, -1]
    with pytest.raises(ValueError, match="increasing"):
        event_images_from_events(ev, np.array([0, 0], np.int64))


@given(st.integers(0, 500), st.integers(0, 2**32 - 1))
def test_binning_equals_per_window_accumulation(n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    s = SensorGeometry(9, 7)
    ev = EventArray.from_arrays(
        rng.integers(0, 9, n),
        rng.integers(0, 7, n),
        np.sort(rng.integers(0, 1000, n)),
        rng.integers(0, 2, n),
        s,
    )
    edges = np.array([0, 100, 450, 451, 1000], np.int64)
    for rule in ("on_wins", "last", "net"):
        stack = event_images_from_events(ev, edges, rule)  # type: ignore[arg-type]
        for k in range(4):
            ref = events_to_image(ev.window(int(edges[k]), int(edges[k + 1])), rule)  # type: ignore[arg-type]
            assert np.array_equal(stack.images[k], ref)
