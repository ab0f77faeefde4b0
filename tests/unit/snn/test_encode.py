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


def _reference_trains(rates: np.ndarray, n_steps: int, dt_ms: float, seed: int) -> np.ndarray:
    """The trains of the module docstring drawn with plain Python: inverse-CDF Poisson intervals
    from the same SplitMix64 stream, pixel by pixel in C order (an independent oracle of the
    kernel's table, guide and skip logic)."""
    import math

    mask = (1 << 64) - 1
    state = seed
    out = np.zeros((n_steps, *rates.shape), bool)
    flat = rates.reshape(rates.shape[0], -1)
    dense = out.reshape(n_steps, rates.shape[0], -1)
    for b in range(flat.shape[0]):
        for i in np.flatnonzero(flat[b]):
            lam = 1000.0 / (float(flat[b, i]) * dt_ms)
            cdf, acc = [], 0.0
            for k in range(n_steps + 1):
                acc += math.exp(-lam + k * math.log(lam) - math.lgamma(k + 1.0))
                cdf.append(min(acc, 1.0))
            t = -1
            while True:
                state = (state + 0x9E3779B97F4A7C15) & mask
                z = state
                z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
                z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
                z ^= z >> 31
                u = (z >> 11) * (1.0 / 9007199254740992.0)
                k = next((k for k, c in enumerate(cdf) if u < c), n_steps + 1)
                if k > n_steps:
                    break
                t += max(k, 1)
                if t >= n_steps:
                    break
                dense[t, b, i] = True
    return out


def test_trains_match_an_independent_reference_of_the_algorithm() -> None:
    # Fixed generator state → fixed trains: the kernel may be optimised, the trains may not move.
    rng = np.random.default_rng(8)
    rates = np.zeros((2, 1, 9, 13), np.float32)
    rates[rng.random(rates.shape) < 0.3] = 100.0
    rates[rng.random(rates.shape) < 0.1] = 50.0
    rates[0, 0, 4, 5] = 7.5
    seed = int(np.random.default_rng(3).integers(0, 2**63, dtype=np.int64))
    tr = encode(rates, 20, 1.0, np.random.default_rng(3))
    ref = _reference_trains(rates, 20, 1.0, seed)
    assert ref.sum() > 20
    assert np.array_equal(tr.dense(), ref)


def test_encode_images_equals_encode_of_the_rate_map(rng: np.random.Generator) -> None:
    from nrtool.snn import encode_images
    from nrtool.transforms.event_image import rate_map

    for shape, r_on, r_off, mode in [
        ((3, 17, 23), 100.0, 50.0, "bindsnet"),  # widths not a multiple of 8
        ((1, 120, 160), 100.0, 50.0, "bindsnet"),
        ((2, 8, 8), 30.0, 0.0, "bernoulli"),  # a zero OFF rate never spikes
    ]:
        imgs = rng.integers(-2, 3, size=shape).astype(np.int8)
        imgs[rng.random(shape) < 0.7] = 0
        rates = np.stack([rate_map(im, r_on, r_off) for im in imgs])
        a = encode(rates, 20, 1.0, np.random.default_rng(9), mode)  # type: ignore[arg-type]
        b, n_active = encode_images(imgs, r_on, r_off, 20, 1.0, np.random.default_rng(9), mode)  # type: ignore[arg-type]
        assert np.array_equal(a.ptr, b.ptr)
        assert np.array_equal(a.idx, b.idx)
        assert a.shape == b.shape
        assert a.batch == b.batch
        assert np.array_equal(n_active, np.count_nonzero(imgs.reshape(shape[0], -1), axis=1))
    with pytest.raises(ValueError, match="int8"):
        encode_images(np.zeros((4, 4), np.int16), 100.0, 50.0, 20, 1.0, rng)
    with pytest.raises(ValueError, match="non-negative"):
        encode_images(np.ones((4, 4), np.int8), np.inf, 50.0, 20, 1.0, rng)


def test_negative_zero_and_more_rates_than_cached_tables(rng: np.random.Generator) -> None:
    # −0.0 is an inactive pixel; more distinct rates than the table cache still draw correctly.
    rates = np.full((1, 1, 5, 8), -0.0, np.float32)
    rates.reshape(-1)[::2] = 7.0 * np.arange(1, 21, dtype=np.float32)
    seed = int(np.random.default_rng(1).integers(0, 2**63, dtype=np.int64))
    tr = encode(rates, 20, 1.0, np.random.default_rng(1))
    ref = _reference_trains(np.where(rates == 0, 0, rates).astype(np.float32), 20, 1.0, seed)
    assert np.array_equal(tr.dense(), ref)
