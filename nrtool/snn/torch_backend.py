"""Torch backend of the C-SNN: batched ``conv2d`` over B streams, CPU or CUDA.

Same operations in the same float32 order as :func:`nrtool.snn.functional.lif_step`; the
connection input is ``F.conv2d(s_{t−1}, K, stride)`` (cross-correlation, no bias), which is what
BindsNET's ``Conv2dConnection`` computes. With the exact-sum weights of
:mod:`nrtool.snn.networks` the result does not depend on how the convolution sums, provided
TF32 is off: the backend disables cuDNN's TF32 inside :meth:`TorchBackend.run` (a 10-bit mantissa
would round the sums).

Differentiable where it can be (the learning the paper names as future work): with
``surrogate=True`` the spike is a Heaviside step in the forward pass and a fast-sigmoid
derivative ``1/(1 + α|v − v_th|)²`` in the backward pass; the spikes fed to the next layer carry
that gradient, and the reset is a ``where`` that keeps the forward values bit-identical to the
non-differentiable path. Weights are ``nn.Parameter`` s of :class:`CSNNModule` (``requires_grad``
off unless asked); the module holds parameters only, never state.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn
from torch.nn import functional as F  # noqa: N812

from nrtool.errors import SnnError
from nrtool.snn.encode import SpikeTrains
from nrtool.snn.functional import LIFParams, LIFState, NetworkState
from nrtool.snn.networks import NetworkSpec
from nrtool.snn.types import RunResult, check_trains, fanout

__all__ = ["CSNNModule", "SurrogateSpike", "TorchBackend", "TorchState"]


class TorchState(NamedTuple):
    """Torch state of B streams (tensors on the backend's device).

    Attributes:
        v: float32 (B, C, H, W) per non-input layer, mV.
        refrac: float32 (B, C, H, W) per non-input layer, ms.
        theta: float32 (B, C, H, W) per non-input layer, mV.
        spikes: float32 0/1 (B, C, H, W) last-step spikes per layer, input first.
    """

    v: tuple[torch.Tensor, ...]
    refrac: tuple[torch.Tensor, ...]
    theta: tuple[torch.Tensor, ...]
    spikes: tuple[torch.Tensor, ...]


class SurrogateSpike(torch.autograd.Function):
    """Heaviside forward, fast-sigmoid backward (SuperSpike-style surrogate)."""

    alpha = 1.0

    @staticmethod
    def forward(ctx: Any, z: torch.Tensor) -> torch.Tensor:
        """Return ``(z >= 0)`` as float."""
        ctx.save_for_backward(z)
        return (z >= 0).to(z.dtype)

    @staticmethod
    def backward(ctx: Any, *grad_outputs: torch.Tensor) -> torch.Tensor:
        """Return ``grad / (1 + α|z|)²``."""
        (z,) = ctx.saved_tensors
        grad: torch.Tensor = grad_outputs[0] / (1.0 + SurrogateSpike.alpha * z.abs()) ** 2
        return grad


class CSNNModule(nn.Module):
    """Holds the kernels as parameters (no state).

    Args:
        spec: resolved network.
        requires_grad: make the kernels trainable.
    """

    def __init__(self, spec: NetworkSpec, *, requires_grad: bool = False) -> None:
        super().__init__()
        self.weights = nn.ParameterList(
            [
                nn.Parameter(torch.tensor(np.array(ly.weight)), requires_grad=requires_grad)
                for ly in spec.layers
            ]
        )
        self.strides = tuple(ly.stride for ly in spec.layers)


class TorchBackend:
    """Batched torch backend (see the module docstring).

    Args:
        spec: resolved network.
        params: LIF constants.
        device: ``"cpu"``, ``"cuda"``, ``"cuda:1"``, ….
        surrogate: differentiable spikes (surrogate gradient); forward values are unchanged.
        requires_grad: trainable kernels.
    """

    name = "torch"

    def __init__(
        self,
        spec: NetworkSpec,
        params: LIFParams,
        device: str = "cpu",
        *,
        surrogate: bool = False,
        requires_grad: bool = False,
    ) -> None:
        self.spec = spec
        self.params = params
        try:
            self.device = torch.device(device)
            if self.device.type == "cuda" and not torch.cuda.is_available():
                msg = f"snn.device {device!r}: CUDA is not available in this torch build"
                raise SnnError(msg)
        except RuntimeError as err:
            msg = f"snn.device {device!r} is not a torch device ({err})"
            raise SnnError(msg) from None
        self.module = CSNNModule(spec, requires_grad=requires_grad).to(self.device)
        self.surrogate = surrogate
        self._fan = [torch.tensor(f.astype(np.float32), device=self.device) for f in fanout(spec)]

    def _full(self, shape: tuple[int, ...], value: float) -> torch.Tensor:
        return torch.full(shape, value, dtype=torch.float32, device=self.device)

    def init_state(self, batch: int) -> TorchState:
        """Fresh state for ``batch`` streams."""
        p = self.params
        shapes = [(batch, *ly.out_shape) for ly in self.spec.layers]
        return TorchState(
            tuple(self._full(s, float(p.v_rest)) for s in shapes),
            tuple(self._full(s, 0.0) for s in shapes),
            tuple(self._full(s, 0.0) for s in shapes),
            tuple(self._full(s, 0.0) for s in [(batch, *self.spec.input_shape), *shapes]),
        )

    def reset_state(self, state: TorchState) -> TorchState:
        """Reset v, refractory counters and last spikes; keep θ_a."""
        fresh = self.init_state(int(state.v[0].shape[0]))
        return TorchState(fresh.v, fresh.refrac, state.theta, fresh.spikes)

    def to_network_state(self, state: TorchState) -> NetworkState:
        """Copy the state to numpy."""

        def np32(x: torch.Tensor) -> NDArray[np.float32]:
            return np.asarray(x.detach().cpu().numpy(), dtype=np.float32).copy()

        layers = tuple(
            LIFState(np32(v), np32(r), np32(th))
            for v, r, th in zip(state.v, state.refrac, state.theta, strict=True)
        )
        spikes = tuple(np32(s) > 0.5 for s in state.spikes)
        return NetworkState(layers, spikes)

    def state_from_network(self, state: NetworkState) -> TorchState:
        """Build a torch state from the numpy interchange form."""

        def t32(x: NDArray[Any]) -> torch.Tensor:
            # torch.tensor copies, so read-only numpy arrays never reach torch.from_numpy.
            return torch.tensor(np.asarray(x, np.float32), device=self.device)

        return TorchState(
            tuple(t32(ly.v) for ly in state.layers),
            tuple(t32(ly.refrac) for ly in state.layers),
            tuple(t32(ly.theta) for ly in state.layers),
            tuple(t32(s) for s in state.spikes),
        )

    def _one_spike(self, s: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        flat = s.reshape(s.shape[0], -1)
        n = flat.sum(dim=1)
        j = torch.clamp(torch.floor(u * n), max=torch.clamp(n - 1, min=0))
        rank = torch.cumsum(flat, dim=1) - 1
        keep = (flat > 0) & (rank == j[:, None]) & (n[:, None] > 0)
        return keep.to(s.dtype).reshape(s.shape)

    def forward(
        self,
        spikes: torch.Tensor,
        state: TorchState,
        choice_u: torch.Tensor | None = None,
        *,
        record_v: bool = False,
    ) -> tuple[list[list[torch.Tensor]], list[list[torch.Tensor]], torch.Tensor, TorchState]:
        """Run T steps on dense spikes (float or bool (T, B, C, H, W) tensor on the device).

        Returns:
            Per layer the list of spike tensors per step, per layer the list of v per step (if
            recorded), synops (B,), and the new state.
        """
        p = self.params
        n_l = len(self.spec.layers)
        v, rf, th, sp = list(state.v), list(state.refrac), list(state.theta), list(state.spikes)
        out: list[list[torch.Tensor]] = [[] for _ in range(n_l)]
        vrec: list[list[torch.Tensor]] = [[] for _ in range(n_l)]
        batch = int(spikes.shape[1])
        synops = torch.zeros(batch, dtype=torch.float64, device=self.device)
        decay, rest, reset = float(p.decay), float(p.v_rest), float(p.v_reset)
        thresh, t_ref, dt = float(p.v_thresh), float(p.t_refrac), float(p.dt)
        with torch.backends.cudnn.flags(enabled=True, benchmark=False, allow_tf32=False):
            for t in range(int(spikes.shape[0])):
                xs = [
                    F.conv2d(sp[i], self.module.weights[i], stride=self.module.strides[i])
                    for i in range(n_l)
                ]
                for i in range(n_l):
                    synops += (sp[i].detach() * self._fan[i]).reshape(batch, -1).sum(1).double()
                new = [spikes[t].to(torch.float32)]
                for i in range(n_l):
                    vi = decay * (v[i] - rest) + rest
                    thi = th[i] * float(p.theta_decay) if p.adaptive else th[i]
                    vi = torch.where(rf[i] <= 0, vi + xs[i], vi)
                    ri = rf[i] - dt
                    z = vi - (thresh + thi)
                    s_f = (
                        SurrogateSpike.apply(z)  # type: ignore[no-untyped-call]
                        if self.surrogate
                        else (z >= 0).float()
                    )
                    s_b = vi >= thresh + thi
                    ri = torch.where(s_b, t_ref, ri)
                    vi = torch.where(s_b, reset, vi)
                    if p.adaptive:
                        thi = thi + torch.where(s_b, float(p.theta_plus), 0.0)
                    if p.one_spike:
                        if choice_u is None:
                            msg = "one_spike needs choice_u"
                            raise ValueError(msg)
                        keep = self._one_spike(s_b.to(torch.float32), choice_u[:, t, i])
                        s_f = s_f * keep
                    vi = torch.clamp(vi, min=float(p.lbound))
                    v[i], rf[i], th[i] = vi, ri, thi
                    new.append(s_f)
                    out[i].append(s_f)
                    if record_v:
                        vrec[i].append(vi)
                sp = new
        return out, vrec, synops, TorchState(tuple(v), tuple(rf), tuple(th), tuple(sp))

    def run(
        self,
        trains: SpikeTrains,
        state: TorchState,
        choice_u: NDArray[np.float64] | None = None,
        *,
        record_v: bool = False,
    ) -> tuple[RunResult, TorchState]:
        """Present the trains (numpy in, numpy monitors out)."""
        batch = int(state.v[0].shape[0])
        check_trains(self.spec, trains, batch)
        dense = torch.tensor(trains.dense(), device=self.device)
        u = None if choice_u is None else torch.tensor(np.asarray(choice_u), device=self.device)
        with torch.no_grad():
            out, vrec, synops, new = self.forward(dense, state, u, record_v=record_v)
        rasters = tuple((torch.stack(o) > 0.5).cpu().numpy().copy() for o in out)
        counts = np.zeros((batch, len(self.spec.layers) + 1), np.int64)
        counts[:, 0] = np.diff(trains.ptr).reshape(batch, trains.n_steps).sum(axis=1)
        for i, r in enumerate(rasters):
            counts[:, i + 1] = r.reshape(r.shape[0], batch, -1).sum(axis=(0, 2))
        vs = (
            tuple(torch.stack(x).cpu().numpy().astype(np.float32) for x in vrec)
            if record_v
            else None
        )
        return RunResult(rasters, vs, counts, synops.cpu().numpy().astype(np.int64)), new
