"""First-spike times against a plain-loop reference (spec §7), including the edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nrtool.decode.fst import activation_map, first_spike_times


def _reference(raster: np.ndarray, dt_ms: float) -> np.ndarray:
    r = raster if raster.ndim == 4 else raster[:, None]
    t_, _, h, w = r.shape
    out = np.full((h, w), np.inf, np.float32)
    for i in range(h):
        for j in range(w):
            for t in range(t_):
                if r[t, :, i, j].any():
                    out[i, j] = np.float32((t + 1) * dt_ms)
                    break
    return out


@pytest.mark.parametrize("dt_ms", [1.0, 0.5, 0.1, 2.5])
def test_matches_the_reference(dt_ms: float) -> None:
    rng = np.random.default_rng(7)
    for shape in [(20, 1, 13, 18), (20, 3, 5, 4), (7, 13, 18), (1, 1, 2, 2), (33, 2, 1, 9)]:
        raster = rng.random(shape) < 0.05
        raster[..., 0] = False  # some columns always silent
        got = first_spike_times(raster, dt_ms)
        want = _reference(raster, dt_ms)
        assert got.dtype == np.float32
        assert got.shape == want.shape
        assert np.array_equal(got, want)
        assert np.isinf(got[..., 0]).all()


def test_outputs_are_fresh_writable_arrays() -> None:
    raster = np.zeros((20, 1, 2, 3), bool)
    raster[4, 0, 1, 2] = True
    a = first_spike_times(raster, 1.0)
    a[...] = 0.0  # the cached lookup table behind it is not touched
    b = first_spike_times(raster, 1.0)
    assert b[1, 2] == 5.0
    assert np.isinf(b[0, 0])


def test_read_only_and_uint8_rasters() -> None:
    raster = np.zeros((20, 1, 2, 2), np.uint8)
    raster[19, 0, 0, 0] = 1
    raster.flags.writeable = False
    fst = first_spike_times(raster, 1.0)
    assert fst[0, 0] == 20.0
    assert activation_map(fst, 20.0, 1.0)[0, 0] == pytest.approx(0.05)
    assert not math.isfinite(float(fst[1, 1]))


def test_bad_shape() -> None:
    with pytest.raises(ValueError, match="raster"):
        first_spike_times(np.zeros((20, 4), bool), 1.0)
