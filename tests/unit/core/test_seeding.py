from __future__ import annotations

import numpy as np

from nrtool.core import derive_seed, make_rng, stage_rng


def test_same_seed_same_stream_and_stages_independent() -> None:
    a = stage_rng(3, "emulate").random(5)
    b = stage_rng(3, "emulate").random(5)
    c = stage_rng(3, "snn").random(5)
    d = stage_rng(4, "emulate").random(5)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert not np.array_equal(a, d)
    # stable across processes: a fixed value guards against accidental changes of derivation
    assert derive_seed(1, "snn", 0) == 7212164014226209369
    assert 0 <= derive_seed(1, "snn") < 2**63
    assert np.array_equal(make_rng(7).integers(0, 100, 4), make_rng(7).integers(0, 100, 4))
