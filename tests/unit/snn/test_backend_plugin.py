"""An SNN backend added through the ``nrtool.snn_backends`` entry point (issue 12 §3)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from nrtool.snn import BACKENDS, Backend, SnnConfig, SnnRunner, build_network, lif_params
from nrtool.snn.backends import make_backend

PLUGIN = '''
from nrtool.snn.backends import NumpyBackend


class EchoBackend(NumpyBackend):
    """The dense reference under another name: any class of the Backend protocol will do."""

    name = "echo"

    def __init__(self, spec, params, device="cpu"):
        super().__init__(spec, params)
        self.device = device
'''


def test_a_plugin_backend_is_built_configured_and_run(plugin_installer: Any) -> None:
    plugin_installer(
        "nrtool_fake_backend",
        PLUGIN,
        {"nrtool.snn_backends": {"echo": "nrtool_fake_backend:EchoBackend"}},
    )
    assert "echo" in BACKENDS.names()
    cfg = SnnConfig(backend="Echo")  # the config accepts the plugin's name, case-insensitive
    assert cfg.backend == "echo"
    spec = build_network(cfg)
    bk = make_backend("echo", spec, lif_params(cfg.neuron, cfg.dt_ms))
    assert isinstance(bk, Backend) and bk.name == "echo"
    # the runner uses it like a built-in and gets the reference's spikes
    img = np.zeros(cfg.input_hw, np.int8)
    img[40:80, 50:90] = 1
    ref = SnnRunner(cfg.model_copy(update={"backend": "numpy"})).step(
        img, np.random.default_rng(3), preprocessed=True
    )
    got = SnnRunner(cfg).step(img, np.random.default_rng(3), preprocessed=True)
    assert got.output.any()
    np.testing.assert_array_equal(got.output, ref.output)
    np.testing.assert_array_equal(got.layer_counts, ref.layer_counts)


def test_an_unknown_backend_is_a_config_error_naming_the_backends() -> None:
    with pytest.raises(
        ValidationError, match=r"unknown backend 'jax'; expected auto or one of numba"
    ):
        SnnConfig(backend="jax")
