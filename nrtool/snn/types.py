"""Types shared by every SNN backend: the monitors of a run, the backend protocol, checks.

Kept apart from the backends so that each backend module (``backends``, ``torch_backend``,
third-party plugins) imports these and nothing imports a backend sideways.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from nrtool.errors import SnnError
from nrtool.snn.encode import SpikeTrains
from nrtool.snn.functional import NetworkState
from nrtool.snn.networks import NetworkSpec

__all__ = ["Backend", "RunResult", "check_trains", "fanout"]


@dataclass(frozen=True, slots=True)
class RunResult:
    """Monitors of one presentation of B streams (numpy; the numba backend's are read-only).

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


@runtime_checkable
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


def check_trains(spec: NetworkSpec, trains: SpikeTrains, batch: int) -> None:
    """Refuse trains whose shape or stream count does not fit the network and the state.

    Raises:
        SnnError: one line naming the expected and the actual shape or count.
    """
    if trains.shape != spec.input_shape:
        msg = f"input spikes have shape {trains.shape}, the network expects {spec.input_shape}"
        raise SnnError(msg)
    if trains.batch != batch:
        msg = f"input spikes have {trains.batch} streams, the state has {batch}"
        raise SnnError(msg)
