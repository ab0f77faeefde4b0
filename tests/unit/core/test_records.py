"""SpikeRecord: the numpy container passed snn → decode."""

from __future__ import annotations

import numpy as np
import pytest

from nrtool.core.records import SpikeRecord


def test_spike_record_is_read_only_and_validated() -> None:
    out = np.zeros((20, 1, 13, 18), bool)
    out[3, 0, 2, 5] = True
    rec = SpikeRecord(0, 1.0, 20.0, out, ("input", "l1", "l2"), np.array([5, 2, 1]))
    assert rec.n_steps == 20
    assert rec.output_shape == (13, 18)
    assert rec.output_counts()[2, 5] == 1
    assert rec.output_counts().sum() == 1
    with pytest.raises(ValueError, match="read-only"):
        rec.output[0, 0, 0, 0] = True
    assert out.flags.writeable  # the caller's array is untouched
    with pytest.raises(ValueError, match="bool"):
        SpikeRecord(0, 1.0, 20.0, out.astype(np.uint8), ("input",), np.array([0]))
    with pytest.raises(ValueError, match="one entry per layer"):
        SpikeRecord(0, 1.0, 20.0, out, ("input", "l1"), np.array([0]))
