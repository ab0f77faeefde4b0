"""M0–M5: the algorithms.md §13 oracles 1–2, behaviour, and fast path == plain numpy."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nrtool.emulate import EMULATORS, make_emulator
from nrtool.emulate import reference as ref_impl
from nrtool.emulate.base import effective_theta
from nrtool.emulate.frame_diff import LogRule, M0Config, M1Config, M2Config, M3Config
from nrtool.emulate.luma_log import M4Config
from nrtool.emulate.pydvs import M5Config
from nrtool.errors import ConfigError, EmulationError, UnknownPluginError

FRAME_METHODS = ["m0", "m1", "m2", "m3", "m4", "m5"]


def px(b: int, g: int, r: int, h: int = 4, w: int = 5) -> np.ndarray:
    """A uniform BGR frame."""
    f = np.empty((h, w, 3), np.uint8)
    f[:] = (b, g, r)
    return f


def run(method: str, frames: list[np.ndarray], **params: object) -> np.ndarray:
    emu = make_emulator(method, params)
    state = emu.init_state(frames[0])
    out = []
    if emu.emits_first:
        img, state = emu.step(frames[0], state)
        out.append(img)
    for f in frames[1:]:
        img, state = emu.step(f, state)
        out.append(img)
    return np.stack(out)


# ------------------------------------------------------------------------- oracle 1 (M1)
def test_m1_all_channels_exceed_theta_gives_on() -> None:
    assert (run("m1", [px(0, 0, 0), px(30, 30, 30)], theta=28) == 1).all()


def test_m1_one_channel_short_gives_none() -> None:
    # (30, 30, 20) in RGB: the blue channel (BGR index 0) only rises by 20.
    assert (run("m1", [px(0, 0, 0), px(20, 30, 30)], theta=28) == 0).all()


def test_m1_strictly_greater() -> None:
    assert (run("m1", [px(0, 0, 0), px(28, 28, 28)], theta=28) == 0).all()
    assert (run("m1", [px(0, 0, 0), px(29, 29, 29)], theta=28) == 1).all()


def test_m1_hue_change_white_to_red_gives_no_event() -> None:
    white, red = px(255, 255, 255), px(0, 0, 255)  # BGR red
    assert (run("m1", [white, red], theta=28) == 0).all()
    assert (run("m1", [red, white], theta=28) == 0).all()


def test_m1_off_event() -> None:
    assert (run("m1", [px(200, 200, 200), px(100, 100, 100)], theta=28) == -1).all()


def test_theta_uint8_parity_300_behaves_as_44() -> None:
    assert effective_theta(300.0, True) == 44.0
    assert effective_theta(28.7, True) == 28.0
    assert effective_theta(28.7, False) == 28.7
    a, b = px(0, 0, 0), px(45, 45, 45)
    assert (run("m1", [a, b], theta=300.0, theta_uint8=True) == 1).all()
    assert (run("m1", [a, px(44, 44, 44)], theta=300.0, theta_uint8=True) == 0).all()
    assert (run("m1", [a, b], theta=300.0) == 0).all()  # float θ: 45 is far below 300


def test_m3_theta_uint8_collapses_fraction_to_zero() -> None:
    a, b = px(100, 100, 100), px(101, 101, 101)
    assert (run("m3", [a, b], theta=0.2, theta_uint8=True) == 1).all()
    assert (run("m3", [a, b], theta=0.2) == 0).all()


# ------------------------------------------------------------------------- oracle 2 (M5)
def test_m5_worked_example_pixel_at_200() -> None:
    emu = make_emulator("m5", {"theta": 12})
    f = px(200, 200, 200)
    state = emu.init_state(f)
    labels, refs = [], []
    for _ in range(4):
        img, state = emu.step(f, state)
        labels.append(int(img[0, 0]))
        refs.append(int(state.ref[0, 0]))
    assert labels == [1, 1, 0, 0]
    assert refs == [176, 200, 200, 200]


def test_m5_worked_example_pixel_at_60() -> None:
    emu = make_emulator("m5", {"theta": 12})
    f = px(60, 60, 60)
    state = emu.init_state(f)
    labels, refs = [], []
    for _ in range(4):
        img, state = emu.step(f, state)
        labels.append(int(img[0, 0]))
        refs.append(int(state.ref[0, 0]))
    assert labels == [-1, -1, 0, 0]
    assert refs == [80, 68, 68, 68]


@pytest.mark.parametrize("theta", [3, 3.9, 0, 1])
def test_m5_theta_below_4_raises(theta: float) -> None:
    with pytest.raises(EmulationError, match="theta >= 4"):
        make_emulator("m5", {"theta": theta})


def test_m5_theta_4_is_accepted_and_float_truncates() -> None:
    assert make_emulator("m5", {"theta": 4}).theta == 4  # type: ignore[attr-defined]
    assert make_emulator("m5", {"theta": 12.9}).theta == 12  # type: ignore[attr-defined]


def test_m5_warmup_and_first_frame_init() -> None:
    f = px(200, 200, 200)
    burst = run("m5", [f] * 4, theta=12)
    assert [int(i[0, 0]) for i in burst] == [1, 1, 0, 0]
    warm = run("m5", [f] * 4, theta=12, m5_warmup_frames=2)
    assert not warm.any()
    ff = run("m5", [f] * 4, theta=12, m5_ref_init="first_frame")
    assert not ff.any()


# ------------------------------------------------------------------------- all methods
def _warm(method: str) -> int:
    return 8 if method == "m5" else 0


@pytest.mark.parametrize("method", FRAME_METHODS)
def test_static_scene_gives_no_events(method: str, rng: np.random.Generator) -> None:
    f = rng.integers(0, 256, (12, 16, 3), dtype=np.uint8)
    imgs = run(method, [f] * 12, **({"m5_warmup_frames": 8} if method == "m5" else {}))
    assert not imgs[_warm(method) :].any()


@pytest.mark.parametrize("method", FRAME_METHODS)
def test_brightness_step_up_on_down_off(method: str) -> None:
    lo, hi = px(60, 60, 60), px(200, 200, 200)
    if method == "m5":
        # Converge on lo first (reference starts at 128), then step.
        imgs = run(method, [lo] * 6 + [hi, lo], theta=12)
        assert (imgs[6] == 1).all()
        assert (imgs[7] == -1).all()
        return
    imgs = run(method, [lo, hi, lo])
    assert (imgs[0] == 1).all()
    assert (imgs[1] == -1).all()


@pytest.mark.parametrize("method", FRAME_METHODS)
def test_record_off_and_off_as_on(method: str) -> None:
    lo, hi = px(60, 60, 60), px(200, 200, 200)
    seq = [lo] * 6 + [hi, lo] if method == "m5" else [lo, hi, lo]
    base = run(method, seq)
    dropped = run(method, seq, record_off=False)
    relabelled = run(method, seq, off_as_on=True)
    assert (base == -1).any()
    assert not (dropped == -1).any()
    assert np.array_equal(dropped, np.where(base < 0, 0, base))
    assert np.array_equal(relabelled, np.abs(base))


frame_pairs = st.integers(2, 5).flatmap(
    lambda n: st.tuples(st.integers(1, 9), st.integers(1, 11)).flatmap(
        lambda hw: st.lists(arrays(np.uint8, (hw[0], hw[1], 3)), min_size=n, max_size=n)
    )
)


def _config(method: str, theta: float | None, parity: bool) -> dict[str, object]:
    cfg: dict[str, object] = {}
    if theta is not None:
        cfg["theta"] = {"m3": theta / 100, "m4": theta / 100, "m5": max(theta, 4)}.get(
            method, theta
        )
    if parity and method in ("m1", "m2", "m3"):
        cfg["theta_uint8"] = True
    return cfg


@pytest.mark.parametrize("method", FRAME_METHODS)
@settings(max_examples=40, deadline=None)
@given(
    frames=frame_pairs,
    theta=st.one_of(st.none(), st.floats(0, 60, allow_nan=False)),
    parity=st.booleans(),
)
def test_fast_path_equals_numpy_reference(
    method: str, frames: list[np.ndarray], theta: float | None, parity: bool
) -> None:
    params = _config(method, theta, parity)
    fast = run(method, frames, **params)
    emu = make_emulator(method, params)
    ref = ref_impl.run(method, frames, emu.config)
    assert fast.dtype == np.int8
    assert set(np.unique(fast)) <= {-1, 0, 1}
    np.testing.assert_array_equal(fast, ref)


@pytest.mark.parametrize("method", ["m0", "m1", "m3", "m4"])
@settings(max_examples=30, deadline=None)
@given(frames=frame_pairs)
def test_polarity_flips_when_order_is_reversed(method: str, frames: list[np.ndarray]) -> None:
    a, b = frames[0], frames[1]
    fwd = run(method, [a, b])
    back = run(method, [b, a])
    np.testing.assert_array_equal(fwd, -back)


def test_m0_log_variant_and_m2_blur_reference(rng: np.random.Generator) -> None:
    fr = [rng.integers(0, 256, (20, 24, 3), dtype=np.uint8) for _ in range(4)]
    for method, cfg in (("m0", M0Config(log=True, theta=0.15)), ("m2", M2Config(theta=3))):
        np.testing.assert_array_equal(
            run(method, fr, **cfg.model_dump()), ref_impl.run(method, fr, cfg)
        )


@pytest.mark.parametrize("theta", [0.0, 0.05, 0.2, 0.6931471805599453, 1.0, 3.0])
def test_log_rule_fast_form_matches_exact_tables(theta: float) -> None:
    rule = LogRule(theta)
    p = np.repeat(np.arange(256, dtype=np.uint8), 256)
    c = np.tile(np.arange(256, dtype=np.uint8), 256)
    out = np.empty(p.size, np.int8)
    rule(c, p, 1, np.int8(1), np.int8(-1), out)
    d = np.log(c.astype(np.float64) + 10) - np.log(p.astype(np.float64) + 10)
    want = np.where(d > theta, 1, np.where(d < -theta, -1, 0))
    np.testing.assert_array_equal(out, want)


def test_m4_black_pixels_no_nan_and_events() -> None:
    black, grey = px(0, 0, 0), px(50, 50, 50)
    with np.errstate(all="raise"):
        imgs = run("m4", [black, grey, black, black])
    assert (imgs[0] == 1).all()
    assert (imgs[1] == -1).all()
    assert (imgs[2] == 0).all()


def test_registry_names_case_insensitive_and_unknown() -> None:
    assert {"m0", "m1", "m2", "m3", "m4", "m5", "dvs"} <= set(EMULATORS.names())
    assert EMULATORS.get("M1") is EMULATORS.get("m1")
    with pytest.raises(UnknownPluginError, match="m1"):
        make_emulator("m11")


def test_config_is_frozen_and_strict() -> None:
    with pytest.raises(ConfigError, match="thetta"):
        make_emulator("m1", {"thetta": 3})
    with pytest.raises(ConfigError, match="theta"):
        make_emulator("m1", {"theta": -1})
    emu = make_emulator("m1", overrides=["theta=45"])
    assert emu.config.theta == 45.0
    with pytest.raises(ValueError, match="frozen"):
        emu.config.theta = 3  # type: ignore[misc]
    assert isinstance(make_emulator("m3").config, M3Config)
    assert make_emulator("m3").config.theta == pytest.approx(0.20)
    assert make_emulator("m4").config.theta == pytest.approx(0.25)
    assert make_emulator("m5").config.theta == 12
    assert isinstance(make_emulator("m1", M1Config(theta=45)).config, M1Config)
    with pytest.raises(ConfigError, match="M1Config"):
        make_emulator("m1", M4Config())
    assert isinstance(make_emulator("m5").config, M5Config)


def test_bad_frames_raise() -> None:
    emu = make_emulator("m1")
    with pytest.raises(EmulationError, match="uint8"):
        emu.init_state(np.zeros((4, 4, 3), np.float32))
    st0 = emu.init_state(px(0, 0, 0))
    with pytest.raises(EmulationError, match="size changed"):
        emu.step(px(0, 0, 0, h=5), st0)


def test_step_does_not_mutate_state() -> None:
    emu = make_emulator("m5")
    f = px(200, 200, 200)
    s0 = emu.init_state(f)
    a, _ = emu.step(f, s0)
    b, _ = emu.step(f, s0)
    np.testing.assert_array_equal(a, b)
    assert int(s0.ref[0, 0]) == 128


def test_m4_exact_at_the_decision_boundary() -> None:
    # Equal integer luma, different channels: the float64 logs differ by rounding only, so the
    # ratio test is "near" and the kernel must fall back to the reference's own arithmetic.
    rng = np.random.default_rng(7)
    cur = rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)
    prev = cur[..., ::-1].copy()  # swaps R and B: same luma only where R == B, close elsewhere
    prev[::2] = cur[::2]
    for theta in (0.0, 1e-12, 0.25):
        cfg = M4Config(theta=theta)
        np.testing.assert_array_equal(
            run("m4", [prev, cur], theta=theta)[0], ref_impl.m4_pair(cur, prev, cfg)
        )
