"""Backend parity (numba event-driven, torch, dense numpy), state carry-over and the exact
end-to-end case of spec §13."""

from __future__ import annotations

import numpy as np
import pytest

from nrtool.errors import SnnError
from nrtool.snn import (
    NeuronConfig,
    NumbaBackend,
    NumpyBackend,
    SnnConfig,
    SnnRunner,
    build_network,
    encode,
    lif_params,
    make_backend,
)
from nrtool.snn.config import LayerConfig
from nrtool.snn.encode import SaturationWarning
from nrtool.transforms.event_image import rate_map


def _images(rng: np.random.Generator, n: int, density: float = 0.05) -> np.ndarray:
    imgs = np.zeros((n, 120, 160), np.int8)
    for k in range(n):
        m = rng.random((120, 160)) < density
        imgs[k][m] = np.where(rng.random(int(m.sum())) < 0.6, 1, -1)
        imgs[k, 30:70, 20 + 10 * k : 70 + 10 * k] = 1
    return imgs


def _assert_same(a, b) -> None:  # type: ignore[no-untyped-def]
    assert len(a.rasters) == len(b.rasters)
    for x, y in zip(a.rasters, b.rasters, strict=True):
        assert np.array_equal(x, y)
    assert np.array_equal(a.counts, b.counts)
    assert np.array_equal(a.synops, b.synops)


def _assert_same_state(ba, sa, bb, sb) -> None:  # type: ignore[no-untyped-def]
    na, nb = ba.to_network_state(sa), bb.to_network_state(sb)
    for x, y in zip(na.layers, nb.layers, strict=True):
        assert np.array_equal(x.v, y.v)
        assert np.array_equal(x.refrac, y.refrac)
        assert np.array_equal(x.theta, y.theta)
    for x, y in zip(na.spikes, nb.spikes, strict=True):
        assert np.array_equal(x, y)


def _parity(cfg: SnnConfig, backends: list, n_pres: int = 3, batch: int = 2) -> None:  # type: ignore[type-arg]
    spec = build_network(cfg)
    p = lif_params(cfg.neuron, cfg.dt_ms)
    bks = [b(spec, p) for b in backends]
    states = [b.init_state(batch) for b in bks]
    rng = np.random.default_rng(3)
    h, w = cfg.input_hw
    for _ in range(n_pres):  # state carried across presentations
        imgs = _images(rng, batch)[:, :h, :w]
        rates = np.stack([rate_map(im) for im in imgs])
        tr = encode(rates, cfg.n_steps, cfg.dt_ms, rng)  # the same trains for every backend
        u = rng.random((batch, cfg.n_steps, len(spec.layers))) if cfg.neuron.one_spike else None
        results = []
        for i, b in enumerate(bks):
            r, states[i] = b.run(tr, states[i], u, record_v=True)
            results.append(r)
        assert results[0].counts[:, -1].sum() > 0  # the comparison is not vacuous
        for r in results[1:]:
            _assert_same(results[0], r)
            for x, y in zip(results[0].v, r.v, strict=True):
                # Raw float32 weights: sums depend on their order (≤ a few ulps apart).
                assert np.array_equal(x, y) if cfg.exact_sums else np.allclose(x, y, atol=1e-3)
        if cfg.exact_sums:
            for b, s in zip(bks[1:], states[1:], strict=True):
                _assert_same_state(bks[0], states[0], b, s)


@pytest.mark.parametrize(
    "cfg",
    [
        SnnConfig(),
        SnnConfig(neuron=NeuronConfig(one_spike=True, adaptive_threshold=True, lbound=-70.0)),
        SnnConfig(
            layers=(
                LayerConfig(kernel=8, stride=4, channels=2),
                LayerConfig(kernel=4, stride=2, channels=3),
            )
        ),
        SnnConfig(network="csnn1"),
        SnnConfig(exact_sums=False, w_c=3.0, weight_seed=9),
    ],
    ids=["default", "parity-switches", "channels", "single-layer", "raw-weights"],
)
def test_numba_matches_dense_numpy_spike_for_spike(cfg: SnnConfig) -> None:
    _parity(cfg, [NumpyBackend, NumbaBackend])


@pytest.mark.torch
@pytest.mark.parametrize(
    "cfg",
    [SnnConfig(), SnnConfig(neuron=NeuronConfig(one_spike=True, adaptive_threshold=True))],
    ids=["default", "parity-switches"],
)
def test_torch_matches_numba_spike_for_spike(cfg: SnnConfig) -> None:
    from nrtool.snn.torch_backend import TorchBackend

    _parity(cfg, [NumbaBackend, TorchBackend], n_pres=2)


