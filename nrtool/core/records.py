"""Numpy-only records passed between stages (``design.md`` §3.1, §9).

:class:`SpikeRecord` is what ``nrtool.snn`` hands to ``nrtool.decode``: the spikes of one
presentation of one event image, plus the monitors of ``algorithms.md`` §6.4 (spike counts per
layer, synaptic operations, final membrane potentials, compute time). It lives in ``core`` because
``snn`` and ``decode`` are siblings that may not import each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core._arrays import readonly

__all__ = ["SpikeRecord"]


@dataclass(frozen=True, slots=True)
class SpikeRecord:
    """Spikes and monitors of one presentation (``T = t_sim_ms / dt_ms`` steps).

    Attributes:
        t_us: int64 µs timestamp of the presented event image.
        dt_ms: simulation step in ms.
        t_sim_ms: simulated time of the presentation in ms.
        output: bool, shape (T, C, H, W): the output layer's spike raster; step k is the
            interval ``[k·dt, (k+1)·dt)`` from the start of this presentation.
        layer_names: names of all layers, input first (e.g. ``("input", "l1", "l2")``).
        layer_counts: int64, shape (L + 1,): total spikes per layer (input included).
        synops: synaptic operations (weight additions) in this presentation.
        rasters: bool rasters of the non-input layers, each (T, C_l, H_l, W_l), or None when
            not monitored. The last one equals ``output``.
        v: float32 membrane potentials in mV, one (T, C_l, H_l, W_l) array per non-input layer,
            or None when not monitored.
        input_image: int8 event image fed to the network, shape (H_in, W_in), or None.
        n_input_events: raw events (or event pixels) that made the presentation's image.
        compute_s: wall time of the presentation in seconds (encoding + network).
    """

    t_us: int
    dt_ms: float
    t_sim_ms: float
    output: NDArray[np.bool_]
    layer_names: tuple[str, ...]
    layer_counts: NDArray[np.int64]
    synops: int = 0
    rasters: tuple[NDArray[np.bool_], ...] | None = None
    v: tuple[NDArray[np.float32], ...] | None = None
    input_image: NDArray[np.int8] | None = None
    n_input_events: int = 0
    compute_s: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        out = np.asarray(self.output)
        if out.dtype != np.bool_ or out.ndim != 4:
            msg = f"SpikeRecord.output must be bool (T, C, H, W), got {out.dtype.name} {out.shape}"
            raise ValueError(msg)
        counts = np.asarray(self.layer_counts, dtype=np.int64)
        if counts.shape != (len(self.layer_names),):
            msg = (
                f"SpikeRecord.layer_counts must have one entry per layer "
                f"({len(self.layer_names)}), got shape {counts.shape}"
            )
            raise ValueError(msg)
        object.__setattr__(self, "output", readonly(out))
        object.__setattr__(self, "layer_counts", readonly(counts))
        if self.rasters is not None:
            object.__setattr__(self, "rasters", tuple(readonly(r) for r in self.rasters))
        if self.v is not None:
            object.__setattr__(self, "v", tuple(readonly(x) for x in self.v))
        if self.input_image is not None:
            object.__setattr__(self, "input_image", readonly(self.input_image))

    @property
    def n_steps(self) -> int:
        """Number of simulation steps T."""
        return int(self.output.shape[0])

    @property
    def output_shape(self) -> tuple[int, int]:
        """Output grid ``(H, W)`` (channels are reduced by the decoders)."""
        return int(self.output.shape[2]), int(self.output.shape[3])

    def output_counts(self) -> NDArray[np.int64]:
        """Return spikes per output neuron summed over time and channels, int64 (H, W)."""
        return np.asarray(self.output.sum(axis=(0, 1)), dtype=np.int64)
