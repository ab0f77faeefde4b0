"""``nrtool bench emulate`` rows: shape, same-run baseline, and fast == baseline."""

from __future__ import annotations

import pytest

from nrtool.emulate import bench


def test_rows_on_small_inputs(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(
        bench, "_INPUTS", (("64x48->16x12", (48, 64), (12, 16)), ("35x26", (26, 35), None))
    )
    rows = bench.run(quick=True)
    assert len(rows) == 2 * 7
    for r in rows:
        assert {"method", "input", "ms_per_frame", "baseline_ms_per_frame", "ratio"} <= set(r)
        assert r["ms_per_frame"] > 0
        assert r["baseline_ms_per_frame"] > 0
        assert r["equal"] is True, r
    assert {r["method"] for r in rows} == {"m0", "m1", "m2", "m3", "m4", "m5", "dvs"}


@pytest.mark.slow
def test_quick_run_full_size() -> None:
    rows = bench.run(quick=True)
    assert all(r["equal"] for r in rows)
    assert {r["input"] for r in rows} == {"640x480->160x120", "346x260"}
