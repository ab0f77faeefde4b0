"""Backends that run a :class:`~nrtool.snn.networks.NetworkSpec` over input spike trains.

All backends implement the same semantics (:mod:`nrtool.snn.functional`) and the same small
interface: ``init_state(batch)``, ``reset_state(state)``, ``run(trains, state, choice_u)`` →
``(RunResult, state)`` and ``to_network_state(state)``. The state is explicit and returned, never
hidden in the backend object.

* ``numba`` (:class:`NumbaBackend`): event-driven CPU kernel; cost falls with the input events.
* ``torch`` (:class:`~nrtool.snn.torch_backend.TorchBackend`): batched ``conv2d`` on CPU or CUDA,
  differentiable with a surrogate gradient.
* ``numpy`` (:class:`NumpyBackend`): the dense reference (sliding windows + einsum per step).

:func:`make_backend` with ``"auto"`` picks numba on the CPU and torch on CUDA (``nrtool bench
snn`` measured numba faster on the CPU at both B = 1 and B = 64, see its report).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from nrtool.errors import SnnError
from nrtool.snn.encode import SpikeTrains
from nrtool.snn.functional import (
    LIFParams,
    LIFState,
    NetworkState,
    correlate,
    lif_init,
    lif_step,
)
from nrtool.snn.networks import NetworkSpec

__all__ = [
    "Backend",
    "NumbaBackend",
    "NumbaState",
    "NumpyBackend",
    "RunResult",
    "fanout",
    "make_backend",
]


@dataclass(frozen=True, slots=True)
class RunResult:
    """Monitors of one presentation of B streams (numpy).

    Attributes:
        rasters: bool (T, B, C, H, W) per non-input layer (the last is the output layer).
        v: float32 (T, B, C, H, W) membrane potentials per non-input layer, or None.
        counts: int64 (B, L + 1) spikes per layer, input first.
        synops: int64 (B,) synaptic additions.
    """

    rasters: tuple[NDArray[np.bool_], ...]
    v: tuple[NDArray[np.float32], ...] | None
    counts: NDArray[np.int64]
    synops: NDArray[np.int64]


class Backend(Protocol):
    """What the runner needs from a backend."""

    name: str
    spec: NetworkSpec

    def init_state(self, batch: int) -> Any:
        """Fresh state for ``batch`` streams."""

    def reset_state(self, state: Any) -> Any:
        """V → v_rest, refractory → 0, last spikes → 0; θ_a kept (spec §6.4)."""

    def run(
        self,
        trains: SpikeTrains,
        state: Any,
        choice_u: NDArray[np.float64] | None = None,
        *,
        record_v: bool = False,
    ) -> tuple[RunResult, Any]:
        """Present the trains; return monitors and the new state."""

    def to_network_state(self, state: Any) -> NetworkState:
        """Convert the backend's state to the numpy interchange form."""


def fanout(spec: NetworkSpec) -> list[NDArray[np.int64]]:
    """Return, per connection, int64 (C_in, H_in, W_in): the synapses each source neuron drives.

    A source spike costs this many additions (synaptic operations).
    """
    out = []
    for ly in spec.layers:
        ci, hi, wi = ly.in_shape
        co, ho, wo = ly.out_shape
        k, s = ly.kernel, ly.stride
        cover = np.zeros((hi, wi), np.int64)
        for i in range(ho):
            for j in range(wo):
                cover[s * i : s * i + k, s * j : s * j + k] += 1
        out.append(np.broadcast_to(cover * co, (ci, hi, wi)).copy())
    return out


def _check_trains(spec: NetworkSpec, trains: SpikeTrains, batch: int) -> None:
    if trains.shape != spec.input_shape:
        msg = f"input spikes have shape {trains.shape}, the network expects {spec.input_shape}"
        raise SnnError(msg)
    if trains.batch != batch:
        msg = f"input spikes have {trains.batch} streams, the state has {batch}"
        raise SnnError(msg)


