import numpy as np
import pytest

from nrtool.metrics import bootstrap_ci, median_success, success_rate, wilson_interval


def test_wilson_known_values():
    lo, hi = wilson_interval(37, 40)
    # 37/40 = 92.5 %: Wilson 95 % interval ≈ [0.801, 0.974]
    assert lo == pytest.approx(0.8014, abs=1e-3)
    assert hi == pytest.approx(0.9742, abs=1e-3)
    assert wilson_interval(0, 30)[0] == 0.0
    assert wilson_interval(30, 30)[1] == pytest.approx(1.0)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError, match="k <= n"):
        wilson_interval(5, 3)


def test_success_rate():
    r = success_rate([1, 1, 0, 1])
    assert r["rate"] == 0.75
    assert r["k"] == 3
    assert r["n"] == 4
    assert r["lo"] < 0.75 < r["hi"]


def test_bootstrap_is_seeded_and_covers_mean(rng):
    x = rng.normal(1.0, 0.2, size=200)
    a = bootstrap_ci(x, np.random.default_rng(3), n_boot=500)
    b = bootstrap_ci(x, np.random.default_rng(3), n_boot=500)
    assert a == b
    est, lo, hi = a
    assert lo < est < hi
    assert lo < 1.0 < hi
    with pytest.raises(ValueError, match="at least one"):
        bootstrap_ci([], np.random.default_rng(0))


def test_median_success():
    assert median_success([0.95, 0.0, 0.475, 0.95, 0.925]) == pytest.approx(0.925)
