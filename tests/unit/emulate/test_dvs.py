"""The DVS pixel model: multiple events per crossing, timestamps, mismatch, noise, determinism."""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
import pytest

from nrtool.core import EventArray, FrameStream
from nrtool.emulate import emulate_events, make_emulator
from nrtool.emulate import reference as ref_impl
from nrtool.emulate.dvs import DVS_PRESETS, DvsConfig, DvsEmulator, lin_log_lut
from nrtool.errors import EmulationError
from nrtool.synthetic import brightness_steps, looming_box

CLEAN: dict[str, Any] = {
    "sigma_theta": 0.0,
    "cutoff_hz": 0.0,
    "leak_rate_hz": 0.0,
    "shot_noise_rate_hz": 0.0,
    "refractory_s": 0.0,
}


def steps(levels: list[int], fps: float = 30.0) -> FrameStream:
    return brightness_steps(levels, width=8, height=6, fps=fps)


def all_events(fs: FrameStream, seed: int = 0, **params: object) -> EventArray:
    parts = list(emulate_events(fs, "dvs", params, np.random.default_rng(seed)))
    return EventArray.concat(parts)


def test_lin_log_lut() -> None:
    lut = lin_log_lut(20.0)
    assert lut[0] == 0.0
    assert lut[20] == pytest.approx(math.log(20.0))
    assert lut[200] == pytest.approx(math.log(200.0))
    assert lut[10] == pytest.approx(10 * math.log(20.0) / 20.0)
    assert bool(np.all(np.diff(lut) > 0))


def test_several_events_per_crossing() -> None:
    # 50 → 200 DN is ln 4 = 1.386 → floor(1.386 / 0.2) = 6 ON events per pixel.
    ev = all_events(steps([50, 200]), **CLEAN)
    n_pix = 8 * 6
    assert len(ev) == 6 * n_pix
    assert ev.n_off == 0
    per_pixel = np.bincount(ev.y.astype(int) * 8 + ev.x, minlength=n_pix)
    assert (per_pixel == 6).all()
    # The reference moved by 6θ to ln 50 + 1.2; back down to 45 DN the residual is −1.305.
    back = all_events(steps([50, 200, 45]), **CLEAN)
    assert back.n_on == 6 * n_pix
    assert back.n_off == 6 * n_pix


def test_reference_memorised_at_last_event() -> None:
    # Three small steps of 0.1 ln each: no event at the first, one at the second (0.2 total).
    lv = [100, round(100 * math.exp(0.1)), round(100 * math.exp(0.21)), round(100 * math.exp(0.3))]
    ev = all_events(steps(lv), **CLEAN)
    t = np.asarray(steps(lv).t)
    assert len(ev.window(t[0] + 1, t[1] + 1)) == 0
    assert len(ev.window(t[1] + 1, t[2] + 1)) == 48
    assert len(ev.window(t[2] + 1, t[3] + 1)) == 0


def test_timestamps_within_interval_sorted_and_interpolated() -> None:
    fs = steps([50, 200, 200, 60])
    ev = all_events(fs, **CLEAN)
    t = np.asarray(fs.t)
    assert bool(np.all(np.diff(ev.t) >= 0))
    assert int(ev.t.min()) > int(t[0])
    for k in range(1, len(t)):
        w = ev.window(t[k - 1] + 1, t[k] + 1)
        assert int(w.t.min() if len(w) else t[k]) > t[k - 1]
    on = ev.window(t[0] + 1, t[1] + 1)
    # Linear crossing times of level k·θ on a residual rising 0 → ln 4: k·0.2/ln 4 of 33.3 ms.
    want = t[0] + np.floor(np.arange(1, 7) * 0.2 / math.log(4.0) * (t[1] - t[0]) + 0.5)
    assert set(on.t.tolist()) == set(want.astype(int).tolist())


