"""Backends that run a :class:`~nrtool.snn.networks.NetworkSpec` over input spike trains.

All backends implement the same semantics (:mod:`nrtool.snn.functional`) and the same small
interface: ``init_state(batch)``, ``reset_state(state)``, ``run(trains, state, choice_u)`` →
``(RunResult, state)`` and ``to_network_state(state)``. The state is explicit and returned, never
hidden in the backend object.

* ``numba`` (:class:`NumbaBackend`): event-driven CPU kernel; cost falls with the input events.
  It also has :meth:`NumbaBackend.present_images` (event images in, encoding and network in
  one compiled call), which :func:`nrtool.snn.runner.present` uses when a backend offers it.
* ``torch`` (:class:`~nrtool.snn.torch_backend.TorchBackend`): batched ``conv2d`` on CPU or CUDA,
  differentiable with a surrogate gradient.
* ``numpy`` (:class:`NumpyBackend`): the dense reference (sliding windows + einsum per step).

:func:`make_backend` with ``"auto"`` picks numba on the CPU and torch on CUDA (``nrtool bench
snn`` measured numba faster on the CPU at both B = 1 and B = 64, see its report).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.registry import Registry
from nrtool.errors import SnnError
from nrtool.snn import kernels
from nrtool.snn.encode import SpikeTrains, check_draw, check_poisson_mode
from nrtool.snn.functional import (
    LIFParams,
    LIFState,
    NetworkState,
    correlate,
    lif_init,
    lif_step,
)
from nrtool.snn.networks import NetworkSpec
from nrtool.snn.types import Backend, RunResult, check_trains, fanout

__all__ = [
    "BACKENDS",
    "Backend",
    "NumbaBackend",
    "NumbaState",
    "NumpyBackend",
    "RunResult",
    "fanout",
    "make_backend",
]


# ---------------------------------------------------------------------------------- numpy
class NumpyBackend:
    """Dense reference: per step a full cross-correlation and a dense LIF update."""

    name = "numpy"
    cpu_only = True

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
        check_trains(self.spec, trains, batch)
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
    cpu_only = True

    def __init__(self, spec: NetworkSpec, params: LIFParams) -> None:
        self._kernels = kernels
        self.spec = spec
        self.params = params
        ls = spec.layers
        self._geo, self._ranges = kernels.connection_geometry(
            [(ly.in_shape, ly.out_shape, ly.kernel, ly.stride) for ly in ls]
        )
        self._w_flat = np.concatenate([ly.weight.ravel() for ly in ls]).astype(np.float32)
        self._n_off = np.cumsum([0, *(ly.n_neurons for ly in ls)]).astype(np.int64)
        self._s_off = np.cumsum([0, spec.n_input, *(ly.n_neurons for ly in ls)]).astype(np.int64)
        self._prm = np.stack([params.as_array() for _ in ls]).astype(np.float32)
        self._dummy_u = np.zeros((1, 1, 1), np.float64)
        # Per layer: (first, last) element of its block in the kernel's flat rasters per unit
        # of T·B, and its (C, H, W), so that run() only slices and reshapes.
        self._blocks = [
            (int(self._n_off[i]), int(self._n_off[i + 1]), ly.out_shape) for i, ly in enumerate(ls)
        ]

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
        check_trains(self.spec, trains, batch)
        p = self.params
        if p.one_spike and choice_u is None:
            msg = "one_spike needs choice_u"
            raise ValueError(msg)
        u = self._dummy_u if choice_u is None else np.ascontiguousarray(choice_u, np.float64)
        t_ = trains.n_steps
        v, rf, th, spk, spk_n, raster, v_out, counts, synops = (
            self._kernels.present_event_driven(
                trains.ptr, trains.idx, t_, self._geo, self._ranges, self._w_flat, self._prm,
                p.adaptive, p.one_spike, self._n_off, self._s_off,
                state.v, state.refrac, state.theta, state.spk, state.spk_n, u, record_v,
            )
        )  # fmt: skip
        res = self._result(raster, v_out, counts, synops, t_, batch, record_v)
        return res, NumbaState(v, rf, th, spk, spk_n)

    def _result(
        self,
        raster: NDArray[np.bool_],
        v_out: NDArray[np.float32],
        counts: NDArray[np.int64],
        synops: NDArray[np.int64],
        t_: int,
        batch: int,
        record_v: bool,
    ) -> RunResult:
        # Read-only monitors: the records built from them (SpikeRecord) then need no
        # read-only views of their own.
        for arr in (raster, v_out, counts, synops):
            arr.flags.writeable = False
        tb = t_ * batch
        rasters = tuple(
            [raster[tb * lo : tb * hi].reshape(t_, batch, *shape) for lo, hi, shape in self._blocks]
        )
        vs = (
            tuple(
                [
                    v_out[tb * lo : tb * hi].reshape(t_, batch, *shape)
                    for lo, hi, shape in self._blocks
                ]
            )
            if record_v
            else None
        )
        return RunResult(rasters, vs, counts, synops)

    def present_images(
        self,
        images: NDArray[np.int8],
        r_on_hz: float,
        r_off_hz: float,
        n_steps: int,
        dt_ms: float,
        mode: str,
        seed: int,
        state: NumbaState,
        choice_u: NDArray[np.float64] | None = None,
        *,
        record_v: bool = False,
    ) -> tuple[RunResult, NumbaState, NDArray[np.int64]]:
        """Encode event images and present them in one compiled call (the runner's path).

        Equal to ``run(encode_images(images, r_on_hz, r_off_hz, T, dt, rng, mode)[0], state,
        choice_u)`` when ``seed`` is the draw ``encode_images`` would take from ``rng``
        (:func:`~nrtool.snn.encode.draw_seed`); the input state is not modified.

        Args:
            images: int8 (B, H, W) event images at the network's input size.
            r_on_hz: rate of ON pixels in Hz.
            r_off_hz: rate of OFF pixels in Hz.
            n_steps: T.
            dt_ms: step in ms.
            mode: ``bindsnet`` or ``bernoulli``.
            seed: the encoder's seed.
            state: the state of B streams.
            choice_u: float64 (B, T, L) uniforms, required with ``one_spike``.
            record_v: monitor membrane potentials.

        Returns:
            The monitors, the new state and int64 (B,) the nonzero pixels of each image.

        Raises:
            SnnError: the images do not fit the network or the state.
            ValueError: a bad mode, a missing ``choice_u`` or a rate that is not finite and
                non-negative.
        """
        batch = state.v.shape[0]
        c, h, w = self.spec.input_shape
        if images.ndim != 3 or c != 1 or images.shape[1:] != (h, w):
            shape = (1, *images.shape[1:]) if images.ndim == 3 else images.shape
            msg = f"input spikes have shape {shape}, the network expects {self.spec.input_shape}"
            raise SnnError(msg)
        if images.shape[0] != batch:
            msg = f"input spikes have {images.shape[0]} streams, the state has {batch}"
            raise SnnError(msg)
        check_poisson_mode(mode)
        p = self.params
        if p.one_spike and choice_u is None:
            msg = "one_spike needs choice_u"
            raise ValueError(msg)
        u = self._dummy_u if choice_u is None else np.ascontiguousarray(choice_u, np.float64)
        t_ = int(n_steps)
        out = self._kernels.present_images_event_driven(
            seed, images.reshape(batch, h * w), float(r_on_hz), float(r_off_hz),
            mode == "bernoulli", t_, float(dt_ms), self._geo, self._ranges, self._w_flat,
            self._prm, p.adaptive, p.one_spike, self._n_off, self._s_off,
            state.v, state.refrac, state.theta, state.spk, state.spk_n, u, record_v,
        )  # fmt: skip
        v, rf, th, spk, spk_n, raster, v_out, counts, synops, n_active, rmax, bad = out
        check_draw(rmax, bad, dt_ms)
        res = self._result(raster, v_out, counts, synops, t_, batch, record_v)
        return res, NumbaState(v, rf, th, spk, spk_n), n_active


#: SNN backends by name: classes ``cls(spec, params)`` (``cpu_only = True``) or
#: ``cls(spec, params, device=...)``. Third parties add theirs through the ``nrtool.snn_backends``
#: entry-point group; torch loads only when asked for.
BACKENDS: Registry[Any] = Registry("snn backend", group="nrtool.snn_backends")
BACKENDS.add("numba", NumbaBackend)
BACKENDS.add("numpy", NumpyBackend)
BACKENDS.register_lazy("torch", "nrtool.snn.torch_backend:TorchBackend")


def make_backend(name: str, spec: NetworkSpec, params: LIFParams, device: str = "cpu") -> Backend:
    """Build a backend by name (``auto`` or a :data:`BACKENDS` name: numba, torch, numpy …).

    Raises:
        SnnError: unknown name, or a CPU-only backend asked to run on another device.
    """
    dev = device.lower()
    if name == "auto":
        name = "numba" if dev == "cpu" else "torch"
    if name not in BACKENDS:
        msg = f"snn.backend must be auto or one of {', '.join(BACKENDS.names())}, got {name!r}"
        raise SnnError(msg)
    cls = BACKENDS.get(name)
    if getattr(cls, "cpu_only", False):
        if dev != "cpu":
            msg = (
                f"snn.backend {name!r} runs on the CPU only; use backend torch for device "
                f"{device!r}"
            )
            raise SnnError(msg)
        backend: Backend = cls(spec, params)
    else:
        backend = cls(spec, params, device=device)
    return backend
