"""Event-driven CPU kernel of the C-SNN (numba), the fast path of :mod:`nrtool.snn.functional`.

Per step, only the spikes of the previous step do synaptic work: each one adds its kernel
weights to the targets it reaches (an input pixel of the 8×8/4 layer reaches at most 2×2 L1
neurons, an L1 neuron at most 2×2 L2 neurons), so the cost falls with the number of input
events. The targets are computed, not looked up: a source neuron ``(c, y, x)`` reaches the rows
``i`` with ``s·i ≤ y < s·i + k`` (a per-row range table of the source's height) and likewise the
columns, with weight ``K[o, c, y − s·i, x − s·j]``; these tables and the kernels take a few kB,
where a CSR table of every synapse (:func:`fanout_tables`, kept as the tests' reference) takes
72 k entries and 150 kB of pointers for the input layer alone. The common case (one channel, a
spike away from the border, ``k = 2·s``: two rows × two columns) is straight-line code. The
LIF update that follows is dense but small (29×39 + 13×18 neurons), 8 neurons per vector
instruction; a step's spikes are then collected 8 flags per word test. Operations and their
float32 order are exactly those of :func:`nrtool.snn.functional.lif_step`; a target receives
at most one addition per source spike, in the order of the spike list, so the sums do not
depend on the order inside a spike's fan-out, and with the exact-sum weights
(:mod:`nrtool.snn.networks`) not even on the spike order: this kernel agrees with the dense
references spike for spike.

The layout is flat so that any number of layers and channels compiles to one function: neuron
state of all non-input layers is concatenated per stream at ``n_off[l]``; last-step spike lists
of all layers (input first) at ``s_off[l]``; the geometry of connection l is row l of ``geo``
(:func:`connection_geometry`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import numba
import numpy as np
from numba.cpython.unsafe.numbers import trailing_zeros
from numpy.typing import NDArray

from nrtool.snn.encode import draw_poisson

#: count trailing zeros (an LLVM intrinsic numba calls by this object; typed for mypy)
_ctz = cast("Callable[[np.uint64], int]", trailing_zeros)

__all__ = [
    "GEO_FIELDS",
    "connection_geometry",
    "fanout_tables",
    "floor_kernel",
    "present_event_driven",
    "present_images_event_driven",
    "run_event_driven",
]


def fanout_tables(
    in_shape: tuple[int, int, int],
    out_shape: tuple[int, int, int],
    weight: NDArray[np.float32],
    stride: int,
) -> tuple[NDArray[np.int64], NDArray[np.uint32], NDArray[np.float32]]:
    """Precompute, per source neuron, the synapses it drives (CSR by source, C order).

    The reference for the kernel's computed fan-out (tests; the kernel does not use it).

    Args:
        in_shape: source ``(C_in, H_in, W_in)``.
        out_shape: target ``(C_out, H_out, W_out)``.
        weight: float32 (C_out, C_in, k, k).
        stride: stride.

    Returns:
        ``(ptr int64 (N_in + 1,), target uint32 (n,), weight float32 (n,))``; unsigned targets
        let numba skip its negative-index checks in the scatter.
    """
    ci, hi, wi = in_shape
    co, ho, wo = out_shape
    k = weight.shape[-1]
    o, i, j, c, m, n = np.meshgrid(
        np.arange(co), np.arange(ho), np.arange(wo), np.arange(ci), np.arange(k), np.arange(k),
        indexing="ij",
    )  # fmt: skip
    src = (c * hi + stride * i + m) * wi + stride * j + n
    tgt = (o * ho + i) * wo + j
    w = weight[o, c, m, n]
    order = np.argsort(src.ravel(), kind="stable")
    src_s = src.ravel()[order]
    ptr = np.zeros(ci * hi * wi + 1, np.int64)
    np.cumsum(np.bincount(src_s, minlength=ci * hi * wi), out=ptr[1:])
    return (
        ptr,
        tgt.ravel()[order].astype(np.uint32),
        np.ascontiguousarray(w.ravel()[order], dtype=np.float32),
    )


#: columns of :func:`connection_geometry`'s rows
GEO_FIELDS = (
    "c_in", "h_in", "w_in", "c_out", "h_out", "w_out", "kernel", "stride",
    "w_off", "rows_off", "cols_off",
)  # fmt: skip


def connection_geometry(
    layers: list[tuple[tuple[int, int, int], tuple[int, int, int], int, int]],
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Geometry rows and target-range tables of the connections, for the kernel.

    Args:
        layers: per connection ``(in_shape, out_shape, kernel, stride)``, shapes ``(C, H, W)``.

    Returns:
        ``geo`` int64 (L, 11) with the columns of :data:`GEO_FIELDS` (``w_off``: offset of the
        connection's kernel in the concatenated flat kernels) and ``ranges`` int64: for
        connection l, ``ranges[rows_off + y]`` / ``ranges[rows_off + h_in + y]`` are the first
        and one-past-last target rows that source row y reaches (``s·i ≤ y < s·i + k``,
        ``0 ≤ i < h_out``), and the same for columns at ``cols_off``.
    """
    geo = np.zeros((len(layers), len(GEO_FIELDS)), np.int64)
    parts: list[NDArray[np.int64]] = []
    off = 0
    w_off = 0
    for li, ((ci, hi, wi), (co, ho, wo), k, st) in enumerate(layers):
        row = [ci, hi, wi, co, ho, wo, k, st, w_off, off, off + 2 * hi]
        geo[li] = row
        for n_in, n_out in ((hi, ho), (wi, wo)):
            pos = np.arange(n_in)
            lo = np.clip(-((k - 1 - pos) // st), 0, n_out)  # ceil((y − k + 1)/s), clipped
            hi_ = np.clip(pos // st + 1, 0, n_out)
            hi_ = np.maximum(hi_, lo)
            parts.extend([lo.astype(np.int64), hi_.astype(np.int64)])
            off += 2 * n_in
        w_off += co * ci * k * k
    return geo, np.concatenate(parts) if parts else np.zeros(0, np.int64)


@numba.njit(cache=True)
def run_event_driven(
    ptr: NDArray[np.int64],
    idx: NDArray[np.int32],
    n_steps: int,
    geo: NDArray[np.int64],
    ranges: NDArray[np.int64],
    w_flat: NDArray[np.float32],
    prm: NDArray[np.float32],
    adaptive: bool,
    one_spike: bool,
    n_off: NDArray[np.int64],
    s_off: NDArray[np.int64],
    v: NDArray[np.float32],
    refrac: NDArray[np.float32],
    theta: NDArray[np.float32],
    spk: NDArray[np.int32],
    spk_n: NDArray[np.int64],
    choice_u: NDArray[np.float64],
    rec_v: bool,
    raster: NDArray[np.bool_],
    v_out: NDArray[np.float32],
    counts: NDArray[np.int64],
    synops: NDArray[np.int64],
) -> None:  # pragma: no cover - compiled
    """Run B streams for T steps, updating the state arrays in place.

    Args:
        ptr: int64 (B·T + 1,) CSR pointers of the input spikes (see ``SpikeTrains``).
        idx: int32 (n,) flat input-neuron indices.
        n_steps: T.
        geo: int64 (L, 11) connection geometry (:func:`connection_geometry`).
        ranges: int64 target-range tables (:func:`connection_geometry`).
        w_flat: float32 the kernels of all connections, flat in C order, at ``geo[l, 8]``.
        prm: float32 (L, 9) LIF constants in ``LIFParams`` field order.
        adaptive: adaptive threshold on.
        one_spike: one spike per layer and step.
        n_off: int64 (L + 1,) neuron offsets of the non-input layers.
        s_off: int64 (L + 2,) spike-list offsets of all layers (input first).
        v: float32 (B, N) membrane potentials in mV (in/out).
        refrac: float32 (B, N) refractory counters in ms (in/out).
        theta: float32 (B, N) adaptive thresholds in mV (in/out).
        spk: int32 (B, S) last-step spike lists (in/out).
        spk_n: int64 (B, L + 1) lengths of those lists (in/out).
        choice_u: float64 (B, T, L) uniforms for ``one_spike`` (any shape when off).
        rec_v: record membrane potentials into ``v_out``.
        raster: bool (T·B·N,) output rasters, zero on entry, one block per layer: layer l
            at ``T·B·n_off[l]``, laid out (T, B, n_l).
        v_out: float32, the same layout as ``raster``, when ``rec_v``.
        counts: int64 (B, L + 1) spike counts per layer (accumulated).
        synops: int64 (B,) synaptic additions (accumulated).
    """
    batch = v.shape[0]
    n_layers = prm.shape[0]
    n_total = n_off[n_layers]
    x = np.zeros(n_total, np.float32)
    # Spike flags per layer, each layer's block padded to a multiple of 8 bytes and 8-aligned:
    # the spikes of a step are collected by scanning 8 flags at a time (one word test), and the
    # padding bytes are never written, so they stay 0.
    f_off = np.zeros(n_layers + 1, np.int64)
    for ly in range(n_layers):
        f_off[ly + 1] = f_off[ly] + (n_off[ly + 1] - n_off[ly] + 7) // 8 * 8
    fired = np.zeros(f_off[n_layers], np.uint8)
    fired_w = fired.view(np.uint64)
    cur = np.empty(spk.shape[1], np.int32)
    cur_n = np.zeros(n_layers + 1, np.int64)
    for b in range(batch):
        vb = v[b]
        rb = refrac[b]
        tb = theta[b]
        for t in range(n_steps):
            # 1. All connection inputs from the spikes as they stood after step t-1: each
            #    source spike (c, y, x) adds K[o, c, y − s·i, x − s·j] to every target (o, i, j)
            #    it reaches; a target gets one addition per spike, in spike-list order.
            x[:] = 0.0
            for ly in range(n_layers):
                ci = geo[ly, 0]
                hi = geo[ly, 1]
                wi = geo[ly, 2]
                co = geo[ly, 3]
                ho = geo[ly, 4]
                wo = geo[ly, 5]
                k = geo[ly, 6]
                st = geo[ly, 7]
                w0 = geo[ly, 8]
                r0 = geo[ly, 9]
                c0 = geo[ly, 10]
                base_x = n_off[ly]
                src0 = s_off[ly]
                hw = hi * wi
                ns = 0
                for q in range(spk_n[b, ly]):
                    g = np.int64(spk[b, src0 + q])
                    c = 0
                    if ci > 1:
                        c = g // hw
                        g -= c * hw
                    yy = g // wi
                    xx = g - yy * wi
                    i0 = ranges[r0 + yy]
                    i1 = ranges[r0 + hi + yy]
                    j0 = ranges[c0 + xx]
                    j1 = ranges[c0 + wi + xx]
                    ns += co * (i1 - i0) * (j1 - j0)
                    if co == 1 and i1 - i0 == 2 and j1 - j0 == 2:
                        # The common case (one channel, a spike away from the border, k = 2s):
                        # its four targets in straight-line code, no loop exits to mispredict.
                        wr = w0 + c * k * k + (yy - st * i0) * k + xx - st * j0
                        tr = base_x + i0 * wo + j0
                        x[tr] += w_flat[wr]
                        x[tr + 1] += w_flat[wr - st]
                        x[tr + wo] += w_flat[wr - st * k]
                        x[tr + wo + 1] += w_flat[wr - st * k - st]
                        continue
                    for o in range(co):
                        wk = w0 + (o * ci + c) * k * k
                        for i in range(i0, i1):
                            wr = wk + (yy - st * i) * k + xx
                            tr = base_x + (o * ho + i) * wo
                            for j in range(j0, j1):
                                x[tr + j] += w_flat[wr - st * j]
                synops[b] += ns
            # 2. Input layer: this step's Poisson spikes.
            a = ptr[b * n_steps + t]
            e = ptr[b * n_steps + t + 1]
            cur_n[0] = e - a
            for q in range(e - a):
                cur[s_off[0] + q] = idx[a + q]
            counts[b, 0] += e - a
            # 3. LIF layers in order (BindsNET DiehlAndCookNodes.forward); the update is
            #    branch-free (selects) so that it vectorises, spikes are collected after.
            for ly in range(n_layers):
                decay = prm[ly, 0]
                rest = prm[ly, 1]
                reset = prm[ly, 2]
                thresh = prm[ly, 3]
                t_ref = prm[ly, 4]
                dt = prm[ly, 5]
                th_dec = prm[ly, 6]
                th_plus = prm[ly, 7]
                lb = prm[ly, 8]
                lo = n_off[ly]
                hi = n_off[ly + 1]
                nl = hi - lo
                f0 = f_off[ly]
                # Layer-local slices indexed from 0: provably non-negative indices let LLVM
                # drop numba's wrap-around checks and vectorise the loop. x is loaded
                # unconditionally (v + x is then selected): same values, plain vector loads.
                vl = vb[lo:hi]
                rl = rb[lo:hi]
                tl = tb[lo:hi]
                xl = x[lo:hi]
                fl = fired[f0 : f0 + nl]
                if adaptive:
                    for u in range(nl):
                        vv = decay * (vl[u] - rest) + rest
                        th = tl[u] * th_dec
                        rr = rl[u]
                        xv = xl[u]
                        vv = vv + xv if rr <= 0 else vv
                        rr = rr - dt
                        sp = vv >= thresh + th
                        rl[u] = t_ref if sp else rr
                        vv = reset if sp else vv
                        tl[u] = th + th_plus if sp else th
                        vl[u] = max(vv, lb)
                        fl[u] = sp
                else:
                    for u in range(nl):
                        vv = decay * (vl[u] - rest) + rest
                        rr = rl[u]
                        xv = xl[u]
                        vv = vv + xv if rr <= 0 else vv
                        rr = rr - dt
                        sp = vv >= thresh + tl[u]
                        rl[u] = t_ref if sp else rr
                        vv = reset if sp else vv
                        vl[u] = max(vv, lb)
                        fl[u] = sp
                out0 = s_off[ly + 1]
                nc = 0
                # Collect this step's spikes in C order, 8 flags per word test (most words of
                # a sparse input are 0); in a nonzero word each flag byte is 0 or 1, so the
                # lowest set bit over 8 is the next spiking neuron (little-endian words).
                for wi_ in range(f0 // 8, f_off[ly + 1] // 8):
                    wd = fired_w[wi_]
                    base_u = wi_ * 8 - f0
                    while wd != 0:
                        cur[out0 + nc] = base_u + (np.int64(_ctz(wd)) >> 3)
                        nc += 1
                        wd &= wd - np.uint64(1)
                if one_spike and nc > 0:
                    j = int(choice_u[b, t, ly] * nc)
                    j = min(j, nc - 1)
                    cur[out0] = cur[out0 + j]
                    nc = 1
                cur_n[ly + 1] = nc
                counts[b, ly + 1] += nc
                r_base = n_steps * batch * lo + (t * batch + b) * nl
                for q in range(nc):
                    raster[r_base + cur[out0 + q]] = True
                if rec_v:
                    for u in range(nl):
                        v_out[r_base + u] = vl[u]
            # 4. This step's spikes become the sources of step t+1.
            for ly in range(n_layers + 1):
                o0 = s_off[ly]
                for q in range(cur_n[ly]):
                    spk[b, o0 + q] = cur[o0 + q]
                spk_n[b, ly] = cur_n[ly]


@numba.njit(cache=True)
def present_event_driven(
    ptr: NDArray[np.int64],
    idx: NDArray[np.int32],
    n_steps: int,
    geo: NDArray[np.int64],
    ranges: NDArray[np.int64],
    w_flat: NDArray[np.float32],
    prm: NDArray[np.float32],
    adaptive: bool,
    one_spike: bool,
    n_off: NDArray[np.int64],
    s_off: NDArray[np.int64],
    v: NDArray[np.float32],
    refrac: NDArray[np.float32],
    theta: NDArray[np.float32],
    spk: NDArray[np.int32],
    spk_n: NDArray[np.int64],
    choice_u: NDArray[np.float64],
    rec_v: bool,
) -> tuple[
    NDArray[np.float32],
    NDArray[np.float32],
    NDArray[np.float32],
    NDArray[np.int32],
    NDArray[np.int64],
    NDArray[np.bool_],
    NDArray[np.float32],
    NDArray[np.int64],
    NDArray[np.int64],
]:  # pragma: no cover - compiled
    """One presentation without touching the input state (:func:`run_event_driven`'s args).

    The copies of the state and the monitors are made here, in one compiled call, instead of
    by a dozen numpy calls from Python (a presentation at 2 % input density is ~0.1 ms, and
    each of those calls costs about a microsecond).

    Returns:
        New ``v``, ``refrac``, ``theta``, ``spk``, ``spk_n``, then ``raster`` and ``v_out``
        (flat, one (T, B, n_l) block per layer; ``v_out`` is empty unless ``rec_v``),
        ``counts`` int64 (B, L + 1) and ``synops`` int64 (B,).
    """
    batch = v.shape[0]
    n_total = n_off[n_off.shape[0] - 1]
    v2 = v.copy()
    r2 = refrac.copy()
    th2 = theta.copy()
    spk2 = spk.copy()
    spk_n2 = spk_n.copy()
    raster = np.zeros(n_steps * batch * n_total, np.bool_)
    v_out = np.zeros(n_steps * batch * n_total if rec_v else 0, np.float32)
    counts = np.zeros((batch, prm.shape[0] + 1), np.int64)
    synops = np.zeros(batch, np.int64)
    run_event_driven(
        ptr, idx, n_steps, geo, ranges, w_flat, prm, adaptive, one_spike, n_off, s_off,
        v2, r2, th2, spk2, spk_n2, choice_u, rec_v, raster, v_out, counts, synops,
    )  # fmt: skip
    return v2, r2, th2, spk2, spk_n2, raster, v_out, counts, synops


@numba.njit(cache=True)
def present_images_event_driven(
    seed: int,
    images: NDArray[np.int8],
    r_on_hz: float,
    r_off_hz: float,
    bernoulli: bool,
    n_steps: int,
    dt_ms: float,
    geo: NDArray[np.int64],
    ranges: NDArray[np.int64],
    w_flat: NDArray[np.float32],
    prm: NDArray[np.float32],
    adaptive: bool,
    one_spike: bool,
    n_off: NDArray[np.int64],
    s_off: NDArray[np.int64],
    v: NDArray[np.float32],
    refrac: NDArray[np.float32],
    theta: NDArray[np.float32],
    spk: NDArray[np.int32],
    spk_n: NDArray[np.int64],
    choice_u: NDArray[np.float64],
    rec_v: bool,
) -> tuple[Any, ...]:  # pragma: no cover - compiled
    """Encode int8 event images and present them, in one compiled call.

    The trains are :func:`nrtool.snn.encode.encode_images`' (the same ``_draw`` on the same
    seed) and the network is :func:`present_event_driven`; only the Python between them is
    gone (wrappers, the trains' container, a dispatch and three boxed arrays).

    Args:
        seed: the encoder's draw (:func:`~nrtool.snn.encode.draw_seed`).
        images: int8 (B, H·W) event images.
        r_on_hz: rate of ON pixels in Hz.
        r_off_hz: rate of OFF pixels in Hz.
        bernoulli: the ``bernoulli`` Poisson mode instead of ``bindsnet``.
        n_steps: T.
        dt_ms: step in ms.
        geo: see :func:`run_event_driven` (from here on, the same arguments).
        ranges: see :func:`run_event_driven`.
        w_flat: see :func:`run_event_driven`.
        prm: see :func:`run_event_driven`.
        adaptive: see :func:`run_event_driven`.
        one_spike: see :func:`run_event_driven`.
        n_off: see :func:`run_event_driven`.
        s_off: see :func:`run_event_driven`.
        v: see :func:`run_event_driven` (input state, not modified).
        refrac: see :func:`run_event_driven`.
        theta: see :func:`run_event_driven`.
        spk: see :func:`run_event_driven`.
        spk_n: see :func:`run_event_driven`.
        choice_u: see :func:`run_event_driven`.
        rec_v: see :func:`run_event_driven`.

    Returns:
        :func:`present_event_driven`'s nine arrays, then int64 (B,) the nonzero pixels per
        image, the largest rate used and whether a rate was invalid (the caller raises then).
    """
    ptr, idx, n_active, rmax, bad = draw_poisson(
        seed, np.zeros((0, 0), np.float32), images, r_on_hz, r_off_hz, n_steps, dt_ms, bernoulli
    )
    v2, r2, th2, spk2, spk_n2, raster, v_out, counts, synops = present_event_driven(
        ptr, idx, n_steps, geo, ranges, w_flat, prm, adaptive, one_spike, n_off, s_off,
        v, refrac, theta, spk, spk_n, choice_u, rec_v,
    )  # fmt: skip
    return (
        v2, r2, th2, spk2, spk_n2, raster, v_out, counts, synops, n_active, rmax, bad,
    )  # fmt: skip


@numba.njit(cache=True)
def floor_kernel(
    targets: NDArray[np.int64],
    w_idx: NDArray[np.int64],
    w_flat: NDArray[np.float32],
    n_neurons: int,
    n_steps: int,
    v: NDArray[np.float32],
) -> float:  # pragma: no cover - compiled
    """Do the irreducible arithmetic of one presentation and nothing else (benchmark floor).

    ``len(targets)`` scattered weight additions (the presentation's synaptic operations) plus
    ``n_steps`` dense, branch-free LIF passes (leak, refractory-gated integration, counter
    decrement, threshold, reset) over ``n_neurons`` neurons, with no spike lists, rasters or
    per-step scatter bookkeeping.

    Returns:
        A checksum (keeps the compiler from removing the work).
    """
    x = np.zeros(n_neurons, np.float32)
    for q in range(targets.shape[0]):
        x[targets[q]] += w_flat[w_idx[q]]
    r = np.zeros(n_neurons, np.float32)
    acc = 0
    decay = np.float32(0.99)
    rest = np.float32(-62.0)
    thr = np.float32(-52.0)
    t_ref = np.float32(5.0)
    dt = np.float32(1.0)
    for _t in range(n_steps):
        for u in range(n_neurons):  # the same selects as the real pass, so it vectorises alike
            vv = decay * (v[u] - rest) + rest
            rr = r[u]
            vv = vv + x[u] if rr <= 0 else vv
            sp = vv >= thr
            r[u] = t_ref if sp else rr - dt
            v[u] = rest if sp else vv
            acc += sp
    return float(acc) + float(x.sum())