@pytest.mark.torch
def test_torch_surrogate_is_differentiable_and_forward_identical() -> None:
    import torch

    from nrtool.snn.torch_backend import TorchBackend

    cfg = SnnConfig()
    spec = build_network(cfg)
    p = lif_params(cfg.neuron, 1.0)
    plain = TorchBackend(spec, p)
    diff = TorchBackend(spec, p, surrogate=True, requires_grad=True)
    rng = np.random.default_rng(1)
    tr = encode(np.stack([rate_map(im) for im in _images(rng, 1, 0.2)]), 20, 1.0, rng)
    x = torch.tensor(tr.dense())
    out_a, _, _, _ = plain.forward(x, plain.init_state(1))
    out_b, _, _, _ = diff.forward(x, diff.init_state(1))
    for a, b in zip(out_a[-1], out_b[-1], strict=True):
        assert torch.equal(a, b.detach())
    loss = torch.stack(out_b[-1]).sum()
    loss.backward()  # type: ignore[no-untyped-call]
    g = diff.module.weights[0].grad
    assert g is not None
    assert float(g.abs().sum()) > 0


def test_reset_between_frames_and_carry_over() -> None:
    rng = np.random.default_rng(0)
    img = _images(rng, 1)[0]
    carry = SnnRunner(SnnConfig())
    reset = SnnRunner(SnnConfig(reset_between_frames=True))
    r1 = carry.step(img, np.random.default_rng(1), preprocessed=True)
    r2 = carry.step(img, np.random.default_rng(1), preprocessed=True)
    q1 = reset.step(img, np.random.default_rng(1), preprocessed=True)
    q2 = reset.step(img, np.random.default_rng(1), preprocessed=True)
    # Same trains: a reset network repeats itself exactly; a carrying one remembers.
    assert np.array_equal(q1.output, q2.output)
    assert np.array_equal(q1.output, r1.output)
    assert not np.array_equal(r1.output, r2.output)


def test_determinism_per_seed() -> None:
    img = _images(np.random.default_rng(0), 1)[0]
    outs = []
    for seed in (4, 4, 5):
        run = SnnRunner(SnnConfig())
        outs.append(run.step(img, np.random.default_rng(seed), preprocessed=True).output)
    assert np.array_equal(outs[0], outs[1])
    assert not np.array_equal(outs[0], outs[2])
    # Another weight seed gives another network.
    other = SnnRunner(SnnConfig(weight_seed=2))
    assert not np.array_equal(
        other.spec.layers[0].weight, SnnRunner(SnnConfig()).spec.layers[0].weight
    )


def test_exact_end_to_end_with_saturated_rates() -> None:
    # Bernoulli at 1000 Hz and dt = 1 ms spikes every step: everything is deterministic.
    cfg = SnnConfig(poisson_mode="bernoulli", r_on_hz=1000.0)
    run = SnnRunner(cfg)
    img = np.zeros((120, 160), np.int8)
    img[:, :80] = 1  # left half active
    with pytest.warns(SaturationWarning):
        rec = run.step(img, np.random.default_rng(0), preprocessed=True)
    l1, _l2 = rec.rasters  # type: ignore[misc]
    steps1 = np.flatnonzero(l1[:, 0, :, :19].reshape(20, -1).all(axis=1)).tolist()
    # Every fully covered L1 neuron fires at 1 (one-step delay), then after each 5-step
    # refractory window: 7, 13, 19. L1 columns ≥ 20 see no input and stay silent.
    assert steps1 == [1, 7, 13, 19]
    assert not l1[:, 0, :, 20:].any()
    out = rec.output[:, 0]
    assert np.flatnonzero(out[:, :, :9].reshape(20, -1).all(axis=1)).tolist() == [2, 8, 14]
    assert not out[:, :, 10:].any()
    from nrtool.decode.fst import activation_map, first_spike_times

    fst = first_spike_times(rec.output, 1.0)
    assert (fst[:, :9] == 3.0).all()
    assert np.isinf(fst[:, 10:]).all()
    act = activation_map(fst, 20.0, 1.0)
    assert act[:, :9] == pytest.approx(0.9)
    assert (act[:, 10:] == 0).all()
    assert rec.layer_counts[0] == 20 * 120 * 80


def test_backend_selection() -> None:
    spec = build_network(SnnConfig())
    p = lif_params(NeuronConfig(), 1.0)
    assert make_backend("auto", spec, p).name == "numba"
    with pytest.raises(SnnError, match="CPU only"):
        make_backend("numba", spec, p, "cuda")
    with pytest.raises(SnnError, match="must be"):
        make_backend("jax", spec, p)


@pytest.mark.gpu
@pytest.mark.torch
def test_cuda_torch_matches_numba_spike_for_spike() -> None:
    from functools import partial

    from nrtool.snn.torch_backend import TorchBackend

    _parity(SnnConfig(), [NumbaBackend, partial(TorchBackend, device="cuda")], n_pres=2, batch=4)
