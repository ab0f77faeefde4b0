"""The runner's fused numba path (encode + network in one call) against the generic path."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from nrtool.errors import SnnError
from nrtool.snn import NeuronConfig, NumbaBackend, SnnConfig, build_network, lif_params, present
from nrtool.snn.encode import SaturationWarning


class _Generic:
    """A NumbaBackend seen without its fused method: present() takes the generic path."""

    def __init__(self, bk: NumbaBackend) -> None:
        self._bk = bk
        self.spec = bk.spec
        self.name = bk.name

    def __getattr__(self, name: str) -> Any:
        if name == "present_images":
            raise AttributeError(name)
        return getattr(self._bk, name)


def _images(rng: np.random.Generator, batch: int, hw: tuple[int, int]) -> np.ndarray:
    img = np.zeros((batch, *hw), np.int8)
    m = rng.random(img.shape) < 0.2
    img[m] = np.where(rng.random(int(m.sum())) < 0.6, 1, -1)
    return img


@pytest.mark.parametrize(
    "cfg",
    [
        SnnConfig(input_hw=(40, 56), w_c=12.0),
        SnnConfig(
            input_hw=(40, 56),
            w_c=12.0,
            neuron=NeuronConfig(one_spike=True, adaptive_threshold=True, lbound=-70.0),
        ),
        SnnConfig(input_hw=(40, 56), w_c=12.0, poisson_mode="bernoulli", record_v=True),
        SnnConfig(input_hw=(40, 56), w_c=12.0, reset_between_frames=True),
    ],
    ids=["default", "parity-switches", "bernoulli-record-v", "reset"],
)
def test_fused_path_equals_the_generic_path(cfg: SnnConfig) -> None:
    spec = build_network(cfg)
    bk = NumbaBackend(spec, lif_params(cfg.neuron, cfg.dt_ms))
    generic = _Generic(bk)
    ra, rb = np.random.default_rng(1), np.random.default_rng(1)
    sa, sb = bk.init_state(2), bk.init_state(2)
    rng = np.random.default_rng(0)
    n_out = 0
    for _ in range(3):
        imgs = _images(rng, 2, cfg.input_hw)
        recs_a, sa = present(bk, cfg, imgs, sa, ra)
        recs_b, sb = present(generic, cfg, imgs, sb, rb)
        for a, b in zip(recs_a, recs_b, strict=True):
            assert np.array_equal(a.output, b.output)
            assert a.rasters is not None and b.rasters is not None
            assert all(np.array_equal(x, y) for x, y in zip(a.rasters, b.rasters, strict=True))
            assert np.array_equal(a.layer_counts, b.layer_counts)
            assert a.synops == b.synops
            assert a.n_input_events == b.n_input_events
            if cfg.record_v:
                assert a.v is not None and b.v is not None
                assert all(np.array_equal(x, y) for x, y in zip(a.v, b.v, strict=True))
            n_out += int(a.output.sum())
        for f in ("v", "refrac", "theta", "spk", "spk_n"):
            assert np.array_equal(getattr(sa, f), getattr(sb, f)), f
    assert n_out > 0
    assert ra.random() == rb.random()  # the generators were advanced alike


def test_fused_path_checks_its_inputs() -> None:
    cfg = SnnConfig(input_hw=(40, 56))
    spec = build_network(cfg)
    bk = NumbaBackend(spec, lif_params(cfg.neuron, cfg.dt_ms))
    st = bk.init_state(1)
    imgs = np.ones((1, 40, 56), np.int8)
    with pytest.raises(SnnError, match="network expects"):
        bk.present_images(imgs[:, :30], 100.0, 50.0, 20, 1.0, "bindsnet", 1, st)
    with pytest.raises(SnnError, match="streams"):
        bk.present_images(np.ones((2, 40, 56), np.int8), 100.0, 50.0, 20, 1.0, "bindsnet", 1, st)
    with pytest.raises(ValueError, match="non-negative"):
        bk.present_images(imgs, np.inf, 50.0, 20, 1.0, "bindsnet", 1, st)
    with pytest.warns(SaturationWarning):
        bk.present_images(imgs, 1000.0, 50.0, 20, 1.0, "bernoulli", 1, st)
