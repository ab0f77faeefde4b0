"""``nrtool bench snn`` backend rows: time per presentation of each backend vs dense numpy.

One presentation = Poisson encoding of a 120×160 rate map plus T_sim = 20 ms at dt = 1 ms of the
default two-layer network, state carried over (warm state after a few presentations), single
thread (numba is serial; torch runs with ``torch.set_num_threads(1)``). Inputs: random event
images with 0 %, 2 % and 10 % active pixels (half ON at 100 Hz, half OFF at 50 Hz), B = 1 and
B = 64 independent streams. The baseline is the dense numpy reference
(:class:`~nrtool.snn.backends.NumpyBackend`: a full sliding-window correlation and a dense LIF
update per step) run on the **same** input trains in the same process; every row says whether
its spikes matched the baseline's exactly (``spikes_match``).

Columns: ``ms_per_presentation`` (encode + network, per stream), ``network_ms`` and
``encode_ms`` (its parts), ``baseline_ms_per_presentation`` (numpy: the same encode + the dense
network, per stream), ``ratio`` = baseline / ours, ``floor_ms`` / ``floor_ratio`` (numba, B = 1:
the event-driven arithmetic floor, i.e. the same number of scattered weight additions plus the
dense branch-free LIF update of every neuron at every step, with no spike lists, rasters or
bookkeeping; ratio = network_ms / floor_ms). Every number is measured in the run.

The rows against BindsNET (a whole presentation, rate map to decoding, on the same network and
input spikes) are :mod:`nrtool.experiments.bench_snn`'s: they need the decoder, which this
package may not import.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np

from nrtool.core.timing import median_seconds
from nrtool.snn.backends import Backend, NumbaBackend, NumpyBackend
from nrtool.snn.config import SnnConfig
from nrtool.snn.encode import SpikeTrains, encode
from nrtool.snn.functional import lif_params
from nrtool.snn.networks import build_network
from nrtool.transforms.event_image import rate_map

__all__ = ["event_image", "run"]


def event_image(density: float, rng: np.random.Generator, hw: tuple[int, int] = (120, 160)) -> Any:
    """Return an int8 event image with ``density`` of its pixels active, half ON, half OFF."""
    n = round(density * hw[0] * hw[1])
    img = np.zeros(hw[0] * hw[1], np.int8)
    pos = rng.choice(img.size, size=n, replace=False)
    img[pos] = np.where(np.arange(n) % 2 == 0, 1, -1)
    return img.reshape(hw)


def _median_ms(fn: Callable[[], Any], reps: int) -> float:
    """Median wall time of ``reps`` calls of ``fn`` in ms (core.timing.median_seconds)."""
    return median_seconds(fn, reps)[0] * 1e3


def _floor_ms(bk: NumbaBackend, synops: int, reps: int, rng: np.random.Generator) -> float:
    from nrtool.snn.kernels import floor_kernel

    n = bk.n_neurons
    targets = rng.integers(0, n, size=max(synops, 0)).astype(np.int64)
    w_idx = rng.integers(0, bk._w_flat.size, size=max(synops, 0)).astype(np.int64)
    v = np.full(n, -62.0, np.float32)
    floor_kernel(targets, w_idx, bk._w_flat, n, 20, v)  # compile / warm
    return _median_ms(lambda: floor_kernel(targets, w_idx, bk._w_flat, n, 20, v), reps)


def _same(a: Any, b: Any) -> bool:
    return all(bool(np.array_equal(x, y)) for x, y in zip(a.rasters, b.rasters, strict=True))


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Measure every configuration; one row each (see the module docstring)."""
    cfg = SnnConfig()
    spec = build_network(cfg)
    params = lif_params(cfg.neuron, cfg.dt_ms)
    backends: dict[str, Backend] = {"numba": NumbaBackend(spec, params)}
    torch_threads = None
    try:
        import torch

        from nrtool.snn.torch_backend import TorchBackend

        torch_threads = torch.get_num_threads()
        torch.set_num_threads(1)
        backends["torch"] = TorchBackend(spec, params, "cpu")
    except ImportError:  # pragma: no cover - torch is a required dependency
        pass
    ref = NumpyBackend(spec, params)
    rng = np.random.default_rng(2024)
    rows: list[dict[str, Any]] = []
    reps1, reps64 = (7, 2) if quick else (41, 5)
    try:
        for density in (0.0, 0.02, 0.10):
            for batch in (1, 64):
                reps = reps1 if batch == 1 else reps64
                imgs = [event_image(density, rng) for _ in range(batch)]
                rates = np.stack([rate_map(im, cfg.r_on_hz, cfg.r_off) for im in imgs])
                enc_rng = np.random.default_rng(7)
                trains: SpikeTrains = encode(rates, cfg.n_steps, cfg.dt_ms, enc_rng)
                encode_ms = (
                    _median_ms(partial(encode, rates, cfg.n_steps, cfg.dt_ms, enc_rng), reps)
                    / batch
                )
                # Warm state: a few presentations first, so the state carries real activity.
                st_ref = ref.init_state(batch)
                for _ in range(2):
                    _, st_ref = ref.run(trains, st_ref)
                base_res, _ = ref.run(trains, st_ref)
                base_net = _median_ms(partial(ref.run, trains, st_ref), max(2, reps // 4))
                base_ms = base_net / batch + encode_ms
                for name, bk in backends.items():
                    st = bk.init_state(batch)
                    for _ in range(2):
                        _, st = bk.run(trains, st)
                    res, _ = bk.run(trains, st)
                    net_ms = _median_ms(partial(bk.run, trains, st), reps) / batch
                    ms = net_ms + encode_ms
                    row: dict[str, Any] = {
                        "backend": name,
                        "batch": batch,
                        "density": density,
                        "ms_per_presentation": ms,
                        "baseline_ms_per_presentation": base_ms,
                        "ratio": base_ms / ms if ms > 0 else None,
                        "network_ms": net_ms,
                        "encode_ms": encode_ms,
                        "input_spikes": trains.n_spikes / batch,
                        "synops": float(res.synops.mean()),
                        "spikes_match": _same(res, base_res),
                    }
                    if name == "numba" and batch == 1:
                        floor = _floor_ms(bk, int(res.synops[0]), reps, rng)  # type: ignore[arg-type]
                        row["floor_ms"] = floor
                        row["floor_ratio"] = net_ms / floor if floor > 0 else None
                    rows.append(row)
    finally:
        if torch_threads is not None:
            import torch

            torch.set_num_threads(torch_threads)
    return rows
