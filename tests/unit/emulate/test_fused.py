"""Fused "emulate + OR-pool" kernels: identical to step + resize and to the numpy reference."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nrtool.core import SensorGeometry
from nrtool.emulate import emulate, make_emulator
from nrtool.emulate import reference as ref_impl
from nrtool.emulate.base import PooledEmulator
from nrtool.emulate.frame_diff import BoxBlur, _all_sums_frame, _division_magic
from nrtool.emulate.luma_log import M4Config
from nrtool.emulate.pipeline import pooled_factors
from nrtool.errors import EmulationError
from nrtool.synthetic import looming_box
from nrtool.transforms import resize_event_image

METHODS = ["m0", "m1", "m2", "m3", "m4", "m5"]


@st.composite
def pooled_case(draw: st.DrawFn) -> tuple[list[np.ndarray], tuple[int, int]]:
    fy, fx = draw(st.integers(1, 4)), draw(st.integers(1, 4))
    oh, ow = draw(st.integers(1, 5)), draw(st.integers(1, 5))
    n = draw(st.integers(2, 4))
    frames = draw(st.lists(arrays(np.uint8, (oh * fy, ow * fx, 3)), min_size=n, max_size=n))
    return frames, (fy, fx)


def _params(method: str, theta: float, record_off: bool, off_as_on: bool) -> dict[str, object]:
    th = {"m3": theta / 100, "m4": theta / 100, "m5": max(theta, 4.0)}.get(method, theta)
    return {"theta": th, "record_off": record_off, "off_as_on": off_as_on}


@pytest.mark.parametrize("method", METHODS)
@settings(max_examples=30, deadline=None)
@given(
    case=pooled_case(),
    theta=st.floats(0, 40, allow_nan=False),
    record_off=st.booleans(),
    off_as_on=st.booleans(),
)
def test_step_pooled_equals_step_then_or_pool(
    method: str,
    case: tuple[list[np.ndarray], tuple[int, int]],
    theta: float,
    record_off: bool,
    off_as_on: bool,
) -> None:
    frames, (fy, fx) = case
    emu = make_emulator(method, _params(method, theta, record_off, off_as_on))
    assert isinstance(emu, PooledEmulator)
    s_full = s_pool = emu.init_state(frames[0])
    h, w = frames[0].shape[:2]
    todo = frames if emu.emits_first else frames[1:]
    for f in todo:
        full, s_full = emu.step(f, s_full)
        pooled, s_pool = emu.step_pooled(f, s_pool, (fy, fx))
        assert pooled.dtype == np.int8
        np.testing.assert_array_equal(pooled, resize_event_image(full, (h // fy, w // fx)))


@pytest.mark.parametrize("method", METHODS)
def test_pipeline_fused_path_matches_reference_640x480(method: str) -> None:
    fs = looming_box(640, 480, 4, 30.0, seed=3, noise_std=2.0)
    frames = [np.ascontiguousarray(f) for f in fs.frames]
    size = SensorGeometry(160, 120)
    emu = make_emulator(method)
    assert pooled_factors(emu, (480, 640), size.shape, 0, "max") == (4, 4)
    got = np.concatenate([s.images for s in emulate(fs, method, size=size)])
    want = ref_impl.run(method, frames, emu.config)
    want = np.stack([resize_event_image(im, (120, 160)) for im in want])
    np.testing.assert_array_equal(got, want)
    assert np.count_nonzero(got) > 0


def test_pooled_factors_rules() -> None:
    emu = make_emulator("m1")
    assert pooled_factors(emu, (480, 640), (120, 160), 0, "max") == (4, 4)
    assert pooled_factors(emu, (480, 640), (480, 640), 1, "max") == (1, 1)
    assert pooled_factors(emu, (480, 640), (120, 160), 2, "max") is None  # erosion first
    assert pooled_factors(emu, (480, 640), (120, 160), 0, "nearest") is None
    assert pooled_factors(emu, (480, 640), (100, 160), 0, "max") is None  # 480 % 100
    assert pooled_factors(make_emulator("dvs"), (480, 640), (120, 160), 0, "max") is None
    z = np.zeros((6, 6, 3), np.uint8)
    with pytest.raises(EmulationError, match="divide"):
        emu.step_pooled(z, emu.init_state(z), (4, 4))


# ------------------------------------------------------------------------------ M2 box blur
@pytest.mark.parametrize("k", [3, 5])
def test_box_blur_rounding_every_window_sum(k: int) -> None:
    frame = _all_sums_frame(k)
    box = BoxBlur(k)
    assert box.fused
    out = np.empty(frame.shape[:2], np.int8)
    got = box.run_fused(frame, frame, np.uint8(0), (np.uint8(1), np.uint8(2)), (1, 1), out)
    np.testing.assert_array_equal(got, cv2.blur(frame, (k, k)))


@settings(max_examples=40, deadline=None)
@given(
    k=st.sampled_from([3, 5, 7, 9]),
    frame=st.tuples(st.integers(1, 17), st.integers(1, 19)).flatmap(
        lambda hw: arrays(np.uint8, (hw[0], hw[1], 3))
    ),
)
def test_box_blur_borders_match_opencv(k: int, frame: np.ndarray) -> None:
    box = BoxBlur(k)
    h, w = frame.shape[:2]
    if not box.can_fuse(h, w):
        assert k // 2 >= min(h, w)
        return
    out = np.empty((h, w), np.int8)
    got = box.run_fused(frame, frame, np.uint8(0), (np.uint8(1), np.uint8(2)), (1, 1), out)
    np.testing.assert_array_equal(got, cv2.blur(frame, (k, k)))


def test_division_magic_is_exact() -> None:
    for k in (3, 5, 7, 15):
        d = k * k
        m, s = _division_magic(d, 255 * d + d // 2)
        x = np.arange(255 * d + d // 2 + 1, dtype=np.uint64)
        np.testing.assert_array_equal((x * np.uint64(m)) >> np.uint64(s), x // np.uint64(d))


def test_m2_even_or_large_box_falls_back_to_opencv(rng: np.random.Generator) -> None:
    fr = [rng.integers(0, 256, (8, 12, 3), dtype=np.uint8) for _ in range(3)]
    for k in (4, 17, 11):
        emu = make_emulator("m2", {"blur_size": k, "theta": 3})
        st0 = emu.init_state(fr[0])
        got, _ = emu.step_pooled(fr[1], st0, (2, 3))
        want = resize_event_image(ref_impl.m2_pair(fr[1], fr[0], emu.config), (4, 4))
        np.testing.assert_array_equal(got, want)


# ------------------------------------------------------------------- M4 ratio decision
@pytest.mark.parametrize("theta", [0.0, 1e-9, 0.05, 0.25, 0.6931471805599453, 2.0, 15.0])
def test_m4_ratio_decision_equals_log_formula_near_the_boundary(theta: float) -> None:
    # Pairs of colours whose luma ratio is as close to e^±θ as a large colour sample allows:
    # the cases where a ratio test could disagree with the logarithms of the formula.
    rng = np.random.default_rng(11)
    cols = rng.integers(0, 256, (200_000, 3), dtype=np.uint8)
    cols[:4] = [[0, 0, 0], [255, 255, 255], [1, 0, 0], [0, 0, 1]]
    y = cols[:, 2] * 299.0 + cols[:, 1] * 587.0 + cols[:, 0] * 114.0
    order = np.argsort(y, kind="stable")
    ys = y[order]
    cur = cols[:20_000]
    pairs_c, pairs_p = [], []
    for sign in (1.0, -1.0):
        target = (cur[:, 2] * 299.0 + cur[:, 1] * 587.0 + cur[:, 0] * 114.0) / np.exp(sign * theta)
        pos = np.clip(np.searchsorted(ys, target), 1, len(ys) - 1)
        for off in (-1, 0):
            pairs_c.append(cur)
            pairs_p.append(cols[order[pos + off]])
    c = np.concatenate(pairs_c).reshape(-1, 100, 3)
    p = np.concatenate(pairs_p).reshape(-1, 100, 3)
    cfg = M4Config(theta=theta)
    emu = make_emulator("m4", cfg)
    got, _ = emu.step(c, emu.init_state(p))
    np.testing.assert_array_equal(got, ref_impl.m4_pair(c, p, cfg))


@pytest.mark.slow
def test_m4_every_colour_against_a_few_previous_colours() -> None:
    # All 2^24 BGR colours as the current frame, each against five previous colours.
    v = np.arange(256, dtype=np.uint8)
    allc = np.stack(np.meshgrid(v, v, v, indexing="ij"), axis=-1).reshape(4096, 4096, 3)
    for prev_col, theta in (((0, 0, 0), 0.25), ((128, 64, 200), 0.25), ((1, 1, 1), 0.1)):
        prev = np.empty_like(allc)
        prev[:] = prev_col
        cfg = M4Config(theta=theta)
        emu = make_emulator("m4", cfg)
        got, _ = emu.step(allc, emu.init_state(prev))
        np.testing.assert_array_equal(got, ref_impl.m4_pair(allc, prev, cfg))
