"""BindsNET as a peer (``make peers``, ``nrtool bench snn --peer``): identical spikes, rows.

Tests that need BindsNET skip without it; the "not installed" paths simulate its absence by
hiding the distribution from ``importlib.util.find_spec``.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from typing import Any

import numpy as np
import pytest

from nrtool.errors import SnnError
from nrtool.snn import NeuronConfig, SnnConfig, build_network, lif_params, make_backend
from nrtool.snn.encode import encode_images
from nrtool.snn.peer_bindsnet import (
    INSTALL_HINT,
    BindsnetPeer,
    PeerUnavailableError,
    bindsnet_available,
    load_bindsnet,
)

needs_bindsnet = pytest.mark.skipif(
    not bindsnet_available(), reason=f"BindsNET is not installed ({INSTALL_HINT})"
)

#: a small input (40×56 → 9×13 → 3×5) with strong weights, so that every layer spikes
SMALL = SnnConfig(input_hw=(40, 56), w_c=12.0)


def _images(rng: np.random.Generator, batch: int, density: float) -> np.ndarray:
    h, w = SMALL.input_hw
    img = np.zeros((batch, h, w), np.int8)
    m = rng.random(img.shape) < density
    img[m] = np.where(rng.random(int(m.sum())) < 0.6, 1, -1)
    return img


@pytest.fixture
def no_bindsnet(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make BindsNET look uninstalled (its import spec is not found, no module is loaded)."""
    real = importlib.util.find_spec

    def find_spec(name: str, *args: Any, **kwargs: Any) -> Any:
        if name == "bindsnet" or name.startswith("bindsnet."):
            return None
        return real(name, *args, **kwargs)

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)
    monkeypatch.delitem(sys.modules, "bindsnet", raising=False)


@needs_bindsnet
@pytest.mark.torch
@pytest.mark.parametrize("batch", [1, 3])
def test_spikes_identical_to_every_backend_with_state_carried_over(batch: int) -> None:
    spec = build_network(SMALL)
    params = lif_params(SMALL.neuron, SMALL.dt_ms)
    peer = BindsnetPeer(spec, SMALL, batch)
    assert peer.bridged == ()  # the default constants need no bridging
    backends = {n: make_backend(n, spec, params) for n in ("numba", "numpy", "torch")}
    states = {n: b.init_state(batch) for n, b in backends.items()}
    rng = np.random.default_rng(4)
    n_out = 0
    for density in (0.3, 0.0, 0.15):  # the silent presentation still integrates carried state
        trains, _ = encode_images(
            _images(rng, batch, density), SMALL.r_on_hz, SMALL.r_off, SMALL.n_steps, 1.0, rng
        )
        ref = peer.run_trains(trains)
        assert len(ref) == len(spec.layers)
        n_out += int(ref[-1].sum())
        for name, bk in backends.items():
            res, states[name] = bk.run(trains, states[name])
            for i, (a, b) in enumerate(zip(ref, res.rasters, strict=True)):
                assert np.array_equal(a, b), f"{name}: layer {i + 1} differs from BindsNET"
    assert n_out > 0  # not vacuous


@needs_bindsnet
def test_a_single_different_weight_breaks_identity() -> None:
    # The check can fail: BindsNET gets the weights it is given, and they matter.
    spec = build_network(SMALL)
    peer = BindsnetPeer(spec, SMALL, 1)
    conn = peer.network.connections[("input", "l1")]
    conn.w.data.mul_(0.5)
    bk = make_backend("numba", spec, lif_params(SMALL.neuron, SMALL.dt_ms))
    rng = np.random.default_rng(2)
    trains, _ = encode_images(_images(rng, 1, 0.3), SMALL.r_on_hz, SMALL.r_off, 20, 1.0, rng)
    ref = peer.run_trains(trains)
    res, _ = bk.run(trains, bk.init_state(1))
    assert not np.array_equal(ref[0], res.rasters[0])


@needs_bindsnet
def test_present_rates_uses_bindsnets_encoder() -> None:
    import torch

    spec = build_network(SMALL)
    peer = BindsnetPeer(spec, SMALL, 2, monitor_all=False)
    rates = torch.full((2, 1, *SMALL.input_hw), 100.0)
    out = peer.present_rates(rates)
    assert out.dtype == np.bool_
    assert out.shape == (SMALL.n_steps, 2, *spec.output_shape)
    assert out.any()


