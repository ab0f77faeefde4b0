"""``nrtool bench emulate``: per-frame time of every method vs a plain numpy implementation.

Inputs: 640×480 frames emulated at 640×480 and OR-pooled to 160×120 (the resize is inside the
timing, as the SNN node needs it), and 346×260 (DAVIS346) frames kept at their size. The frames
are the looming-box stimulus with sensor noise, so every method has events to write.

Every registered method has a row (:func:`nrtool.emulate.method_names`: the built-ins, then
plugins), run with its declared ``bench_defaults``. The fast path is what
:func:`nrtool.emulate.emulate` runs: methods with a fused step (``PooledEmulator``, M0–M5)
emulate and OR-pool in one pass; the others (the DVS model) step and then pool. Both paths run
in the same process, single-threaded (``cv2.setNumThreads(1)``; the numba kernels are serial),
on the same frames; the fast path is warmed up first so that compilation (or loading numba's
cache) is not measured. The baseline is the method's declared ``reference``
(:mod:`nrtool.emulate.reference`: int16 differences, ``np.log`` on whole frames, boolean masks)
plus :func:`nrtool.transforms.event_image.resize_event_image`; every event image of both paths
is compared and the row reports ``equal`` (None, with no baseline time, for a method that
declares no reference). Times are medians over the frames (100 per row; 10 with ``--quick``).
Goals (``bench_goal_ms``, 640×480 rows only): M0–M4 ≤ 0.5 ms per frame, M5 ≤ 1 ms (the paper's
emulator: 25 ms per iteration). The DVS row runs its noise-free, refractory-free configuration,
the one with an exact numpy counterpart.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from nrtool.core.timing import timed
from nrtool.emulate.base import PooledEmulator, ReferenceStep
from nrtool.emulate.pipeline import make_emulator, pooled_factors, resize_image
from nrtool.emulate.registry import emulator_class, method_names
from nrtool.synthetic import looming_box
from nrtool.transforms.event_image import resize_event_image

__all__ = ["run"]

_INPUTS: tuple[tuple[str, tuple[int, int], tuple[int, int] | None], ...] = (
    ("640x480->160x120", (480, 640), (120, 160)),
    ("346x260", (260, 346), None),
)


def _frames(hw: tuple[int, int], n: int) -> tuple[list[NDArray[np.uint8]], NDArray[np.int64]]:
    fs = looming_box(hw[1], hw[0], n, 30.0, seed=1, noise_std=2.0)
    return [np.ascontiguousarray(f) for f in fs.frames], np.asarray(fs.t)


def _median_ms(times: list[float]) -> float:
    return float(np.median(times) * 1e3)


def _reference_image(
    step: ReferenceStep,
    post: Callable[[NDArray[np.int8]], NDArray[np.int8]],
    frame: NDArray[np.uint8],
    t_us: int,
) -> NDArray[np.int8]:
    """One step of the plain-numpy reference, pooled like the fast path (timed as one unit)."""
    return post(step(frame, t_us))


def _bench_method(
    method: str, frames: list[NDArray[np.uint8]], t: NDArray[np.int64], out: tuple[int, int] | None
) -> tuple[float, float | None, bool | None, int]:
    caps = emulator_class(method).capabilities
    emu = make_emulator(method, dict(caps.bench_defaults), np.random.default_rng(0))

    # The pipeline's own choice: fused "emulate + OR-pool" where it applies (M0–M5).
    h, w = frames[0].shape[:2]
    fused = pooled_factors(emu, (h, w), out or (h, w), 0, "max")
    pooled = emu if isinstance(emu, PooledEmulator) else None

    def fast_step(k: int, st: Any) -> tuple[NDArray[np.int8], Any]:
        if fused is not None and pooled is not None:
            return pooled.step_pooled(frames[k], st, fused, int(t[k]))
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
    state0 = state
    for k in range(first, len(frames)):
        dt, (img, state) = timed(partial(fast_step, k, state))
        fast_t.append(dt)
        fast_imgs.append(img)
    n_ev = int(sum(np.count_nonzero(a) for a in fast_imgs))
    if caps.reference is None:
        return _median_ms(fast_t), None, None, n_ev

    base_imgs: list[NDArray[np.int8]] = []
    base_t: list[float] = []
    step: ReferenceStep = caps.reference(emu.config, frames[0], int(t[0]), state0)
    for k in range(first, len(frames)):
        dt, img = timed(partial(_reference_image, step, post_base, frames[k], int(t[k])))
        base_t.append(dt)
        base_imgs.append(img)
    equal = all(np.array_equal(a, b) for a, b in zip(fast_imgs, base_imgs, strict=True))
    return _median_ms(fast_t), _median_ms(base_t), equal, n_ev


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Time every registered method on both inputs; one row per (method, input)."""
    cv2.setNumThreads(1)
    try:
        import numba

        numba.set_num_threads(1)
    except (ImportError, ValueError):  # pragma: no cover - serial kernels either way
        pass
    n = 11 if quick else 101
    methods = method_names()
    rows: list[dict[str, Any]] = []
    for label, hw, out in _INPUTS:
        frames, t = _frames(hw, n)
        for method in methods:
            ms, base_ms, equal, n_ev = _bench_method(method, frames, t, out)
            goal = emulator_class(method).capabilities.bench_goal_ms
            goal = goal if label.startswith("640x480") else None
            rows.append(
                {
                    "method": method,
                    "input": label,
                    "frames": n - 1,
                    "ms_per_frame": round(ms, 4),
                    "baseline_ms_per_frame": None if base_ms is None else round(base_ms, 4),
                    "ratio": round(base_ms / ms, 1) if base_ms is not None and ms > 0 else None,
                    "goal_ms": goal,
                    "meets_goal": None if goal is None else bool(ms <= goal),
                    "equal": equal,
                    "event_pixels": n_ev,
                }
            )
    return rows
