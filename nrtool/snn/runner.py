"""Present event images to the C-SNN one by one → :class:`~nrtool.core.records.SpikeRecord`.

Per presentation (``algorithms.md`` §3–§6): event image at sensor resolution → binary erosion
``s_BE`` (E′) → resize to ``input_hw`` (P, OR-pooling by default) → rate map (r_ON, r_OFF) →
Poisson trains (S, from the caller's generator) → network (N) for ``T = t_sim/dt`` steps. The
rate map and the encoding run as one pass over the image's nonzero pixels
(:func:`~nrtool.snn.encode.encode_images`, the same trains as ``encode(rate_map(image))``). The
network state carries over between presentations unless ``reset_between_frames`` (A11). Only
``t_sim`` of simulated time elapses per presentation; wall-clock gaps are not simulated.

:func:`present` is the functional core (explicit state in, new state out); :class:`SnnRunner` is
a thin wrapper that keeps the state for callers that want a stateful object.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.records import SpikeRecord
from nrtool.snn.backends import Backend, RunResult, make_backend
from nrtool.snn.config import SnnConfig
from nrtool.snn.encode import draw_seed, encode, encode_images
from nrtool.snn.functional import lif_params
from nrtool.snn.networks import NetworkSpec, build_network
from nrtool.transforms.event_image import binary_erosion, resize_event_image

__all__ = ["SnnRunner", "preprocess", "present", "records_from_result"]


def preprocess(image: NDArray[np.int8], cfg: SnnConfig) -> NDArray[np.int8]:
    """Erode at sensor resolution, then resize to the SNN input (stages E′ and P).

    Args:
        image: int8 event image (+1/−1/0), shape (H0, W0).
        cfg: the SNN config (``erosion``, ``resize``, ``input_hw``).

    Returns:
        int8, shape ``cfg.input_hw``.
    """
    img = binary_erosion(np.asarray(image, np.int8), cfg.erosion)
    return resize_event_image(img, cfg.input_hw, cfg.resize)


def records_from_result(
    res: RunResult,
    spec: NetworkSpec,
    cfg: SnnConfig,
    *,
    t_us: Sequence[int],
    images: Sequence[NDArray[np.int8] | None],
    n_events: Sequence[int],
    compute_s: float,
) -> list[SpikeRecord]:
    """Split a batched :class:`RunResult` into one record per stream."""
    batch = res.counts.shape[0]
    names = spec.layer_names
    out = []
    for b in range(batch):
        rasters = tuple([r[:, b] for r in res.rasters])
        out.append(
            SpikeRecord(
                t_us=int(t_us[b]),
                dt_ms=cfg.dt_ms,
                t_sim_ms=cfg.t_sim_ms,
                output=rasters[-1],
                layer_names=names,
                layer_counts=res.counts[b],
                synops=int(res.synops[b]),
                rasters=rasters if cfg.record_rasters else None,
                v=tuple(x[:, b] for x in res.v) if res.v is not None else None,
                input_image=images[b],
                n_input_events=int(n_events[b]),
                compute_s=compute_s / batch,
            )
        )
    return out


def present(
    backend: Backend,
    cfg: SnnConfig,
    inputs: NDArray[np.int8],
    state: Any,
    rng: np.random.Generator,
    *,
    t_us: Sequence[int] | None = None,
    n_events: Sequence[int] | None = None,
) -> tuple[list[SpikeRecord], Any]:
    """Present one preprocessed event image per stream.

    Args:
        backend: from :func:`~nrtool.snn.backends.make_backend`.
        cfg: the SNN config.
        inputs: int8 event images at the SNN input size, shape (B, H_in, W_in) (or (H, W)).
        state: the backend's state for B streams.
        rng: Poisson generator, advanced in place.
        t_us: timestamps of the images (default 0).
        n_events: raw events behind each image (default: its nonzero pixels).

    Returns:
        One record per stream and the new state.
    """
    imgs = np.asarray(inputs, np.int8)
    if imgs.ndim == 2:
        imgs = imgs[None]
    # A read-only view (the caller's array keeps its flags): the records' input images are
    # views of it that SpikeRecord then takes as they are.
    imgs = imgs.view()
    imgs.flags.writeable = False
    batch = imgs.shape[0]
    t0 = time.perf_counter()
    if cfg.reset_between_frames:
        state = backend.reset_state(state)
    n_l = len(backend.spec.layers)
    fused = getattr(backend, "present_images", None)
    if fused is not None:
        # numba: rate map, encoding and network in one compiled call; the generator gives
        # the encoder's seed first and then the one_spike uniforms, as below.
        seed = draw_seed(rng)
        u = rng.random((batch, cfg.n_steps, n_l)) if cfg.neuron.one_spike else None
        res, state, n_active = fused(
            imgs, cfg.r_on_hz, cfg.r_off, cfg.n_steps, cfg.dt_ms, cfg.poisson_mode, seed,
            state, u, record_v=cfg.record_v,
        )  # fmt: skip
    else:
        # Rate map and Poisson encoding in one pass over the images' nonzero pixels: the same
        # trains as encode(rate_map(image)) (nrtool.snn.encode.encode_images).
        trains, n_active = encode_images(
            imgs, cfg.r_on_hz, cfg.r_off, cfg.n_steps, cfg.dt_ms, rng, cfg.poisson_mode
        )
        u = rng.random((batch, cfg.n_steps, n_l)) if cfg.neuron.one_spike else None
        res, state = backend.run(trains, state, u, record_v=cfg.record_v)
    dt = time.perf_counter() - t0
    ts = list(t_us) if t_us is not None else [0] * batch
    ne = list(n_events) if n_events is not None else n_active.tolist()
    recs = records_from_result(
        res, backend.spec, cfg, t_us=ts, images=list(imgs), n_events=ne, compute_s=dt
    )
    return recs, state


class SnnRunner:
    """Stateful convenience wrapper: network, backend and carried state of B streams.

    Args:
        cfg: the SNN config.
        batch: number of independent streams.
    """

    def __init__(self, cfg: SnnConfig, batch: int = 1) -> None:
        self.cfg = cfg
        self.spec = build_network(cfg)
        self.params = lif_params(cfg.neuron, cfg.dt_ms)
        self.backend = make_backend(cfg.backend, self.spec, self.params, cfg.device)
        self.batch = batch
        self.state = self.backend.init_state(batch)
        self._warm_up()

    def _warm_up(self) -> None:
        # Load the compiled kernels now (numba's cache load or JIT costs ~0.1–1 s on the first
        # call), so that the first presentation's compute time is representative. The result and
        # the throwaway state are discarded; the generator is private.
        rates = np.zeros((1, *self.spec.input_shape), np.float32)
        rates[0, 0, 0, 0] = 1.0
        trains = encode(rates, self.cfg.n_steps, self.cfg.dt_ms, np.random.default_rng(0))
        n_l = len(self.spec.layers)
        u = np.zeros((1, self.cfg.n_steps, n_l)) if self.cfg.neuron.one_spike else None
        self.backend.run(trains, self.backend.init_state(1), u, record_v=self.cfg.record_v)

    def reset(self) -> None:
        """Return to the fresh state (θ_a included)."""
        self.state = self.backend.init_state(self.batch)

    def step(
        self,
        image: NDArray[np.int8],
        rng: np.random.Generator,
        *,
        t_us: int = 0,
        n_events: int | None = None,
        preprocessed: bool = False,
    ) -> SpikeRecord:
        """Present one event image (batch 1).

        Args:
            image: int8 event image at sensor resolution (or at the SNN input size with
                ``preprocessed=True``).
            rng: Poisson generator.
            t_us: the image's timestamp in µs.
            n_events: raw events behind the image.
            preprocessed: skip erosion and resizing.
        """
        img = np.asarray(image, np.int8) if preprocessed else preprocess(image, self.cfg)
        ne = [int(np.count_nonzero(image))] if n_events is None else [int(n_events)]
        recs, self.state = present(
            self.backend, self.cfg, img[None], self.state, rng, t_us=[t_us], n_events=ne
        )
        return recs[0]