@needs_bindsnet
def test_loading_does_not_run_the_package_init() -> None:
    load_bindsnet()
    # bindsnet/__init__.py imports every subpackage (datasets needs torchvision); none is here.
    assert "bindsnet.datasets" not in sys.modules
    assert "bindsnet.analysis" not in sys.modules
    assert "torchvision" not in sys.modules


@pytest.mark.parametrize(
    "neuron",
    [NeuronConfig(one_spike=True), NeuronConfig(adaptive_threshold=True)],
    ids=["one_spike", "adaptive_threshold"],
)
def test_the_peer_refuses_what_it_cannot_reproduce(neuron: NeuronConfig) -> None:
    cfg = SnnConfig(input_hw=(40, 56), neuron=neuron)
    with pytest.raises(SnnError, match="peer needs"):
        BindsnetPeer(build_network(cfg), cfg, 1)


def test_load_without_bindsnet_names_the_make_target(no_bindsnet: None) -> None:
    assert not bindsnet_available()
    with pytest.raises(PeerUnavailableError, match="make peers"):
        load_bindsnet()


def test_peer_rows_without_bindsnet_are_one_not_installed_row(no_bindsnet: None) -> None:
    from nrtool.experiments.bench_snn import peer_rows

    assert peer_rows(quick=True) == [
        {"peer": "bindsnet", "status": "not installed", "hint": "make peers"}
    ]


_PEER_KEYS = {
    "peer",
    "batch",
    "density",
    "peer_ms",
    "ms_per_presentation",
    "ratio",
    "spikes_identical",
    "backends_checked",
}


@needs_bindsnet
@pytest.mark.torch
def test_peer_rows_have_the_required_keys_and_identical_spikes() -> None:
    from nrtool.experiments.bench_snn import peer_rows

    rows = peer_rows(quick=True, densities=(0.1,), batches=(1,))
    assert len(rows) == 1
    r = rows[0]
    assert set(r) >= _PEER_KEYS
    assert r["peer"] == "bindsnet"
    assert (r["batch"], r["density"]) == (1, 0.1)
    assert r["spikes_identical"] is True
    assert r["backends_checked"] == "numba,numpy,torch"
    assert r["output_spikes"] > 0
    assert r["ms_per_presentation"] > 0
    assert r["peer_ms"] > 0
    assert r["ratio"] == pytest.approx(r["peer_ms"] / r["ms_per_presentation"])


def test_bench_snn_json_without_bindsnet(
    cli: Any, no_bindsnet: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    import nrtool.experiments.bench_snn as bench_snn

    # The backend rows take ~15 s; their columns are checked by the slow test below. Patched
    # where the peer bench looks them up (it imports nrtool.snn.bench.run as backend_rows).
    monkeypatch.setattr(bench_snn, "backend_rows", lambda quick=False: [{"backend": "numba"}])
    code, out, _ = cli(["bench", "snn", "--quick", "--json"])
    assert code == 0
    rows = [json.loads(line) for line in out.splitlines() if line.strip()]
    assert rows[-1] == {"peer": "bindsnet", "status": "not installed", "hint": "make peers"}
    code, out, _ = cli(["bench", "snn", "--quick", "--json", "--peer", "none"])
    assert code == 0
    assert all("peer" not in json.loads(line) for line in out.splitlines() if line.strip())


def test_no_constant_stands_in_for_a_measurement() -> None:
    import nrtool.snn.bench as backend_bench

    assert not hasattr(backend_bench, "BINDSNET_MS")
    assert not hasattr(backend_bench, "PAPER_MS")


@pytest.mark.parametrize("name", ["emulate", "ingest", "trial", "startup"])
def test_only_bench_snn_takes_peer(cli: Any, name: str) -> None:
    code, _, err = cli(["bench", name, "--peer", "bindsnet"])
    assert code == 2
    assert "--peer" in err


@pytest.mark.slow
@pytest.mark.torch
def test_bench_snn_quick_json_has_no_constant_derived_columns(cli: Any, no_bindsnet: None) -> None:
    code, out, _ = cli(["bench", "snn", "--quick", "--json"])
    assert code == 0
    rows = [json.loads(line) for line in out.splitlines() if line.strip()]
    assert any(r.get("backend") == "numba" for r in rows)
    assert all(not k.startswith("speedup") and "bindsnet" not in k for r in rows for k in r)
    assert rows[-1] == {"peer": "bindsnet", "status": "not installed", "hint": "make peers"}
