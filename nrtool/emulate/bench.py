"""``nrtool bench emulate``: per-frame time of every method vs a plain numpy implementation.

Inputs: 640×480 frames emulated at 640×480 and OR-pooled to 160×120 (the resize is inside the
timing, as the SNN node needs it), and 346×260 (DAVIS346) frames kept at their size. The frames
are the looming-box stimulus with sensor noise, so every method has events to write.

The fast path is what :func:`nrtool.emulate.emulate` runs: M0–M5 emulate and OR-pool in one
fused pass (``step_pooled``); the DVS model steps and then pools. Both paths run in the same
process, single-threaded (``cv2.setNumThreads(1)``; the numba kernels are serial), on the same
frames; the fast path is warmed up first so that compilation (or loading numba's cache) is not
measured. The baseline is :mod:`nrtool.emulate.reference`
(int16 differences, ``np.log`` on whole frames, boolean masks) plus
:func:`nrtool.transforms.event_image.resize_event_image`; every event image of both paths is
compared and the row reports ``equal``. Times are medians over the frames (100 per row; 10 with
``--quick``). Goals: M0–M4 ≤ 0.5 ms per 640×480 frame, M5 ≤ 1 ms (the paper's emulator: 25 ms
per iteration). The DVS row runs its noise-free, refractory-free configuration, the one with an
exact numpy counterpart.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.geometry import SensorGeometry
from nrtool.emulate import reference as ref_impl
from nrtool.emulate.base import EmulatorConfig
from nrtool.emulate.pipeline import make_emulator, pooled_factors, resize_image
from nrtool.synthetic import looming_box
from nrtool.transforms.event_image import events_to_image, resize_event_image

__all__ = ["GOALS_MS", "run"]

#: Per-frame goals at 640×480 input, ms.
GOALS_MS = {"m0": 0.5, "m1": 0.5, "m2": 0.5, "m3": 0.5, "m4": 0.5, "m5": 1.0}

_INPUTS: tuple[tuple[str, tuple[int, int], tuple[int, int] | None], ...] = (
    ("640x480->160x120", (480, 640), (120, 160)),
    ("346x260", (260, 346), None),
)

_DVS_CLEAN = {
    "cutoff_hz": 0.0,
    "leak_rate_hz": 0.0,
    "shot_noise_rate_hz": 0.0,
    "refractory_s": 0.0,
}


def _frames(hw: tuple[int, int], n: int) -> tuple[list[NDArray[np.uint8]], NDArray[np.int64]]:
    fs = looming_box(hw[1], hw[0], n, 30.0, seed=1, noise_std=2.0)
    return [np.ascontiguousarray(f) for f in fs.frames], np.asarray(fs.t)


def _median_ms(times: list[float]) -> float:
    return float(np.median(times) * 1e3)


def _bench_method(
    method: str, frames: list[NDArray[np.uint8]], t: NDArray[np.int64], out: tuple[int, int] | None
) -> tuple[float, float, bool, int]:
    params: dict[str, Any] = _DVS_CLEAN if method == "dvs" else {}
    emu = make_emulator(method, params, np.random.default_rng(0))
    cfg: EmulatorConfig = emu.config

    # The pipeline's own choice: fused "emulate + OR-pool" where it applies (M0–M5).
    h, w = frames[0].shape[:2]
    fused = pooled_factors(emu, (h, w), out or (h, w), 0, "max")

    def fast_step(k: int, st: Any) -> tuple[NDArray[np.int8], Any]:
        if fused is not None:
            return emu.step_pooled(frames[k], st, fused, int(t[k]))  # type: ignore[attr-defined,no-any-return]
        img, st = emu.step(frames[k], st, int(t[k]))
        return (resize_image(img, out) if out is not None else img), st

    def post_base(img: NDArray[np.int8]) -> NDArray[np.int8]:
        return resize_event_image(img, out) if out is not None else img

    # Warm-up on the first frames: numba compilation / cache loading is not measured.
    st = emu.init_state(frames[0], int(t[0]))
    for k in (1, 2):
        _, st = fast_step(k, st)

    fast_imgs: list[NDArray[np.int8]] = []
    fast_t: list[float] = []
    first = 0 if emu.emits_first else 1
    state = emu.init_state(frames[0], int(t[0]))
    dvs_state0 = state
    for k in range(first, len(frames)):
        t0 = time.perf_counter()
        img, state = fast_step(k, state)
        fast_t.append(time.perf_counter() - t0)
        fast_imgs.append(img)

    base_imgs: list[NDArray[np.int8]] = []
    base_t: list[float] = []
    step = _baseline_step(method, frames, t, cfg, dvs_state0)
    for k in range(first, len(frames)):
        t0 = time.perf_counter()
        img = post_base(step(k))
        base_t.append(time.perf_counter() - t0)
        base_imgs.append(img)
    equal = all(np.array_equal(a, b) for a, b in zip(fast_imgs, base_imgs, strict=True))
    n_ev = int(sum(np.count_nonzero(a) for a in fast_imgs))
    return _median_ms(fast_t), _median_ms(base_t), equal, n_ev


def _baseline_step(
    method: str,
    frames: list[NDArray[np.uint8]],
    t: NDArray[np.int64],
    cfg: EmulatorConfig,
    dvs_state: Any,
) -> Callable[[int], NDArray[np.int8]]:
    if method == "m5":
        ref = {"r": np.full(frames[0].shape[:2], 128, np.int16)}
        from nrtool.emulate.pydvs import M5Config

        m5cfg = cfg if isinstance(cfg, M5Config) else M5Config()

        def m5(k: int) -> NDArray[np.int8]:
            img, ref["r"] = ref_impl.m5_step(frames[k], ref["r"], m5cfg)
            return img

        return m5
    if method == "dvs":
        from nrtool.emulate.dvs import lin_log_lut

        lut = lin_log_lut()
        h, w = frames[0].shape[:2]
        st = {"lp": dvs_state.lp.reshape(-1), "base": dvs_state.base.reshape(-1)}
        th_on, th_off = dvs_state.th_on.reshape(-1), dvs_state.th_off.reshape(-1)

        def dvs(k: int) -> NDArray[np.int8]:
            lum = lut[cv2.cvtColor(frames[k], cv2.COLOR_BGR2GRAY)].reshape(-1)  # type: ignore[index]
            d0 = st["lp"] - st["base"]
            d1 = lum - st["base"]
            tt, idx, pol, shift = ref_impl.dvs_clean_interval(
                d0, d1, th_on, th_off, int(t[k - 1]), int(t[k])
            )
            st["lp"], st["base"] = lum, st["base"] + shift
            ev = EventArray.from_arrays(idx % w, idx // w, tt, pol > 0, SensorGeometry(w, h))
            return events_to_image(ev)

        return dvs
    pairs: dict[str, Callable[[Any, Any, Any], NDArray[np.int8]]] = {
        "m0": ref_impl.m0_pair,
        "m1": ref_impl.m1_pair,
        "m2": ref_impl.m2_pair,
        "m3": ref_impl.m3_pair,
        "m4": ref_impl.m4_pair,
    }
    fn = pairs[method]
    return lambda k: fn(frames[k], frames[k - 1], cfg)


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Time every method on both inputs; one row per (method, input)."""
    cv2.setNumThreads(1)
    try:
        import numba

        numba.set_num_threads(1)
    except (ImportError, ValueError):  # pragma: no cover - serial kernels either way
        pass
    n = 11 if quick else 101
    rows: list[dict[str, Any]] = []
    for label, hw, out in _INPUTS:
        frames, t = _frames(hw, n)
        for method in ("m0", "m1", "m2", "m3", "m4", "m5", "dvs"):
            ms, base_ms, equal, n_ev = _bench_method(method, frames, t, out)
            goal = GOALS_MS.get(method) if label.startswith("640x480") else None
            rows.append(
                {
                    "method": method,
                    "input": label,
                    "frames": n - 1,
                    "ms_per_frame": round(ms, 4),
                    "baseline_ms_per_frame": round(base_ms, 4),
                    "ratio": round(base_ms / ms, 1) if ms > 0 else None,
                    "goal_ms": goal,
                    "meets_goal": None if goal is None else bool(ms <= goal),
                    "equal": equal,
                    "event_pixels": n_ev,
                }
            )
    return rows
