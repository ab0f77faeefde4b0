"""The event-driven kernel's computed fan-out (:func:`nrtool.snn.kernels.connection_geometry`)."""

from __future__ import annotations

import numpy as np
import pytest

from nrtool.snn.kernels import GEO_FIELDS, connection_geometry, fanout_tables


@pytest.mark.parametrize(
    ("in_shape", "out_shape", "k", "s"),
    [
        ((1, 120, 160), (1, 29, 39), 8, 4),  # the paper's layer 1
        ((1, 29, 39), (1, 13, 18), 4, 2),  # layer 2
        ((2, 11, 14), (3, 3, 4), 5, 3),  # channels, a kernel that does not tile the input
        ((1, 6, 7), (1, 6, 7), 1, 1),
    ],
)
def test_target_ranges_reproduce_the_synapse_table(
    in_shape: tuple[int, int, int], out_shape: tuple[int, int, int], k: int, s: int
) -> None:
    rng = np.random.default_rng(0)
    w = rng.random((out_shape[0], in_shape[0], k, k)).astype(np.float32)
    geo, ranges = connection_geometry([(in_shape, out_shape, k, s)])
    g = dict(zip(GEO_FIELDS, geo[0].tolist(), strict=True))
    ptr, tgt, wt = fanout_tables(in_shape, out_shape, w, s)
    ci, hi, wi = in_shape
    co, ho, wo = out_shape
    wf = w.ravel()
    for src in range(ci * hi * wi):
        c, rem = divmod(src, hi * wi)
        y, x = divmod(rem, wi)
        i0, i1 = ranges[g["rows_off"] + y], ranges[g["rows_off"] + hi + y]
        j0, j1 = ranges[g["cols_off"] + x], ranges[g["cols_off"] + wi + x]
        got = {
            ((o * ho + i) * wo + j, float(wf[((o * ci + c) * k + y - s * i) * k + x - s * j]))
            for o in range(co)
            for i in range(i0, i1)
            for j in range(j0, j1)
        }
        want = {
            (int(t), float(v))
            for t, v in zip(tgt[ptr[src] : ptr[src + 1]], wt[ptr[src] : ptr[src + 1]], strict=True)
        }
        assert got == want, src
