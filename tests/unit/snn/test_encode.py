"""Poisson encoding (spec §5) and the §13 oracle 6."""

from __future__ import annotations

import numpy as np
import pytest

from nrtool.snn import SaturationWarning, encode, trains_from_dense


def _counts(rate: float, n: int, rng: np.random.Generator, mode: str = "bindsnet") -> np.ndarray:
    tr = encode(np.full((1, 1, n), rate, np.float32), 20, 1.0, rng, mode)  # type: ignore[arg-type]
    d = tr.dense()
    assert d.shape == (20, 1, 1, 1, n)
    return np.asarray(d.reshape(20, n).sum(axis=0))


def test_zero_rate_never_spikes(rng: np.random.Generator) -> None:
    tr = encode(np.zeros((1, 120, 160), np.float32), 20, 1.0, rng)
    assert tr.n_spikes == 0
    assert tr.ptr.shape == (21,)


def test_at_most_one_spike_per_step_and_silent_fractions(rng: np.random.Generator) -> None:
    c100 = _counts(100.0, 40_000, rng)
    c50 = _counts(50.0, 40_000, rng)
    assert c100.max() <= 20
    # BindsNET interval generator: P(silent) ≈ 0.16 % at 100 Hz (< 1 %), ≈ 44 % at 50 Hz.
    assert np.mean(c100 == 0) < 0.01
    assert 0.40 <= np.mean(c50 == 0) <= 0.48
    # More regular than Poisson: mean counts ≈ 1.6 and ≈ 0.55 (a Poisson process: 2.0, 1.0).
    assert np.mean(c100) == pytest.approx(1.59, abs=0.03)
    assert np.mean(c50) == pytest.approx(0.56, abs=0.03)
    assert np.var(c100) / np.mean(c100) < 1.0


def test_matches_the_bindsnet_algorithm_in_distribution(rng: np.random.Generator) -> None:
    # Reference: T + 1 Poisson(λ) intervals, zeros → 1, spikes at cumsum − 1 < T (spec §5).
    lam = 10.0
    iv = rng.poisson(lam, size=(40_000, 21))
    iv[iv == 0] = 1
    ref = (np.cumsum(iv, axis=1) - 1 < 20).sum(axis=1)
    ours = _counts(100.0, 40_000, rng)
    for k in range(4):
        assert np.mean(ours == k) == pytest.approx(np.mean(ref == k), abs=0.012)


def test_first_spike_step_is_i1_minus_one(rng: np.random.Generator) -> None:
    d = encode(np.full((1, 1, 20_000), 100.0, np.float32), 20, 1.0, rng).dense().reshape(20, -1)
    first = np.argmax(d, axis=0)[d.any(axis=0)]
    # P(I₁ − 1 = 0) = P(Poisson(10) ≤ 1) = 11 e^{−10} ≈ 5e−4: step 0 is rare, steps ~9 common.
    assert np.mean(first == 0) < 0.003
    assert 7 <= np.median(first) <= 10


def test_bernoulli_mode(rng: np.random.Generator) -> None:
    c = _counts(100.0, 40_000, rng, "bernoulli")
    assert np.mean(c) == pytest.approx(2.0, abs=0.03)  # p = 0.1 per step
    assert np.mean(c == 0) == pytest.approx(0.9**20, abs=0.01)


def test_saturation_warns_and_spikes_every_step(rng: np.random.Generator) -> None:
    with pytest.warns(SaturationWarning, match="saturates"):
        tr = encode(np.full((1, 2, 2), 1000.0, np.float32), 20, 1.0, rng, "bernoulli")
    assert tr.dense().all()


def test_deterministic_per_seed() -> None:
    r = np.zeros((1, 120, 160), np.float32)
    r[0, 30:60, 40:90] = 100.0
    r[0, 70:80, :] = 50.0
    a = encode(r, 20, 1.0, np.random.default_rng(5))
    b = encode(r, 20, 1.0, np.random.default_rng(5))
    c = encode(r, 20, 1.0, np.random.default_rng(6))
    assert np.array_equal(a.idx, b.idx)
    assert np.array_equal(a.ptr, b.ptr)
    assert not np.array_equal(a.dense(), c.dense())


def test_batch_and_csr_round_trip(rng: np.random.Generator) -> None:
    r = (rng.random((3, 1, 10, 12)) < 0.3).astype(np.float32) * 100
    tr = encode(r, 20, 1.0, rng)
    assert tr.batch == 3
    assert tr.shape == (1, 10, 12)
    back = trains_from_dense(tr.dense())
    assert np.array_equal(back.ptr, tr.ptr)
    assert np.array_equal(back.idx, tr.idx)
    # Only active pixels ever spike.
    assert not tr.dense()[:, r == 0].any()


def test_bad_rates_are_rejected(rng: np.random.Generator) -> None:
    with pytest.raises(ValueError, match="non-negative"):
        encode(np.full((1, 2, 2), -1.0, np.float32), 20, 1.0, rng)
    with pytest.raises(ValueError, match="non-negative"):
        encode(np.full((1, 2, 2), np.nan, np.float32), 20, 1.0, rng)
    with pytest.raises(ValueError, match="shape"):
        encode(np.zeros(4, np.float32), 20, 1.0, rng)