# ---------------------------------------------------------------------------------- numpy
class NumpyBackend:
    """Dense reference: per step a full cross-correlation and a dense LIF update."""

    name = "numpy"

    def __init__(self, spec: NetworkSpec, params: LIFParams) -> None:
        self.spec = spec
        self.params = params
        self._fan = fanout(spec)

    def init_state(self, batch: int) -> NetworkState:
        """Fresh state for ``batch`` streams."""
        layers = tuple(lif_init((batch, *ly.out_shape), self.params) for ly in self.spec.layers)
        shapes = [self.spec.input_shape, *(ly.out_shape for ly in self.spec.layers)]
        spikes = tuple(np.zeros((batch, *s), np.bool_) for s in shapes)
        return NetworkState(layers, spikes)

    def reset_state(self, state: NetworkState) -> NetworkState:
        """Reset v, refractory counters and last spikes; keep θ_a."""
        fresh = self.init_state(state.spikes[0].shape[0])
        layers = tuple(
            LIFState(f.v, f.refrac, old.theta)
            for f, old in zip(fresh.layers, state.layers, strict=True)
        )
        return NetworkState(layers, fresh.spikes)

    def to_network_state(self, state: NetworkState) -> NetworkState:
        """Identity (this backend's state is the interchange form)."""
        return state

    def run(
        self,
        trains: SpikeTrains,
        state: NetworkState,
        choice_u: NDArray[np.float64] | None = None,
        *,
        record_v: bool = False,
    ) -> tuple[RunResult, NetworkState]:
        """Present dense trains step by step (module docstring of ``functional``)."""
        batch = state.spikes[0].shape[0]
        _check_trains(self.spec, trains, batch)
        dense = trains.dense()
        n_l = len(self.spec.layers)
        rasters: list[list[NDArray[np.bool_]]] = [[] for _ in range(n_l)]
        vs: list[list[NDArray[np.float32]]] = [[] for _ in range(n_l)]
        counts = np.zeros((batch, n_l + 1), np.int64)
        synops = np.zeros(batch, np.int64)
        layers = list(state.layers)
        spikes = list(state.spikes)
        for t in range(trains.n_steps):
            xs = [
                correlate(spikes[i], ly.weight, ly.stride) for i, ly in enumerate(self.spec.layers)
            ]
            for i in range(n_l):
                synops += (spikes[i] * self._fan[i]).reshape(batch, -1).sum(axis=1)
            new = [dense[t]]
            for i in range(n_l):
                u = None if choice_u is None else choice_u[:, t, i]
                s, layers[i] = lif_step(xs[i], layers[i], self.params, u)
                new.append(s)
                rasters[i].append(s)
                if record_v:
                    vs[i].append(layers[i].v)
            spikes = new
            for i, s in enumerate(spikes):
                counts[:, i] += s.reshape(batch, -1).sum(axis=1)
        result = RunResult(
            tuple(np.stack(r) for r in rasters),
            tuple(np.stack(v) for v in vs) if record_v else None,
            counts,
            synops,
        )
        return result, NetworkState(tuple(layers), tuple(spikes))


# ---------------------------------------------------------------------------------- numba
@dataclass(frozen=True, slots=True)
class NumbaState:
    """Flat state of :class:`NumbaBackend` (see :mod:`nrtool.snn.kernels`).

    Attributes:
        v: float32 (B, N) membrane potentials of all non-input neurons in mV.
        refrac: float32 (B, N) refractory counters in ms.
        theta: float32 (B, N) adaptive thresholds in mV.
        spk: int32 (B, S) last-step spike lists of all layers.
        spk_n: int64 (B, L + 1) their lengths.
    """

    v: NDArray[np.float32]
    refrac: NDArray[np.float32]
    theta: NDArray[np.float32]
    spk: NDArray[np.int32]
    spk_n: NDArray[np.int64]


