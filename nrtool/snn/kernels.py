"""Event-driven CPU kernel of the C-SNN (numba), the fast path of :mod:`nrtool.snn.functional`.

Per step, only the spikes of the previous step do synaptic work: each one scatters its
precomputed synapses (:func:`fanout_tables`, CSR by source neuron: target index and weight) into
the target layer's input buffer (an input pixel of the 8×8/4 layer reaches at most
2×2 L1 neurons, an L1 neuron at most 2×2 L2 neurons), so the cost falls with the number of input
events. The LIF update that follows is dense but small (29×39 + 13×18 neurons). Operations and
their float32 order are exactly those of :func:`nrtool.snn.functional.lif_step`; with the
exact-sum weights (:mod:`nrtool.snn.networks`) the scatter order cannot change a sum, so this
kernel agrees with the dense references spike for spike.

The layout is flat so that any number of layers and channels compiles to one function: the
fan-out tables of all connections are concatenated (offsets ``fan_off``, ``syn_off``); neuron
state of all non-input layers is concatenated per stream at ``n_off[l]``; last-step spike lists
of all layers (input first) at ``s_off[l]``.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["fanout_tables", "floor_kernel", "run_event_driven"]


def fanout_tables(
    in_shape: tuple[int, int, int],
    out_shape: tuple[int, int, int],
    weight: NDArray[np.float32],
    stride: int,
) -> tuple[NDArray[np.int64], NDArray[np.uint32], NDArray[np.float32]]:
    """Precompute, per source neuron, the synapses it drives (CSR by source, C order).

    The kernel then scatters a spike with one indexed add per synapse and no integer division.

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


@numba.njit(cache=True)
def run_event_driven(
    ptr: NDArray[np.int64],
    idx: NDArray[np.int32],
    n_steps: int,
    fan_ptr: NDArray[np.int64],
    fan_tgt: NDArray[np.uint32],
    fan_w: NDArray[np.float32],
    fan_off: NDArray[np.int64],
    syn_off: NDArray[np.int64],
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
        fan_ptr: int64 concatenated per-connection CSR pointers of :func:`fanout_tables`.
        fan_tgt: uint32 concatenated target neurons (layer-local indices).
        fan_w: float32 concatenated weights in mV.
        fan_off: int64 (L + 1,) offsets of each connection's pointers in ``fan_ptr``.
        syn_off: int64 (L + 1,) offsets of each connection's synapses in ``fan_tgt``.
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
        raster: bool (T, B, N) output raster, zero on entry.
        v_out: float32 (T, B, N) when ``rec_v``.
        counts: int64 (B, L + 1) spike counts per layer (accumulated).
        synops: int64 (B,) synaptic additions (accumulated).
    """
    batch = v.shape[0]
    n_layers = prm.shape[0]
    n_total = n_off[n_layers]
    x = np.zeros(n_total, np.float32)
    fired = np.zeros(n_total, np.bool_)
    cur = np.empty(spk.shape[1], np.int32)
    cur_n = np.zeros(n_layers + 1, np.int64)
    for b in range(batch):
        vb = v[b]
        rb = refrac[b]
        tb = theta[b]
        for t in range(n_steps):
            # 1. All connection inputs from the spikes as they stood after step t-1: each
            #    source spike adds its precomputed synapses (exact sums: order is irrelevant).
            x[:] = 0.0
            for ly in range(n_layers):
                p0 = fan_off[ly]
                w0 = syn_off[ly]
                base_x = n_off[ly]
                src0 = s_off[ly]
                ns = 0
                for q in range(spk_n[b, ly]):
                    g = spk[b, src0 + q]
                    a = fan_ptr[p0 + g]
                    e = fan_ptr[p0 + g + 1]
                    ns += e - a
                    for z in range(w0 + a, w0 + e):
                        x[base_x + fan_tgt[z]] += fan_w[z]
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
                # Layer-local slices indexed from 0: provably non-negative indices let LLVM
                # drop numba's wrap-around checks and vectorise the loop.
                vl = vb[lo:hi]
                rl = rb[lo:hi]
                tl = tb[lo:hi]
                xl = x[lo:hi]
                fl = fired[lo:hi]
                n_fired = 0
                if adaptive:
                    for u in range(hi - lo):
                        vv = decay * (vl[u] - rest) + rest
                        th = tl[u] * th_dec
                        rr = rl[u]
                        vv = vv + xl[u] if rr <= 0 else vv
                        rr = rr - dt
                        sp = vv >= thresh + th
                        rl[u] = t_ref if sp else rr
                        vv = reset if sp else vv
                        tl[u] = th + th_plus if sp else th
                        vl[u] = max(vv, lb)
                        fl[u] = sp
                        n_fired += sp
                else:
                    for u in range(hi - lo):
                        vv = decay * (vl[u] - rest) + rest
                        rr = rl[u]
                        vv = vv + xl[u] if rr <= 0 else vv
                        rr = rr - dt
                        sp = vv >= thresh + tl[u]
                        rl[u] = t_ref if sp else rr
                        vv = reset if sp else vv
                        vl[u] = max(vv, lb)
                        fl[u] = sp
                        n_fired += sp
                out0 = s_off[ly + 1]
                nc = 0
                if n_fired > 0:  # most steps of a sparse input fire nothing: skip the scan
                    for u in range(hi - lo):
                        if fl[u]:
                            cur[out0 + nc] = u
                            nc += 1
                if one_spike and nc > 0:
                    j = int(choice_u[b, t, ly] * nc)
                    j = min(j, nc - 1)
                    cur[out0] = cur[out0 + j]
                    nc = 1
                cur_n[ly + 1] = nc
                counts[b, ly + 1] += nc
                for q in range(nc):
                    raster[t, b, lo + cur[out0 + q]] = True
                if rec_v:
                    for gi in range(lo, hi):
                        v_out[t, b, gi] = vb[gi]
            # 4. This step's spikes become the sources of step t+1.
            for ly in range(n_layers + 1):
                o0 = s_off[ly]
                for q in range(cur_n[ly]):
                    spk[b, o0 + q] = cur[o0 + q]
                spk_n[b, ly] = cur_n[ly]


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
