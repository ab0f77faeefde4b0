"""Stages S and N: Poisson encoding and the convolutional LIF network in BindsNET semantics.

``algorithms.md`` §4–§6. Public entry points: :class:`SnnConfig`, :func:`build_network`,
:func:`make_backend`, :func:`present` / :class:`SnnRunner`, :func:`encode`,
:func:`encode_images`. Torch is imported only by :mod:`nrtool.snn.torch_backend`, when the torch
backend is asked for, and by :mod:`nrtool.snn.peer_bindsnet` (BindsNET as a peer for
``nrtool bench snn``).
"""

from nrtool.snn.backends import BACKENDS, NumbaBackend, NumpyBackend, make_backend
from nrtool.snn.config import PRESETS, LayerConfig, NeuronConfig, SnnConfig
from nrtool.snn.encode import (
    SaturationWarning,
    SpikeTrains,
    encode,
    encode_images,
    trains_from_dense,
)
from nrtool.snn.functional import LIFParams, LIFState, NetworkState, lif_params, lif_step
from nrtool.snn.networks import NETWORKS, NetworkSpec, build_network, conv_out
from nrtool.snn.runner import SnnRunner, preprocess, present
from nrtool.snn.types import Backend, RunResult

__all__ = [
    "BACKENDS",
    "NETWORKS",
    "PRESETS",
    "Backend",
    "LIFParams",
    "LIFState",
    "LayerConfig",
    "NetworkSpec",
    "NetworkState",
    "NeuronConfig",
    "NumbaBackend",
    "NumpyBackend",
    "RunResult",
    "SaturationWarning",
    "SnnConfig",
    "SnnRunner",
    "SpikeTrains",
    "build_network",
    "conv_out",
    "encode",
    "encode_images",
    "lif_params",
    "lif_step",
    "make_backend",
    "preprocess",
    "present",
    "trains_from_dense",
]
