"""Weights, configs and preprocessing of the C-SNN (spec §3, §4, §6.1)."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from nrtool.core.config import build_config
from nrtool.errors import ConfigError
from nrtool.snn import NETWORKS, SnnConfig, build_network, preprocess
from nrtool.snn.networks import draw_weights


def test_weights_uniform_fixed_per_seed_layer1_first() -> None:
    a = build_network(SnnConfig())
    b = build_network(SnnConfig())
    assert all(np.array_equal(x.weight, y.weight) for x, y in zip(a.layers, b.layers, strict=True))
    w1 = a.layers[0].weight
    assert w1.shape == (1, 1, 8, 8)
    assert w1.dtype == np.float32
    assert a.layers[1].weight.shape == (1, 1, 4, 4)
    assert float(w1.min()) >= 0.0
    assert float(w1.max()) < 7.0
    # Layer 1 is drawn first from make_rng(weight_seed): its draws open the stream.
    raw = np.random.default_rng(1).random((1, 1, 8, 8)) * 7.0
    assert np.allclose(w1, raw, atol=2**-14)


def test_exact_sum_grid() -> None:
    (w,) = draw_weights([(1, 1, 8, 8)], 7.0, 3)
    q = 2.0**-15  # ⌈log2(64·7)⌉ − 24 = −15
    assert np.all(np.mod(w.astype(np.float64), q) == 0)
    # Any order of summation gives the same float32 total.
    v = w.ravel()
    assert np.float32(np.sum(v)) == np.float32(np.sum(v[::-1])) == np.float32(np.sum(np.sort(v)))
    (raw,) = draw_weights([(1, 1, 8, 8)], 7.0, 3, exact_sums=False)
    assert np.abs(raw.astype(np.float64) - w).max() <= q


def test_registry_and_config_errors() -> None:
    assert {"csnn1", "csnn2"} <= set(NETWORKS.names())
    with pytest.raises(ValidationError, match="not a preset"):
        SnnConfig(network="nope")
    with pytest.raises(ValidationError, match="multiple of dt_ms"):
        SnnConfig(t_sim_ms=20.5)
    with pytest.raises(ConfigError, match=r"snn\.w_c"):
        build_config(SnnConfig, {}, ["w_c=-1"], where="snn")
    cfg = build_config(SnnConfig, {}, ["w_c=5", "neuron.one_spike=true"])
    assert cfg.w_c == 5.0
    assert cfg.neuron.one_spike
    assert cfg.n_steps == 20
    assert cfg.r_off == 50.0


def test_preprocess_erodes_then_or_pools() -> None:
    img = np.zeros((240, 320), np.int8)
    img[100, 100] = 1  # isolated speckle: removed by s_BE = 2
    img[10:30, 10:30] = -1  # blob: survives
    out = preprocess(img, SnnConfig())
    assert out.shape == (120, 160)
    assert out[50, 50] == 0
    assert (out[6:14, 6:14] == -1).all()
    kept = preprocess(img, SnnConfig(erosion=0))
    assert kept[50, 50] == 1
