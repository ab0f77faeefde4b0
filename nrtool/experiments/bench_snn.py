"""``nrtool bench snn``: the SNN's backends against a dense numpy network, and against BindsNET.

Two kinds of rows:

* **backend rows** (``backend``: numba, torch): :func:`nrtool.snn.bench.run`, encode + network
  per presentation of each backend against the dense numpy reference on the same trains;
* **peer rows** (``peer: "bindsnet"``, with ``--peer bindsnet``, the default): a **whole
  presentation** of nrtool against one of BindsNET 0.3.4 running the same network
  (:class:`~nrtool.snn.peer_bindsnet.BindsnetPeer`: nrtool's kernels, LIF constants and
  stepping), in the same process, on one core (numba is serial, torch gets
  ``set_num_threads(1)``), interleaved (a block of nrtool presentations, then one of BindsNET,
  repeated) so that both see the same machine load.

What is timed, per presentation and stream (wall clock, median over the repetitions):

* ``ms_per_presentation`` (nrtool, numba backend, the runner's path):
  :func:`nrtool.snn.runner.present` — rate map and Poisson encoding (one pass over the image's
  nonzero pixels, :func:`~nrtool.snn.encode.encode_images`), the network, the
  :class:`~nrtool.core.records.SpikeRecord` of every stream — and the registered ``fst``
  decoder (:func:`nrtool.decode.decoders.fst_decoder`: first-spike times, activation map,
  obstacle points) on each record;
* ``peer_ms`` (BindsNET): nrtool's :func:`~nrtool.transforms.event_image.rate_map` per image as
  a torch tensor, ``bindsnet.encoding.poisson`` (BindsNET's own encoder, the interval
  generator nrtool's ``bindsnet`` mode reproduces), ``Network.run`` with a ``Monitor`` on the
  output layer, and the same first-spike-time decoding (:mod:`nrtool.decode.fst`) of each
  stream's output raster;
* ``ratio`` = ``peer_ms / ms_per_presentation``.

``spikes_identical``: the spikes of **every layer** are equal, step for step, between BindsNET
and **each** nrtool backend (numba, numpy, torch: ``backends_checked``, comma-separated), over
several presentations with the state carried over, when all are fed the same input trains
(nrtool's encoder's; BindsNET's encoder draws from torch's generator, so its own trains are
only equal in distribution). ``output_spikes`` counts the output spikes compared (0 means the
check was vacuous, as at 0 % density). The comparison uses nrtool's documented defaults, under which
BindsNET's ``DiehlAndCookNodes`` are built with ``one_spike=False`` and the network with
``learning=False`` (:mod:`nrtool.snn.peer_bindsnet`).

Without BindsNET the peer part is one row ``{"peer": "bindsnet", "status": "not installed",
"hint": "make peers"}``. Every number is measured in the run; none is a constant.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from nrtool.decode.config import DecodeConfig
from nrtool.decode.decoders import fst_decoder
from nrtool.decode.fst import activation_map, first_spike_times, obstacle_points
from nrtool.snn.backends import NumbaBackend, make_backend
from nrtool.snn.bench import event_image
from nrtool.snn.bench import run as backend_rows
from nrtool.snn.config import SnnConfig
from nrtool.snn.encode import encode_images
from nrtool.snn.functional import lif_params
from nrtool.snn.networks import build_network
from nrtool.snn.runner import present
from nrtool.transforms.event_image import rate_map

__all__ = ["PEERS", "peer_rows", "run"]

#: ``--peer`` values (``none``: backend rows only)
PEERS = ("bindsnet", "none")
_DENSITIES = (0.0, 0.02, 0.10)
_BATCHES = (1, 64)
_BACKENDS = ("numba", "numpy", "torch")
_TIMED = (
    "per stream: rate map + Poisson encoding + network + records + FST decoding (nrtool, "
    "numba); rate map + bindsnet.encoding.poisson + Network.run + output monitor + FST "
    "decoding (BindsNET); one core, interleaved"
)


def run(quick: bool = False, peer: str = "bindsnet") -> list[dict[str, Any]]:
    """Backend rows, then the peer's rows (module docstring).

    Args:
        quick: fewer repetitions.
        peer: ``bindsnet`` or ``none``.

    Raises:
        ValueError: an unknown peer.
    """
    if peer not in PEERS:
        msg = f"peer must be one of {', '.join(PEERS)}, got {peer!r}"
        raise ValueError(msg)
    rows = backend_rows(quick=quick)
    if peer == "bindsnet":
        rows.extend(peer_rows(quick=quick))
    return rows


def _not_installed(status: str) -> list[dict[str, Any]]:
    from nrtool.snn.peer_bindsnet import INSTALL_HINT  # imports torch: only for the peer

    return [{"peer": "bindsnet", "status": status, "hint": INSTALL_HINT}]


def peer_rows(
    quick: bool = False,
    densities: tuple[float, ...] = _DENSITIES,
    batches: tuple[int, ...] = _BATCHES,
) -> list[dict[str, Any]]:
    """Measure nrtool against BindsNET; one row per (batch, density) (module docstring).

    Args:
        quick: fewer repetitions and presentations.
        densities: fractions of active pixels of the random event images.
        batches: numbers of streams B.

    Returns:
        The rows, or the single "not installed" row.
    """
    from nrtool.snn.peer_bindsnet import (  # imports torch: only for the peer
        PeerUnavailableError,
        bindsnet_available,
        bindsnet_version,
        load_bindsnet,
    )

    if not bindsnet_available():
        return _not_installed("not installed")
    try:
        load_bindsnet()
    except (PeerUnavailableError, ImportError) as err:
        return _not_installed(f"not importable ({err})")
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        rows = []
        for density in densities:
            for batch in batches:
                row = _peer_row(batch, density, quick)
                row["peer_version"] = bindsnet_version()
                rows.append(row)
        return rows
    finally:
        torch.set_num_threads(threads)


def _images(batch: int, density: float, n_sets: int, seed: int) -> list[Any]:

    rng = np.random.default_rng(seed)
    return [np.stack([event_image(density, rng) for _ in range(batch)]) for _ in range(n_sets)]


def _identity(batch: int, sets: list[Any], n_pres: int) -> tuple[bool, int, list[str]]:
    """Feed the same trains to BindsNET and to every nrtool backend; compare every layer."""
    from nrtool.snn.peer_bindsnet import BindsnetPeer  # imports torch: only for the peer

    cfg = SnnConfig()
    spec = build_network(cfg)
    params = lif_params(cfg.neuron, cfg.dt_ms)
    peer = BindsnetPeer(spec, cfg, batch, monitor_all=True)
    bks = {name: make_backend(name, spec, params) for name in _BACKENDS}
    states = {name: bk.init_state(batch) for name, bk in bks.items()}
    rng = np.random.default_rng(11)
    same = True
    n_out = 0
    for k in range(n_pres):
        trains, _ = encode_images(
            sets[k % len(sets)], cfg.r_on_hz, cfg.r_off, cfg.n_steps, cfg.dt_ms, rng
        )
        ref = peer.run_trains(trains)
        n_out += int(ref[-1].sum())
        for name, bk in bks.items():
            res, states[name] = bk.run(trains, states[name])
            same &= all(np.array_equal(a, b) for a, b in zip(ref, res.rasters, strict=True))
    return same, n_out, list(bks)


def _peer_row(batch: int, density: float, quick: bool) -> dict[str, Any]:
    import torch

    from nrtool.snn.peer_bindsnet import BindsnetPeer  # imports torch: only for the peer

    cfg = SnnConfig()
    dcfg = DecodeConfig()
    spec = build_network(cfg)
    # Several distinct image sets, cycled: a timing loop over one image would let the branch
    # predictors learn its trains.
    sets = _images(batch, density, 16 if batch == 1 else 2, seed=round(1000 * density) + batch)
    same, n_out, checked = _identity(batch, sets, 2 if quick else 3)

    bk = NumbaBackend(spec, lif_params(cfg.neuron, cfg.dt_ms))
    state = bk.init_state(batch)
    rng = np.random.default_rng(5)
    dec_rng = np.random.default_rng(6)

    def ours(imgs: Any) -> None:
        nonlocal state
        recs, state = present(bk, cfg, imgs, state, rng)
        for rec in recs:
            fst_decoder(rec, dcfg, dec_rng)

    peer = BindsnetPeer(spec, cfg, batch, monitor_all=False)

    def theirs(imgs: Any) -> None:
        rates = torch.from_numpy(np.stack([rate_map(im, cfg.r_on_hz, cfg.r_off) for im in imgs]))
        out = peer.present_rates(rates)
        for b in range(batch):
            fst = first_spike_times(out[:, b], cfg.dt_ms)
            activation_map(fst, cfg.t_sim_ms, cfg.dt_ms)
            obstacle_points(fst, dcfg.t_act, cfg.t_sim_ms)

    if batch == 1:
        blocks, per_block = (6, 40) if quick else (20, 100)
    else:
        blocks, per_block = (1, 3) if quick else (4, 5)
    t_ours, t_theirs = _interleaved(ours, theirs, sets, blocks, per_block)
    ms = t_ours / batch
    peer_ms = t_theirs / batch
    return {
        "peer": "bindsnet",
        "backend": "numba",
        "batch": batch,
        "density": density,
        "ms_per_presentation": ms,
        "peer_ms": peer_ms,
        "ratio": peer_ms / ms if ms > 0 else None,
        "spikes_identical": same,
        "backends_checked": ",".join(checked),
        "output_spikes": n_out,
        "reps": blocks * per_block,
        "peer_reps": blocks,
        "timed": _TIMED,
    }


def _interleaved(
    ours: Callable[[Any], None],
    theirs: Callable[[Any], None],
    sets: list[Any],
    blocks: int,
    per_block: int,
) -> tuple[float, float]:
    """Median ms per call of each side: ``blocks`` × (``per_block`` of ours, one of theirs).

    Each side is warmed up first (numba's cache load, torch's first conv, state with activity).
    """
    for k in range(3):
        ours(sets[k % len(sets)])
    theirs(sets[0])
    a: list[float] = []
    b: list[float] = []
    k = 0
    for _ in range(blocks):
        for _ in range(per_block):
            imgs = sets[k % len(sets)]
            k += 1
            t0 = time.perf_counter()
            ours(imgs)
            a.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        theirs(sets[k % len(sets)])
        b.append(time.perf_counter() - t0)
    return float(np.median(a) * 1e3), float(np.median(b) * 1e3)
