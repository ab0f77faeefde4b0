"""LIF semantics (spec §6.2–§6.3) and the §13 oracles 3–5, on every CPU backend."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nrtool.errors import ConfigError
from nrtool.snn import (
    LIFState,
    NeuronConfig,
    NumbaBackend,
    NumpyBackend,
    SnnConfig,
    build_network,
    conv_out,
    lif_params,
    lif_step,
    trains_from_dense,
)
from nrtool.snn.config import LayerConfig
from nrtool.snn.functional import correlate, lif_init
from nrtool.snn.networks import LayerSpec, NetworkSpec

P = lif_params(NeuronConfig(), 1.0)


def _state(n: int = 1) -> LIFState:
    return lif_init((1, 1, 1, n), P)


def test_conv_shapes_oracle_3() -> None:
    spec = build_network(SnnConfig())
    assert spec.input_shape == (1, 120, 160)
    assert [ly.out_shape for ly in spec.layers] == [(1, 29, 39), (1, 13, 18)]
    # The paper's printed stride 4 for layer 2 cannot give 13×18 (A8).
    assert (conv_out(29, 4, 4), conv_out(39, 4, 4)) == (7, 9)
    s4 = build_network(
        SnnConfig(layers=(LayerConfig(kernel=8, stride=4), LayerConfig(kernel=4, stride=4)))
    )
    assert s4.output_shape == (1, 7, 9)
    one = build_network(SnnConfig(network="csnn1"))
    assert one.output_shape == (1, 13, 18)
    assert len(one.layers) == 1


def test_kernel_too_large_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match=r"snn.layers\[1\]"):
        build_network(SnnConfig(layers=(LayerConfig(kernel=8, stride=4), LayerConfig(kernel=40))))


def test_correlate_is_cross_correlation_without_flip() -> None:
    s = np.zeros((1, 1, 4, 4), bool)
    s[0, 0, 0, 0] = True
    w = np.arange(4, dtype=np.float32).reshape(1, 1, 2, 2)
    out = correlate(s, w, 1)
    # The top-left input only reaches output (0, 0) through kernel element (0, 0).
    assert out[0, 0, 0, 0] == 0.0
    assert out.shape == (1, 1, 3, 3)
    s[0, 0, 0, 0], s[0, 0, 1, 1] = False, True
    assert correlate(s, w, 1)[0, 0, 0, 0] == 3.0  # element (1, 1), no flip


def test_hand_computed_subthreshold_trajectory() -> None:
    d = math.exp(-1.0 / 100.0)
    st = _state()
    v_expected = -62.0
    for _ in range(3):
        s, st = lif_step(np.full((1, 1, 1, 1), 3.0, np.float32), st, P)
        v_expected = -62.0 + (v_expected + 62.0) * d + 3.0
        assert not s.any()
        assert float(st.v.ravel()[0]) == pytest.approx(v_expected, abs=1e-4)
    assert float(st.refrac.ravel()[0]) == -3.0  # counts down from 0 every step


def test_threshold_is_greater_or_equal() -> None:
    # v = rest + x exactly at threshold spikes (BindsNET ≥, the paper writes >).
    s, st = lif_step(np.full((1, 1, 1, 1), 10.0, np.float32), _state(), P)
    assert s.all()
    assert float(st.v.ravel()[0]) == -62.0
    assert float(st.refrac.ravel()[0]) == 5.0
    s, _ = lif_step(np.full((1, 1, 1, 1), 9.999, np.float32), _state(), P)
    assert not s.any()


def test_refractory_window_oracle_5() -> None:
    st = _state()
    spikes = []
    for _ in range(14):
        s, st = lif_step(np.full((1, 1, 1, 1), 50.0, np.float32), st, P)
        spikes.append(bool(s.any()))
    # Spike at k = 0; input at k+1 … k+5 ignored; integrated again (and spiking) at k+6.
    assert [k for k, x in enumerate(spikes) if x] == [0, 6, 12]


def test_input_during_refractoriness_is_discarded_not_buffered() -> None:
    st = _state()
    _, st = lif_step(np.full((1, 1, 1, 1), 50.0, np.float32), st, P)
    for _ in range(5):  # large input while refractory: dropped
        _, st = lif_step(np.full((1, 1, 1, 1), 50.0, np.float32), st, P)
    assert float(st.v.ravel()[0]) == -62.0


def test_one_spike_keeps_one_but_resets_all() -> None:
    p = lif_params(NeuronConfig(one_spike=True), 1.0)
    st = lif_init((2, 1, 1, 5), p)
    s, st = lif_step(np.full((2, 1, 1, 5), 20.0, np.float32), st, p, choice_u=np.array([0.0, 0.99]))
    assert s.reshape(2, 5).sum(axis=1).tolist() == [1, 1]
    assert s.reshape(2, 5)[0, 0]
    assert s.reshape(2, 5)[1, 4]
    assert (st.v == -62.0).all()
    assert (st.refrac == 5.0).all()
    with pytest.raises(ValueError, match="choice_u"):
        lif_step(np.zeros((1, 1, 1, 1), np.float32), _state(), p)


def test_adaptive_threshold_parity_grows_per_spike() -> None:
    p = lif_params(NeuronConfig(adaptive_threshold=True), 1.0)
    st = lif_init((1, 1, 1, 1), p)
    _, st = lif_step(np.full((1, 1, 1, 1), 20.0, np.float32), st, p)
    assert float(st.theta.ravel()[0]) == pytest.approx(0.05)
    off = lif_params(NeuronConfig(), 1.0)
    assert float(off.theta_plus) == 0.0
    assert not off.adaptive


def _spec_all(w: float) -> NetworkSpec:
    """8×8 input → (4×4, stride 2) → 3×3 → (3×3, stride 1) → 1×1, all weights ``w``."""
    l1 = LayerSpec("l1", (1, 8, 8), (1, 3, 3), 4, 2, np.full((1, 1, 4, 4), w, np.float32))
    l2 = LayerSpec("l2", (1, 3, 3), (1, 1, 1), 3, 1, np.full((1, 1, 3, 3), w, np.float32))
    return NetworkSpec((1, 8, 8), (l1, l2))


@pytest.mark.parametrize("backend", [NumbaBackend, NumpyBackend])
def test_one_step_delay_per_connection_oracle_4(backend: type) -> None:
    spec = _spec_all(20.0)
    assert spec.layers[0].out_shape == (1, 3, 3)
    assert spec.layers[1].kernel == 3
    bk = backend(spec, P)
    dense = np.zeros((20, 1, 1, 8, 8), bool)
    dense[0, 0, 0, 3, 3] = True  # one input spike at step 0
    res, _ = bk.run(trains_from_dense(dense), bk.init_state(1))
    l1, l2 = res.rasters
    assert np.flatnonzero(l1.reshape(20, -1).any(axis=1)).tolist() == [1]
    first_l2 = int(np.flatnonzero(l2.reshape(20, -1).any(axis=1))[0])
    assert first_l2 == 2  # FST = (2 + 1)·dt = 3 ms