@pytest.mark.parametrize("mode", ["uniform", "frame"])
def test_timestamp_policies(mode: str) -> None:
    fs = steps([50, 200])
    ev = all_events(fs, timestamps=mode, **CLEAN)
    t = np.asarray(fs.t)
    assert len(ev) == 6 * 48
    if mode == "frame":
        assert (ev.t == t[1]).all()
    else:
        assert sorted(set(ev.t.tolist())) == [t[0] + (t[1] - t[0]) * k // 6 for k in range(1, 7)]


def test_refractory_delays_events_and_keeps_order() -> None:
    fs = steps([50, 200, 200, 200])
    params = dict(CLEAN, refractory_s=0.01)  # 10 ms: only ~3 of the 6 events fit in 33 ms
    ev = all_events(fs, **params)
    t = np.asarray(fs.t)
    first = ev.window(t[0] + 1, t[1] + 1)
    assert 0 < len(first) < 6 * 48
    # Per pixel, consecutive events are at least 10 ms apart.
    pix = ev.y.astype(int) * 8 + ev.x
    for q in range(48):
        tq = ev.t[pix == q]
        assert bool(np.all(np.diff(tq) >= 10_000))
    # Pending events come out in the next intervals: all 6 eventually.
    assert len(ev) == 6 * 48


def test_threshold_mismatch_drawn_once_and_seeded() -> None:
    f = np.full((20, 30, 3), 90, np.uint8)
    a = DvsEmulator(DvsConfig(), np.random.default_rng(5))
    b = DvsEmulator(DvsConfig(), np.random.default_rng(5))
    sa, sb = a.init_state(f), b.init_state(f)
    np.testing.assert_array_equal(sa.th_on, sb.th_on)
    assert float(np.std(sa.th_on)) == pytest.approx(0.03, rel=0.3)
    assert float(sa.th_on.min()) >= 0.01
    # The thresholds stay fixed from frame to frame.
    _, _, s2 = a.step_events(f, sa, 33_333)
    assert s2.th_on is sa.th_on


def test_same_seed_identical_including_noise_different_seed_differs() -> None:
    fs = looming_box(48, 36, 12, noise_std=1.0)
    noisy: dict[str, Any] = dict(DVS_PRESETS["noisy"])
    a = all_events(fs, seed=3, **noisy)
    b = all_events(fs, seed=3, **noisy)
    c = all_events(fs, seed=4, **noisy)
    assert a.equals(b)
    assert not a.equals(c)
    # Replaying one emulator (init_state restarts its generator) is identical too.
    emu = make_emulator("dvs", noisy, np.random.default_rng(9))
    one = EventArray.concat(list(emulate_events(fs, emu)))
    two = EventArray.concat(list(emulate_events(fs, emu)))
    assert one.equals(two)


def test_shot_and_leak_noise_on_static_scene() -> None:
    f = np.full((40, 50, 3), 120, np.uint8)
    n = 30
    fs = FrameStream(np.stack([f] * n), np.arange(n, dtype=np.int64) * 33_333, "bgr")
    quiet = all_events(fs, seed=1, **CLEAN)
    assert len(quiet) == 0
    shot = all_events(fs, seed=1, **dict(CLEAN, shot_noise_rate_hz=20.0))
    assert shot.n_on > 0
    assert shot.n_off > 0
    # Expected ≈ rate · duration · pixels · ((f − 1)·I + 1) with I = 140/275.
    inten = (120 + 20) / 275
    expect = 20.0 * (n - 1) * 33_333e-6 * 2000 * ((0.25 - 1) * inten + 1)
    assert len(shot) == pytest.approx(expect, rel=0.25)
    leak = all_events(fs, seed=1, **dict(CLEAN, leak_rate_hz=5.0))
    assert leak.n_on > 0
    assert leak.n_off == 0  # leak moves the reference down: ON events only


def test_fast_kernel_equals_numpy_reference() -> None:
    fs = looming_box(40, 30, 8, noise_std=3.0)
    cfg = dict(CLEAN, sigma_theta=0.03)
    emu = make_emulator("dvs", cfg, np.random.default_rng(2))
    st = emu.init_state(fs.frames[0], int(fs.t[0]))
    lut = lin_log_lut()
    base, lp = st.base.reshape(-1), st.lp.reshape(-1)
    for k in range(1, len(fs)):
        _, ev, st2 = emu.step_events(fs.frames[k], st, int(fs.t[k]))  # type: ignore[attr-defined]
        lum = lut[cv2.cvtColor(np.ascontiguousarray(fs.frames[k]), cv2.COLOR_BGR2GRAY)].reshape(-1)
        t, idx, pol, shift = ref_impl.dvs_clean_interval(
            lp - base,
            lum - base,
            st.th_on.reshape(-1),
            st.th_off.reshape(-1),
            int(fs.t[k - 1]),
            int(fs.t[k]),
        )
        np.testing.assert_array_equal(ev.t, t)
        np.testing.assert_array_equal(ev.x, idx % 40)
        np.testing.assert_array_equal(ev.y, idx // 40)
        np.testing.assert_array_equal(ev.p, (pol > 0).astype(np.uint8))
        base, lp = base + shift, lum
        np.testing.assert_array_equal(st2.base.reshape(-1), base)
        st = st2


def test_event_image_is_on_wins_of_interval_events() -> None:
    fs = looming_box(40, 30, 6)
    emu = make_emulator("dvs", CLEAN, np.random.default_rng(0))
    st = emu.init_state(fs.frames[0], 0)
    for k in range(1, len(fs)):
        img, ev, st = emu.step_events(fs.frames[k], st, int(fs.t[k]))  # type: ignore[attr-defined]
        from nrtool.transforms import events_to_image

        np.testing.assert_array_equal(img, events_to_image(ev))


def test_time_going_backwards_raises() -> None:
    emu = make_emulator("dvs", CLEAN, np.random.default_rng(0))
    f = np.full((4, 4, 3), 100, np.uint8)
    st = emu.init_state(f, 1000)
    with pytest.raises(EmulationError, match="earlier"):
        emu.step(f, st, 500)


def test_record_off_and_off_as_on() -> None:
    fs = steps([200, 50])
    assert all_events(fs, **CLEAN).n_off == 6 * 48
    assert len(all_events(fs, record_off=False, **CLEAN)) == 0
    relab = all_events(fs, off_as_on=True, **CLEAN)
    assert relab.n_on == 6 * 48
