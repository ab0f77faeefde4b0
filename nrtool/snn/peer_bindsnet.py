"""BindsNET as a peer simulator of the C-SNN: the same network, weights and input spikes.

:class:`BindsnetPeer` builds nrtool's network (:func:`~nrtool.snn.networks.build_network`) in
BindsNET: an ``Input`` layer, one ``DiehlAndCookNodes`` layer per convolutional layer with the
LIF constants of :class:`~nrtool.snn.config.NeuronConfig`, and ``Conv2dConnection`` s whose
kernels are **nrtool's kernels** (``w=`` the float32 arrays of the built network, zero bias),
run by ``Network.run`` at ``dt``. It can be fed nrtool's input trains (:meth:`run_trains`, the
identity check: every layer's raster must equal nrtool's, spike for spike) or do a whole
presentation its own way (:meth:`present_rates`: ``bindsnet.encoding.poisson`` on the rate map,
``Network.run``, the output ``Monitor``), which is what ``nrtool bench snn --peer bindsnet``
times against nrtool's own presentation.

**Installing and importing.** BindsNET 0.3.4's metadata asks for torch ≥ 2.14, torchvision,
gymnasium, ale-py, scikit-learn, tensorboardX, … while nrtool pins torch 2.13; the network and
encoding modules import only torch and numpy. ``make peers`` therefore installs it with
``pip --no-deps`` (``requirements-peers.txt``), and :func:`load_bindsnet` imports
``bindsnet.network`` and ``bindsnet.encoding.encodings`` **without running the package's
``__init__``** (which imports every subpackage, ``datasets`` needing torchvision, ``analysis``
matplotlib, ``environment`` gymnasium): it registers the package as an empty module built from
its own import spec (``importlib.util.module_from_spec`` without ``exec_module``), so that the
submodules' absolute imports (``from bindsnet.network.nodes import …``) resolve normally. If
``bindsnet`` is already imported (say, a full install), that module is used as it is.

**Semantics bridged** (nrtool's :mod:`nrtool.snn.functional` is BindsNET's
``DiehlAndCookNodes.forward``; these are the places where a default differs):

* ``one_spike``: BindsNET's default is True and picks the surviving neuron with
  ``torch.multinomial`` from torch's global generator; nrtool's documented default (Flag A10)
  is False, and with it on nrtool picks the ``⌊u·n⌋``-th crossing neuron from the caller's
  uniforms. Equal in distribution, never in the draws, so the peer is built with
  ``one_spike=False`` and refuses a config with ``one_spike`` on (:class:`~nrtool.errors.SnnError`).
* learning: ``Network(learning=True)`` (BindsNET's default) turns on the adaptive threshold
  (θ grows by ``theta_plus`` per spike, summed over the batch). The paper runs without learning
  and nrtool's default ``adaptive_threshold = False`` is that, so the peer uses
  ``learning=False`` and refuses ``adaptive_threshold``.
* the decay ``exp(−dt/τ)``: BindsNET computes it in float32 torch arithmetic, nrtool in float64
  rounded once (:func:`~nrtool.snn.functional.lif_params`). They agree at the defaults (both
  0.99004984); where they do not, the layer's ``decay`` buffer is set to nrtool's value and
  :attr:`BindsnetPeer.bridged` says so.

Identical without bridging: the threshold test (``v ≥ v_thresh + θ`` on both sides), the order
leak → gated integration → refractory decrement → spike → refractory set and reset → lower
bound, the integration gate (BindsNET adds ``(r ≤ 0)·x``, nrtool selects ``v + x``: equal for
finite x), the synchronous stepping (every connection reads the previous step's spikes, one
step of delay per connection) and the state carried across ``run`` calls (the input layer's
last spikes included), which is nrtool's default ``reset_between_frames = False``. The exact-sum
weights (:mod:`nrtool.snn.networks`) make ``F.conv2d``'s sums order-independent.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from nrtool.errors import NrtoolError, SnnError
from nrtool.snn.config import SnnConfig
from nrtool.snn.encode import SpikeTrains
from nrtool.snn.functional import lif_params
from nrtool.snn.networks import NetworkSpec

__all__ = [
    "INSTALL_HINT",
    "BindsnetModules",
    "BindsnetPeer",
    "PeerUnavailableError",
    "bindsnet_available",
    "bindsnet_version",
    "load_bindsnet",
]

#: how to get the peer (a Makefile target)
INSTALL_HINT = "make peers"


class PeerUnavailableError(NrtoolError, ImportError):
    """The peer simulator is not installed."""

    def __init__(self, name: str = "bindsnet") -> None:
        self.name = name
        super().__init__(f"{name!r} is not installed; run: {INSTALL_HINT}")


@dataclass(frozen=True, slots=True)
class BindsnetModules:
    """The BindsNET classes and functions the peer uses (imported by :func:`load_bindsnet`)."""

    Network: Any
    Input: Any
    DiehlAndCookNodes: Any
    Conv2dConnection: Any
    Monitor: Any
    poisson: Any


def bindsnet_available() -> bool:
    """Return whether the ``bindsnet`` distribution can be imported (nothing is imported)."""
    return "bindsnet" in sys.modules or importlib.util.find_spec("bindsnet") is not None


def bindsnet_version() -> str | None:
    """Return the installed BindsNET version, or None."""
    try:
        return importlib.metadata.version("bindsnet")
    except importlib.metadata.PackageNotFoundError:
        return None


def load_bindsnet() -> BindsnetModules:
    """Import BindsNET's network and encoding modules without its package ``__init__``.

    See the module docstring for why; a ``bindsnet`` module that is already imported is used
    as it is.

    Raises:
        PeerUnavailableError: BindsNET is not installed.
    """
    if "bindsnet" not in sys.modules:
        spec = importlib.util.find_spec("bindsnet")
        if spec is None or spec.submodule_search_locations is None:
            raise PeerUnavailableError
        # The package object without executing bindsnet/__init__.py: its __path__ lets the
        # submodules be found, and nothing else of the package is imported.
        sys.modules["bindsnet"] = importlib.util.module_from_spec(spec)
    network = importlib.import_module("bindsnet.network")
    nodes = importlib.import_module("bindsnet.network.nodes")
    topology = importlib.import_module("bindsnet.network.topology")
    monitors = importlib.import_module("bindsnet.network.monitors")
    encodings = importlib.import_module("bindsnet.encoding.encodings")
    return BindsnetModules(
        Network=network.Network,
        Input=nodes.Input,
        DiehlAndCookNodes=nodes.DiehlAndCookNodes,
        Conv2dConnection=topology.Conv2dConnection,
        Monitor=monitors.Monitor,
        poisson=encodings.poisson,
    )


class BindsnetPeer:
    """nrtool's network in BindsNET for B streams (see the module docstring).

    Args:
        spec: the built network (its kernels are used as they are).
        cfg: the SNN config (neuron constants, ``dt_ms``, ``t_sim_ms``).
        batch: number of independent streams B.
        monitor_all: monitor the spikes of every layer (the identity check) or only of the
            output layer (what a decoder needs; the timed presentation).

    Raises:
        PeerUnavailableError: BindsNET is not installed.
        SnnError: ``one_spike`` or ``adaptive_threshold`` is on (no identical peer exists).
    """

    def __init__(
        self, spec: NetworkSpec, cfg: SnnConfig, batch: int = 1, *, monitor_all: bool = True
    ) -> None:
        n = cfg.neuron
        if n.one_spike:
            msg = (
                "snn.neuron.one_spike: BindsNET draws its one spike from torch's generator; "
                "the peer needs one_spike = false"
            )
            raise SnnError(msg)
        if n.adaptive_threshold:
            msg = (
                "snn.neuron.adaptive_threshold: BindsNET sums θ over its batch; the peer needs "
                "adaptive_threshold = false"
            )
            raise SnnError(msg)
        bn = load_bindsnet()
        self.modules = bn
        self.spec = spec
        self.n_steps = cfg.n_steps
        self.dt_ms = float(cfg.dt_ms)
        self.batch = int(batch)
        p = lif_params(n, cfg.dt_ms)
        net = bn.Network(dt=self.dt_ms, batch_size=self.batch, learning=False)
        net.add_layer(bn.Input(shape=list(spec.input_shape)), name="input")
        bridged: list[str] = []
        prev = "input"
        for ly in spec.layers:
            node = bn.DiehlAndCookNodes(
                shape=list(ly.out_shape),
                thresh=float(n.v_thresh),
                rest=float(n.v_rest),
                reset=float(n.v_reset),
                refrac=float(n.t_refrac_ms),
                tc_decay=float(n.tau_v_ms),
                theta_plus=float(n.theta_plus),
                tc_theta_decay=float(n.tc_theta_decay_ms),
                lbound=None if n.lbound is None else float(n.lbound),
                one_spike=False,
            )
            net.add_layer(node, name=ly.name)  # computes the decays and sets the batch size
            if float(node.decay) != float(p.decay):
                node.decay = torch.tensor(float(p.decay), dtype=torch.float32)
                bridged.append(f"{ly.name}.decay")
            conn = bn.Conv2dConnection(
                net.layers[prev],
                node,
                kernel_size=ly.kernel,
                stride=ly.stride,
                w=torch.tensor(np.array(ly.weight, np.float32)),
            )
            net.add_connection(conn, source=prev, target=ly.name)
            prev = ly.name
        watched = [ly.name for ly in spec.layers] if monitor_all else [spec.layers[-1].name]
        self.monitors: dict[str, Any] = {}
        for name in watched:
            mon = bn.Monitor(net.layers[name], state_vars=["s"])
            net.add_monitor(mon, name=name)
            self.monitors[name] = mon
        self.network = net
        self.bridged: tuple[str, ...] = tuple(bridged)
        # BindsNET turns a duration back into steps with int(time / dt): give it a duration
        # that cannot round down to T − 1 (n_steps·dt / dt can be 19.999… for some dt).
        t_ms = self.n_steps * self.dt_ms
        while int(t_ms / self.dt_ms) < self.n_steps:
            t_ms = float(np.nextafter(t_ms, np.inf))
        self._time_ms = t_ms

    def reset(self) -> None:
        """Fresh state: v = v_rest, refractory counters and last spikes 0 (all layers)."""
        self.network.reset_state_variables()

    def _rasters(self) -> tuple[NDArray[np.bool_], ...]:
        # Monitor.get concatenates the steps and, without a preallocated time, empties itself.
        return tuple(
            np.asarray(self.monitors[name].get("s").numpy(), np.bool_) for name in self.monitors
        )

    def run_trains(self, trains: SpikeTrains) -> tuple[NDArray[np.bool_], ...]:
        """Run one presentation of nrtool's input trains; state carries over.

        Args:
            trains: B streams of T steps on the network's input shape.

        Returns:
            Per monitored layer, bool (T, B, C, H, W) spikes (all layers with
            ``monitor_all``, else the output layer only).

        Raises:
            SnnError: the trains do not match the network's input shape, B or T.
        """
        if trains.shape != self.spec.input_shape or trains.batch != self.batch:
            msg = (
                f"input spikes of shape {trains.shape} × {trains.batch} streams; the peer has "
                f"{self.spec.input_shape} × {self.batch}"
            )
            raise SnnError(msg)
        if trains.n_steps != self.n_steps:
            msg = f"input spikes have {trains.n_steps} steps, the peer runs {self.n_steps}"
            raise SnnError(msg)
        dense = torch.from_numpy(trains.dense())  # a fresh, writable array
        with torch.no_grad():
            self.network.run(inputs={"input": dense}, time=self._time_ms)
        return self._rasters()

    def present_rates(self, rates: torch.Tensor) -> NDArray[np.bool_]:
        """One presentation BindsNET's way: its Poisson encoder, ``Network.run``, the monitor.

        Args:
            rates: float32 (B, C, H, W) rates in Hz (torch, on the CPU).

        Returns:
            bool (T, B, C, H, W) spikes of the output layer.
        """
        bn = self.modules
        with torch.no_grad():
            spikes = bn.poisson(datum=rates, time=self._time_ms, dt=self.dt_ms)
            self.network.run(inputs={"input": spikes}, time=self._time_ms)
        return self._rasters()[-1]
