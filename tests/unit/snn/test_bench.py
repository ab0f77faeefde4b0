"""``nrtool bench snn`` rows (structure and same-run spike agreement; no timing assertions)."""

from __future__ import annotations

import pytest


@pytest.mark.slow
@pytest.mark.torch
def test_bench_rows_have_the_required_keys_and_matching_spikes() -> None:
    from nrtool.snn.bench import run

    rows = run(quick=True)
    keys = {"backend", "batch", "density", "ms_per_presentation", "baseline_ms_per_presentation"}
    assert all(keys <= set(r) for r in rows)
    assert {(r["backend"], r["batch"], r["density"]) for r in rows} >= {
        ("numba", 1, 0.02),
        ("numba", 64, 0.02),
        ("torch", 64, 0.1),
    }
    assert all(r["spikes_match"] for r in rows)
    assert all(r["ms_per_presentation"] > 0 for r in rows)
    assert any("floor_ratio" in r for r in rows)
    # every number is measured: nothing is derived from a reference constant
    assert all(not k.startswith("speedup") for r in rows for k in r)