class NumbaBackend:
    """Event-driven CPU backend (numba kernel :func:`~nrtool.snn.kernels.run_event_driven`)."""

    name = "numba"

    def __init__(self, spec: NetworkSpec, params: LIFParams) -> None:
        from nrtool.snn import kernels

        self._kernels = kernels
        self.spec = spec
        self.params = params
        ls = spec.layers
        tabs = [kernels.fanout_tables(ly.in_shape, ly.out_shape, ly.weight, ly.stride) for ly in ls]
        self._fan_ptr = np.concatenate([t[0] for t in tabs])
        self._fan_tgt = np.concatenate([t[1] for t in tabs])
        self._fan_w = np.concatenate([t[2] for t in tabs])
        self._fan_off = np.cumsum([0, *(len(t[0]) for t in tabs)]).astype(np.int64)
        self._syn_off = np.cumsum([0, *(len(t[1]) for t in tabs)]).astype(np.int64)
        self._w_flat = np.concatenate([ly.weight.ravel() for ly in ls]).astype(np.float32)
        self._n_off = np.cumsum([0, *(ly.n_neurons for ly in ls)]).astype(np.int64)
        self._s_off = np.cumsum([0, spec.n_input, *(ly.n_neurons for ly in ls)]).astype(np.int64)
        self._prm = np.stack([params.as_array() for _ in ls]).astype(np.float32)
        self._dummy_u = np.zeros((1, 1, 1), np.float64)
        self._dummy_v = np.zeros((1, 1, 1), np.float32)

    @property
    def n_neurons(self) -> int:
        """Non-input neurons."""
        return int(self._n_off[-1])

    def init_state(self, batch: int) -> NumbaState:
        """Fresh state for ``batch`` streams."""
        n = self.n_neurons
        return NumbaState(
            np.full((batch, n), self.params.v_rest, np.float32),
            np.zeros((batch, n), np.float32),
            np.zeros((batch, n), np.float32),
            np.zeros((batch, int(self._s_off[-1])), np.int32),
            np.zeros((batch, len(self.spec.layers) + 1), np.int64),
        )

    def reset_state(self, state: NumbaState) -> NumbaState:
        """Reset v, refractory counters and last spikes; keep θ_a."""
        fresh = self.init_state(state.v.shape[0])
        return NumbaState(fresh.v, fresh.refrac, state.theta.copy(), fresh.spk, fresh.spk_n)

    def to_network_state(self, state: NumbaState) -> NetworkState:
        """Unpack the flat state into per-layer arrays."""
        batch = state.v.shape[0]
        layers = []
        for i, ly in enumerate(self.spec.layers):
            sl = slice(int(self._n_off[i]), int(self._n_off[i + 1]))
            shp = (batch, *ly.out_shape)
            layers.append(
                LIFState(
                    state.v[:, sl].reshape(shp).copy(),
                    state.refrac[:, sl].reshape(shp).copy(),
                    state.theta[:, sl].reshape(shp).copy(),
                )
            )
        shapes = [self.spec.input_shape, *(ly.out_shape for ly in self.spec.layers)]
        spikes = []
        for i, shape_l in enumerate(shapes):
            flat = np.zeros((batch, int(np.prod(shape_l))), np.bool_)
            for b in range(batch):
                o0 = int(self._s_off[i])
                flat[b, state.spk[b, o0 : o0 + int(state.spk_n[b, i])]] = True
            spikes.append(flat.reshape(batch, *shape_l))
        return NetworkState(tuple(layers), tuple(spikes))

    def run(
        self,
        trains: SpikeTrains,
        state: NumbaState,
        choice_u: NDArray[np.float64] | None = None,
        *,
        record_v: bool = False,
    ) -> tuple[RunResult, NumbaState]:
        """Present sparse trains; the input state is not modified."""
        batch = state.v.shape[0]
        _check_trains(self.spec, trains, batch)
        p = self.params
        if p.one_spike and choice_u is None:
            msg = "one_spike needs choice_u"
            raise ValueError(msg)
        new = NumbaState(
            state.v.copy(),
            state.refrac.copy(),
            state.theta.copy(),
            state.spk.copy(),
            state.spk_n.copy(),
        )
        t_ = trains.n_steps
        n = self.n_neurons
        raster = np.zeros((t_, batch, n), np.bool_)
        v_out = np.zeros((t_, batch, n), np.float32) if record_v else self._dummy_v
        counts = np.zeros((batch, len(self.spec.layers) + 1), np.int64)
        synops = np.zeros(batch, np.int64)
        u = self._dummy_u if choice_u is None else np.ascontiguousarray(choice_u, np.float64)
        self._kernels.run_event_driven(
            trains.ptr, trains.idx, t_, self._fan_ptr, self._fan_tgt, self._fan_w,
            self._fan_off, self._syn_off, self._prm,
            p.adaptive, p.one_spike, self._n_off, self._s_off, new.v, new.refrac, new.theta,
            new.spk, new.spk_n, u, record_v, raster, v_out, counts, synops,
        )  # fmt: skip
        rasters = []
        vs = []
        for i, ly in enumerate(self.spec.layers):
            sl = slice(int(self._n_off[i]), int(self._n_off[i + 1]))
            rasters.append(raster[:, :, sl].reshape(t_, batch, *ly.out_shape))
            if record_v:
                vs.append(v_out[:, :, sl].reshape(t_, batch, *ly.out_shape))
        return RunResult(tuple(rasters), tuple(vs) if record_v else None, counts, synops), new


def make_backend(name: str, spec: NetworkSpec, params: LIFParams, device: str = "cpu") -> Backend:
    """Build a backend by name (``auto``, ``numba``, ``torch``, ``numpy``).

    Raises:
        SnnError: unknown name, or numba/numpy asked to run on a non-CPU device.
    """
    dev = device.lower()
    if name == "auto":
        name = "numba" if dev == "cpu" else "torch"
    if name in ("numba", "numpy") and dev != "cpu":
        msg = f"snn.backend {name!r} runs on the CPU only; use backend torch for device {device!r}"
        raise SnnError(msg)
    if name == "numba":
        return NumbaBackend(spec, params)
    if name == "numpy":
        return NumpyBackend(spec, params)
    if name == "torch":
        from nrtool.snn.torch_backend import TorchBackend

        return TorchBackend(spec, params, device=device)
    msg = f"snn.backend must be auto, numba, torch or numpy, got {name!r}"
    raise SnnError(msg)
