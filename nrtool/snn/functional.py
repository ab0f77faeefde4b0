r"""Functional core of the C-SNN in BindsNET semantics (``algorithms.md`` §6.2–§6.4).

Notation (per layer, per step of ``dt`` ms; all arithmetic in float32, in this order):

1. leak: :math:`v \leftarrow d\,(v - v_{rest}) + v_{rest}` with :math:`d = e^{-dt/\tau_v}`;
   with the adaptive threshold (Parity A9) also
   :math:`\theta_a \leftarrow \theta_a e^{-dt/\tau_\theta}`;
2. integrate only outside refractoriness: :math:`v \leftarrow v + x_t` where
   :math:`r \le 0` (input during refractoriness is discarded);
3. :math:`r \leftarrow r - dt`;
4. spike: :math:`s = (v \ge v_{thresh} + \theta_a)` (**≥**, the paper writes >);
5. where :math:`s`: :math:`r \leftarrow T_{refrac}`, :math:`v \leftarrow v_{reset}`, and with the
   adaptive threshold :math:`\theta_a \leftarrow \theta_a + \theta_+`;
6. ``one_spike`` (Parity A10): if any neuron of the layer crossed, keep one of them, chosen as the
   ``⌊u·n⌋``-th crossing neuron in C order for a uniform ``u`` supplied by the caller (all crossing
   neurons have already been reset and made refractory);
7. ``lbound``: :math:`v \leftarrow \max(v, v_{lb})`.

The network is stepped like BindsNET's ``Network.run``: all connection inputs are computed first
from the spikes *of the previous step*, :math:`x^{l}_t = K_l \star s^{l-1}_{t-1}`
(cross-correlation, no kernel flip, zero bias), then the layers are updated in order, the input
layer taking :math:`s^0_t` from the Poisson trains. Hence one step of synaptic delay per
connection: with fresh state the earliest output spike of the two-layer net is at step 2.
The refractory window: after a spike at step k, input at steps k+1 … k+T_refrac is ignored.

This module is the **reference** (dense numpy, batched over B streams); the event-driven numba
kernel (:mod:`nrtool.snn.kernels`) and the torch backend (:mod:`nrtool.snn.torch_backend`)
implement the same operations in the same order and are checked against it spike for spike.
The adaptive threshold is kept per stream (BindsNET sums the increment over its batch because
its batch shares one θ_a; nrtool's batch is B independent networks).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from nrtool.snn.config import NeuronConfig

__all__ = [
    "LIFParams",
    "LIFState",
    "NetworkState",
    "correlate",
    "lif_init",
    "lif_params",
    "lif_step",
]

F32 = np.float32


class LIFParams(NamedTuple):
    """Float32 constants of one LIF layer (see the module docstring for the update)."""

    decay: np.float32
    v_rest: np.float32
    v_reset: np.float32
    v_thresh: np.float32
    t_refrac: np.float32
    dt: np.float32
    theta_decay: np.float32
    theta_plus: np.float32
    lbound: np.float32
    adaptive: bool
    one_spike: bool

    def as_array(self) -> NDArray[np.float32]:
        """Pack the float constants as float32 (9,) in field order (for the numba kernel)."""
        return np.array(
            [
                self.decay,
                self.v_rest,
                self.v_reset,
                self.v_thresh,
                self.t_refrac,
                self.dt,
                self.theta_decay,
                self.theta_plus,
                self.lbound,
            ],
            dtype=F32,
        )


class LIFState(NamedTuple):
    """State of one layer over B streams: float32 arrays of shape (B, C, H, W).

    Attributes:
        v: membrane potential in mV.
        refrac: refractory counter in ms (≤ 0 means integrating).
        theta: adaptive threshold θ_a in mV (stays 0 unless the adaptive threshold is on).
    """

    v: NDArray[np.float32]
    refrac: NDArray[np.float32]
    theta: NDArray[np.float32]


class NetworkState(NamedTuple):
    """State of a whole network over B streams (numpy interchange form).

    Attributes:
        layers: one :class:`LIFState` per non-input layer.
        spikes: bool (B, C, H, W) last-step spikes of every layer, input first; they feed the
            next step's connections (the one-step delay), also across presentations.
    """

    layers: tuple[LIFState, ...]
    spikes: tuple[NDArray[np.bool_], ...]


def lif_params(cfg: NeuronConfig, dt_ms: float) -> LIFParams:
    """Return the float32 constants of ``cfg`` at step ``dt_ms``.

    ``decay = float32(exp(−dt/τ_v))`` is computed in float64 and rounded once; every backend
    uses this same float32 value.
    """
    return LIFParams(
        decay=F32(math.exp(-dt_ms / cfg.tau_v_ms)),
        v_rest=F32(cfg.v_rest),
        v_reset=F32(cfg.v_reset),
        v_thresh=F32(cfg.v_thresh),
        t_refrac=F32(cfg.t_refrac_ms),
        dt=F32(dt_ms),
        theta_decay=F32(math.exp(-dt_ms / cfg.tc_theta_decay_ms)),
        theta_plus=F32(cfg.theta_plus if cfg.adaptive_threshold else 0.0),
        lbound=F32(-np.inf if cfg.lbound is None else cfg.lbound),
        adaptive=bool(cfg.adaptive_threshold),
        one_spike=bool(cfg.one_spike),
    )


def lif_init(shape: tuple[int, ...], p: LIFParams) -> LIFState:
    """Return the fresh state: v = v_rest, refrac = 0, θ_a = 0 (BindsNET's initial state)."""
    return LIFState(np.full(shape, p.v_rest, F32), np.zeros(shape, F32), np.zeros(shape, F32))


def lif_step(
    x: NDArray[np.float32],
    state: LIFState,
    p: LIFParams,
    choice_u: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.bool_], LIFState]:
    """Advance one layer by one step (pure: ``state`` is not modified).

    Args:
        x: float32 input in mV, shape (B, C, H, W).
        state: the layer's state.
        p: constants.
        choice_u: float64 (B,) uniforms in [0, 1) for ``one_spike``; required when it is on.

    Returns:
        ``(s, new_state)``, s bool (B, C, H, W).
    """
    v = p.decay * (state.v - p.v_rest) + p.v_rest
    theta = state.theta * p.theta_decay if p.adaptive else state.theta
    v = np.where(state.refrac <= 0, v + x, v).astype(F32)
    refrac = (state.refrac - p.dt).astype(F32)
    s = v >= (p.v_thresh + theta)
    refrac = np.where(s, p.t_refrac, refrac).astype(F32)
    v = np.where(s, p.v_reset, v).astype(F32)
    if p.adaptive:
        theta = (theta + np.where(s, p.theta_plus, F32(0))).astype(F32)
    if p.one_spike:
        if choice_u is None:
            msg = "lif_step: choice_u is required with one_spike"
            raise ValueError(msg)
        flat = s.reshape(s.shape[0], -1)
        keep = np.zeros_like(flat)
        for b in range(flat.shape[0]):
            idx = np.flatnonzero(flat[b])
            if idx.size:
                j = min(int(choice_u[b] * idx.size), idx.size - 1)
                keep[b, idx[j]] = True
        s = keep.reshape(s.shape)
    v = np.maximum(v, p.lbound).astype(F32)
    return s, LIFState(v, refrac, theta.astype(F32))


def correlate(s: NDArray[np.bool_], w: NDArray[np.float32], stride: int) -> NDArray[np.float32]:
    """Dense valid cross-correlation of spikes with a kernel (BindsNET ``F.conv2d``, no bias).

    Args:
        s: bool spikes, shape (B, C_in, H, W).
        w: float32 kernel, shape (C_out, C_in, k, k).
        stride: stride in both axes.

    Returns:
        float32 (B, C_out, ⌊(H−k)/s⌋+1, ⌊(W−k)/s⌋+1) input currents in mV.
    """
    k = w.shape[-1]
    ho = (s.shape[2] - k) // stride + 1
    wo = (s.shape[3] - k) // stride + 1
    win = sliding_window_view(s.astype(F32), (k, k), axis=(2, 3))[
        :, :, : (ho - 1) * stride + 1 : stride, : (wo - 1) * stride + 1 : stride
    ]
    return np.asarray(np.einsum("bchwmn,ocmn->bohw", win, w), dtype=F32)
