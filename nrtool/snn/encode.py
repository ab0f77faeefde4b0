"""Stage S: rate maps → input spike trains (``algorithms.md`` §5).

``poisson_mode = "bindsnet"`` (default) reproduces BindsNET's ``poisson()``: for a pixel of rate
ρ > 0 the mean inter-spike interval in steps is ``λ = 1000/(ρ·dt)``; i.i.d. intervals
``I_k ~ Poisson(λ)`` with zeros replaced by 1 are accumulated and a spike is placed at step
``cumsum − 1`` while that is < T. BindsNET draws T + 1 intervals per pixel; nrtool stops drawing
once the cumulative sum passes T, which gives exactly the same distribution of trains with fewer
draws (the discarded intervals cannot produce spikes). Trains are more regular than a Poisson
process: P(silent in 20 steps) ≈ 0.16 % at 100 Hz but ≈ 44 % at 50 Hz.

``poisson_mode = "bernoulli"`` is the textbook alternative: an independent spike with
probability ``p = ρ·dt/1000`` per step, drawn as geometric gaps ``1 + ⌊ln U / ln(1 − p)⌋``.

Both saturate at one spike per step when ``ρ·dt ≥ 1000``; :class:`SaturationWarning` is issued
then. Only active pixels cost anything: the draws run in a numba loop over the nonzero pixels
of each stream (blocks of eight zero rates are skipped with one test). Randomness: each call
takes one 63-bit seed from the caller's ``numpy.random.Generator`` and runs a SplitMix64 stream
from it inside the kernel (a numpy Generator costs ≈ 15 ns per draw through numba, SplitMix64
≈ 1 ns), so the trains are a deterministic function of the generator's state. Poisson
intervals are drawn by inverting the Poisson CDF truncated at T (one uniform and a guide-table
lookup each; a uniform beyond CDF(T) means an interval longer than the presentation, so the
truncation is exact), with one table per distinct rate and call.

:func:`encode_images` draws from int8 event images directly (the rate map of
:func:`~nrtool.transforms.event_image.rate_map` is implied, never built): the same trains as
``encode(rate_map(image))`` for the same generator state, which is what the runner uses.

The trains are returned in a sparse, step-sorted CSR form (:class:`SpikeTrains`) that the
event-driven kernel consumes directly; :meth:`SpikeTrains.dense` gives the bool tensor for the
dense backends. Arrays handed to torch are fresh copies (``design.md`` §5: ``torch.from_numpy``
warns on read-only arrays, which fails tests under ``filterwarnings = error``).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from nrtool.snn.config import PoissonMode

__all__ = [
    "SaturationWarning",
    "SpikeTrains",
    "check_draw",
    "check_poisson_mode",
    "draw_poisson",
    "draw_seed",
    "encode",
    "encode_images",
    "trains_from_dense",
]


class SaturationWarning(UserWarning):
    """Rates at or above one spike per step (``ρ·dt ≥ 1000`` Hz·ms) saturate the encoder."""


@dataclass(frozen=True, slots=True)
class SpikeTrains:
    """Input spikes of B streams over T steps, sorted by (stream, step).

    Attributes:
        ptr: int64, shape (B·T + 1,): spikes of stream b at step t are
            ``idx[ptr[b·T + t] : ptr[b·T + t + 1]]``.
        idx: int32, shape (n,): flat input-neuron indices in C order of ``shape``.
        n_steps: T.
        batch: B.
        shape: input layer ``(C, H, W)``.
    """

    ptr: NDArray[np.int64]
    idx: NDArray[np.int32]
    n_steps: int
    batch: int
    shape: tuple[int, int, int]

    @property
    def n_spikes(self) -> int:
        """Total input spikes."""
        return int(self.ptr[-1])

    def dense(self) -> NDArray[np.bool_]:
        """Return bool (T, B, C, H, W), a new writable array."""
        c, h, w = self.shape
        out = np.zeros((self.n_steps, self.batch, c * h * w), np.bool_)
        counts = np.diff(self.ptr)
        bt = np.repeat(np.arange(self.batch * self.n_steps), counts)
        b, t = np.divmod(bt, self.n_steps)
        out[t, b, self.idx] = True
        return out.reshape(self.n_steps, self.batch, c, h, w)


_MAX_TABLES = 16  # distinct rates with a cached CDF table (rate maps have two: r_ON and r_OFF)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0


@numba.njit(cache=True, inline="always")
def _uniform(state: np.uint64) -> tuple[float, np.uint64]:  # pragma: no cover - compiled
    """SplitMix64 step: a float64 uniform in [0, 1) with 53 random bits, and the new state."""
    state = state + _GOLDEN
    z = state
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    z = z ^ (z >> _S31)
    return float(z >> _S11) * _INV53, state


_GUIDE = 64  # guide-table buckets (Chen & Asau): the search starts at the right k


@numba.njit(cache=True)
def _interval_table(
    lam: float, n_steps: int, cdf: NDArray[np.float64], guide: NDArray[np.int64]
) -> None:  # pragma: no cover - compiled
    """CDF of Poisson(λ) at k = 0 … T (log-space pmf: no underflow at any λ) and its guide.

    ``guide[j]`` is the smallest k with ``cdf[k] > j/G`` (T + 1 when there is none), so the
    inverse of a uniform u is found by a short forward scan from ``guide[⌊u·G⌋]``: every k below
    it has ``cdf[k] ≤ j/G ≤ u``, so the scan returns the smallest k with ``u < cdf[k]`` whatever
    G is (G only sets how far it goes).
    """
    acc = 0.0
    log_lam = np.log(lam)
    for k in range(n_steps + 1):
        acc += np.exp(-lam + k * log_lam - math.lgamma(k + 1.0))
        cdf[k] = min(acc, 1.0)
    k = 0
    for j in range(_GUIDE):
        while k <= n_steps and cdf[k] <= j / _GUIDE:
            k += 1
        guide[j] = k


@numba.njit(cache=True)
def draw_poisson(
    seed: int,
    rates: NDArray[np.float32],
    images: NDArray[np.int8],
    r_on_hz: float,
    r_off_hz: float,
    n_steps: int,
    dt_ms: float,
    bernoulli: bool,
) -> tuple[
    NDArray[np.int64], NDArray[np.int32], NDArray[np.int64], float, bool
]:  # pragma: no cover
    """Draw the trains of B streams (module docstring); the rates come from one of two sources.

    With ``rates`` of shape (B, n) (``images`` of shape (0, 0)) pixel i has rate ``rates[b, i]``;
    with ``images`` of shape (B, n) (``rates`` of shape (0, 0)) it has ``float32(r_on_hz)``
    where the image is > 0, ``float32(r_off_hz)`` where it is < 0 and none elsewhere: exactly
    what :func:`~nrtool.transforms.event_image.rate_map` gives, without building the dense map.
    Scalars arrive as Python int/float (numba types those without a slow path) and are
    converted here: ``seed`` in [0, 2⁶³) to uint64, the rates to float32, both exactly.

    Returns:
        ``(ptr, idx, n_active, rmax, bad)``: the CSR trains, int64 (B,) pixels with a nonzero
        source value per stream, the largest rate seen and whether any was invalid.
    """
    r_on = float(np.float32(r_on_hz))
    r_off = float(np.float32(r_off_hz))
    from_images = images.shape[0] > 0
    batch, n = images.shape if from_images else rates.shape
    # Active pixels first, in a tight loop over bit patterns: a block of 8 pixels (rates: four
    # uint64 words of two float32 each; images: one word of eight int8) that is all zero bits
    # costs one test. −0.0 or NaN rates make nonzero words and go on to the exact tests below.
    # Pixel order (C order per stream) is kept.
    rbits = rates.view(np.uint32)
    nblk = n // 8
    act = np.empty(n, np.int32)
    cap = 256
    sb = np.empty(cap, np.int64)
    sp = np.empty(cap, np.int32)
    m = 0
    state = np.uint64(seed)
    n_active = np.zeros(batch, np.int64)
    rmax = 0.0
    bad = False
    # Poisson(λ) intervals by inversion of the CDF truncated at k = T: one uniform and a
    # guide-table lookup per interval. A uniform beyond CDF(T) means an interval > T, which ends
    # the train (t + I ≥ T for every t ≥ −1), so the truncation is exact for every λ.
    # The tables are flat (row q at q·(T + 1) and q·G): a row view per pixel would cost two
    # reference-count updates.
    tab_rate = np.full(_MAX_TABLES, -1.0)
    n_cdf = n_steps + 1
    tabs = np.empty((_MAX_TABLES + 1) * n_cdf, np.float64)
    guides = np.empty((_MAX_TABLES + 1) * _GUIDE, np.int64)
    n_tab = 0
    if from_images and not bernoulli:
        # The two rates of an image are known: their tables go in rows 0 (ON) and 1 (OFF)
        # up front (the same tables a search would build), and a pixel picks its row by its
        # sign instead of searching the cached rates.
        for q, rq in enumerate((r_on, r_off)):
            if rq > 0.0 and not np.isinf(rq):
                _interval_table(
                    1000.0 / (rq * dt_ms),
                    n_steps,
                    tabs[q * n_cdf : (q + 1) * n_cdf],
                    guides[q * _GUIDE : (q + 1) * _GUIDE],
                )
            tab_rate[q] = rq
        n_tab = 2
    for b in range(batch):
        na = 0
        if from_images:
            ib = images[b]
            iwords = images[b, : 8 * nblk].view(np.uint64)
            for k in range(nblk):
                if iwords[k]:
                    for i in range(8 * k, 8 * k + 8):
                        act[na] = i  # branch-free compaction
                        na += ib[i] != 0
            for i in range(8 * nblk, n):
                act[na] = i
                na += ib[i] != 0
        else:
            rb = rbits[b]
            words = rates[b, : 8 * nblk].view(np.uint64)
            for k in range(nblk):
                if words[4 * k] | words[4 * k + 1] | words[4 * k + 2] | words[4 * k + 3]:
                    for i in range(8 * k, 8 * k + 8):
                        act[na] = i
                        na += rb[i] != 0
            for i in range(8 * nblk, n):
                act[na] = i
                na += rb[i] != 0
        n_active[b] = na
        for q_act in range(na):
            i = act[q_act]
            # float64 holding the float32 rate exactly: every use below promotes it anyway.
            r = (r_on if images[b, i] > 0 else r_off) if from_images else float(rates[b, i])
            if r == 0.0:
                continue
            if not (r > 0.0) or np.isinf(r):
                bad = True
                continue
            rmax = max(rmax, r)
            t = -1
            p = 0.0
            lg = 0.0
            ti = -1
            if bernoulli:
                p = r * dt_ms / 1000.0
                lg = np.log1p(-p) if p < 1.0 else 0.0
            elif from_images:
                ti = 0 if images[b, i] > 0 else 1
            else:
                for q in range(n_tab):
                    if tab_rate[q] == r:
                        ti = q
                        break
                if ti < 0:
                    ti = n_tab if n_tab < _MAX_TABLES else _MAX_TABLES  # last row: scratch
                    _interval_table(
                        1000.0 / (r * dt_ms),
                        n_steps,
                        tabs[ti * n_cdf : (ti + 1) * n_cdf],
                        guides[ti * _GUIDE : (ti + 1) * _GUIDE],
                    )
                    if ti < _MAX_TABLES:
                        tab_rate[ti] = r
                        n_tab += 1
            while True:
                u, state = _uniform(state)
                if bernoulli:
                    gap = 1 if p >= 1.0 else 1 + int(np.floor(np.log(1.0 - u) / lg))
                else:
                    k = guides[ti * _GUIDE + int(u * _GUIDE)]
                    c0 = ti * n_cdf
                    while k <= n_steps and u >= tabs[c0 + k]:  # smallest k with u < cdf[k]
                        k += 1
                    if k > n_steps:
                        break
                    gap = max(k, 1)  # BindsNET replaces zero intervals by 1
                t += gap
                if t >= n_steps:
                    break
                if m == cap:
                    cap *= 2
                    sb2 = np.empty(cap, np.int64)
                    sp2 = np.empty(cap, np.int32)
                    sb2[:m] = sb[:m]
                    sp2[:m] = sp[:m]
                    sb = sb2
                    sp = sp2
                sb[m] = b * n_steps + t
                sp[m] = i
                m += 1
    # Counting sort by (stream, step); stable, so pixels stay in C order within a step.
    nbt = batch * n_steps
    ptr = np.zeros(nbt + 1, np.int64)
    for j in range(m):
        ptr[sb[j] + 1] += 1
    for k in range(nbt):
        ptr[k + 1] += ptr[k]
    fill = ptr[:-1].copy()
    idx = np.empty(m, np.int32)
    for j in range(m):
        k = sb[j]
        idx[fill[k]] = sp[j]
        fill[k] += 1
    return ptr, idx, n_active, rmax, bad


def check_poisson_mode(mode: str) -> None:
    """Raise ValueError unless ``mode`` is a :data:`~nrtool.snn.config.PoissonMode`."""
    if mode not in ("bindsnet", "bernoulli"):
        msg = f"poisson mode must be 'bindsnet' or 'bernoulli', got {mode!r}"
        raise ValueError(msg)


def encode(
    rates: NDArray[np.float32],
    n_steps: int,
    dt_ms: float,
    rng: np.random.Generator,
    mode: PoissonMode = "bindsnet",
) -> SpikeTrains:
    """Draw input spike trains for B streams.

    Args:
        rates: float32 rates in Hz, shape (C, H, W) for one stream or (B, C, H, W).
        n_steps: T.
        dt_ms: step in ms.
        rng: the presentation's generator (advanced in place).
        mode: ``bindsnet`` or ``bernoulli`` (module docstring).

    Returns:
        The trains; pixels with rate 0 never spike.

    Warns:
        SaturationWarning: some rate reaches one spike per step.
    """
    r = np.asarray(rates, dtype=np.float32)
    if r.ndim == 3:
        r = r[None]
    if r.ndim != 4:
        msg = f"rates must be (C, H, W) or (B, C, H, W), got shape {r.shape}"
        raise ValueError(msg)
    check_poisson_mode(mode)
    b = r.shape[0]
    flat = np.ascontiguousarray(r.reshape(b, -1))
    seed = draw_seed(rng)
    ptr, idx, _, rmax, bad = draw_poisson(
        seed, flat, _NO_IMAGES, 0.0, 0.0, int(n_steps), float(dt_ms), mode == "bernoulli"
    )
    check_draw(rmax, bad, dt_ms)
    c, h, w = (int(x) for x in r.shape[1:])
    return SpikeTrains(ptr, idx, int(n_steps), b, (c, h, w))


def encode_images(
    images: NDArray[np.int8],
    r_on_hz: float,
    r_off_hz: float,
    n_steps: int,
    dt_ms: float,
    rng: np.random.Generator,
    mode: PoissonMode = "bindsnet",
) -> tuple[SpikeTrains, NDArray[np.int64]]:
    """Draw the trains of event images directly: rate map and encoding in one pass.

    ``encode_images(imgs, r_on, r_off, T, dt, rng)`` returns the same trains as
    ``encode(np.stack([rate_map(im, r_on, r_off) for im in imgs]), T, dt, rng)`` and advances
    ``rng`` the same way (one draw), without building the float32 rate maps: only the nonzero
    pixels are visited, eight at a time where they are all zero.

    Args:
        images: int8 event images (+1 ON, −1 OFF, 0 none), shape (H, W) or (B, H, W).
        r_on_hz: rate of ON pixels (> 0) in Hz.
        r_off_hz: rate of OFF pixels (< 0) in Hz.
        n_steps: T.
        dt_ms: step in ms.
        rng: the presentation's generator (advanced in place).
        mode: ``bindsnet`` or ``bernoulli``.

    Returns:
        The trains (shape (1, H, W) per stream) and int64 (B,) the nonzero pixels of each
        image (``np.count_nonzero`` per image, counted on the way).

    Raises:
        ValueError: images not int8 of 2 or 3 dimensions, a bad mode, or a rate that is not
            finite and non-negative on some active pixel.

    Warns:
        SaturationWarning: some rate reaches one spike per step.
    """
    im = np.asarray(images)
    if im.dtype != np.int8:
        msg = f"images must be int8 event images, got {im.dtype.name}"
        raise ValueError(msg)
    if im.ndim == 2:
        im = im[None]
    if im.ndim != 3:
        msg = f"images must be (H, W) or (B, H, W), got shape {im.shape}"
        raise ValueError(msg)
    check_poisson_mode(mode)
    b, h, w = (int(x) for x in im.shape)
    flat = np.ascontiguousarray(im.reshape(b, h * w))
    seed = draw_seed(rng)
    ptr, idx, n_active, rmax, bad = draw_poisson(
        seed,
        _NO_RATES,
        flat,
        float(r_on_hz),
        float(r_off_hz),
        int(n_steps),
        float(dt_ms),
        mode == "bernoulli",
    )
    check_draw(rmax, bad, dt_ms)
    return SpikeTrains(ptr, idx, int(n_steps), b, (1, h, w)), n_active


def draw_seed(rng: np.random.Generator) -> int:
    """Take the encoder's one draw from the presentation's generator: a seed in [0, 2⁶³)."""
    return int(rng.integers(0, 2**63, dtype=np.int64))


_NO_RATES = np.zeros((0, 0), np.float32)
_NO_IMAGES = np.zeros((0, 0), np.int8)


def check_draw(rmax: float, bad: bool, dt_ms: float) -> None:
    """Turn a draw kernel's flags into errors and warnings (kernels cannot raise them).

    Args:
        rmax: the largest rate seen (Hz).
        bad: a rate was NaN, infinite or negative.
        dt_ms: the step (ms).

    Raises:
        ValueError: ``bad``.
    """
    if bad:
        msg = "rates must be finite and non-negative"
        raise ValueError(msg)
    if rmax * dt_ms >= 1000.0:
        warnings.warn(
            f"rate {rmax:g} Hz at dt = {dt_ms:g} ms reaches one spike per step: the "
            "encoder saturates (rate·dt ≥ 1000)",
            SaturationWarning,
            stacklevel=3,
        )


def trains_from_dense(spikes: NDArray[np.bool_]) -> SpikeTrains:
    """Convert bool (T, B, C, H, W) or (T, C, H, W) spikes to :class:`SpikeTrains`."""
    s = np.asarray(spikes, dtype=np.bool_)
    if s.ndim == 4:
        s = s[:, None]
    if s.ndim != 5:
        msg = f"spikes must be (T, B, C, H, W) or (T, C, H, W), got shape {s.shape}"
        raise ValueError(msg)
    t_, b_, c, h, w = s.shape
    flat = np.ascontiguousarray(s.transpose(1, 0, 2, 3, 4).reshape(b_ * t_, c * h * w))
    rows, cols = np.nonzero(flat)
    ptr = np.zeros(b_ * t_ + 1, np.int64)
    np.cumsum(np.bincount(rows, minlength=b_ * t_), out=ptr[1:])
    return SpikeTrains(ptr, cols.astype(np.int32), int(t_), int(b_), (int(c), int(h), int(w)))
