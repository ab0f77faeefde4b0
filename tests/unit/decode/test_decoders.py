"""FST decoding (spec §7) and the registered decoders, incl. the §8.4 ablations."""

from __future__ import annotations

import numpy as np
import pytest

from nrtool.core.records import SpikeRecord
from nrtool.decode import DECODERS, DecodeConfig, activation_map, first_spike_times, obstacle_points
from nrtool.errors import NrtoolError, UnknownPluginError


def _record(raster: np.ndarray, image: np.ndarray | None = None) -> SpikeRecord:
    return SpikeRecord(
        t_us=0, dt_ms=1.0, t_sim_ms=20.0, output=raster, layer_names=("input", "l1", "l2"),
        layer_counts=np.zeros(3, np.int64), input_image=image,
    )  # fmt: skip


def test_fst_activation_and_points() -> None:
    r = np.zeros((20, 2, 13, 18), bool)
    r[0, 0, 0, 0] = True  # step 0 → FST 1 ms → activation 1
    r[9, 1, 1, 1] = True  # step 9 → FST 10 ms: exactly at t_act·T_sim
    r[10, 0, 2, 2] = True  # step 10 → 11 ms: not an obstacle point
    r[5, 1, 2, 2] = True  # a second channel spiking earlier wins (min over channels)
    r[19, 0, 3, 3] = True
    fst = first_spike_times(r, 1.0)
    assert fst[0, 0] == 1.0
    assert fst[1, 1] == 10.0
    assert fst[2, 2] == 6.0
    assert fst[3, 3] == 20.0
    assert np.isinf(fst[5, 5])
    act = activation_map(fst, 20.0, 1.0)
    assert act[0, 0] == 1.0
    assert act[3, 3] == pytest.approx(0.05)
    assert act[5, 5] == 0.0
    pts = obstacle_points(fst, 0.5, 20.0)
    assert pts[0, 0]
    assert pts[1, 1]
    assert pts[2, 2]
    assert not pts[3, 3]
    assert not pts[5, 5]


def test_registry_lists_all_decoders() -> None:
    assert DECODERS.names() == ["fst", "random-events", "raw-events", "spike-count"]
    with pytest.raises(UnknownPluginError, match="fst"):
        DECODERS.get("fsst")


def test_fst_and_spike_count_decoders(rng: np.random.Generator) -> None:
    r = np.zeros((20, 1, 13, 18), bool)
    r[[2, 8, 14], 0, 4, 4] = True
    r[15, 0, 6, 6] = True
    rec = _record(r)
    cfg = DecodeConfig()
    om = DECODERS.get("fst")(rec, cfg, rng)
    assert om.mask.sum() == 1
    assert om.mask[4, 4]
    assert om.weight.max() == 1.0
    sc = DECODERS.get("spike-count")(rec, cfg, rng)
    assert sc.mask[4, 4]
    assert not sc.mask[6, 6]
    assert sc.activation[4, 4] == pytest.approx(0.15)
    weighted = DECODERS.get("fst")(rec, DecodeConfig(weight_by_activation=True), rng)
    assert weighted.weight[4, 4] == pytest.approx(0.9)  # FST 3 ms → (20 − 3 + 1)/20


def test_raw_and_random_event_ablations(rng: np.random.Generator) -> None:
    img = np.zeros((120, 160), np.int8)
    img[:, 120:] = 1  # right quarter
    rec = _record(np.zeros((20, 1, 13, 18), bool), img)
    raw = DECODERS.get("raw-events")(rec, DecodeConfig(), rng)
    assert raw.mask[:, -3:].all()
    assert not raw.mask[:, :12].any()
    assert np.isinf(raw.fst_ms).all()
    rnd = DECODERS.get("random-events")(rec, DecodeConfig(), np.random.default_rng(0))
    rnd2 = DECODERS.get("random-events")(rec, DecodeConfig(), np.random.default_rng(0))
    assert np.array_equal(rnd.mask, rnd2.mask)
    assert rnd.mask[:, :12].any()
    with pytest.raises(NrtoolError, match="input image"):
        DECODERS.get("raw-events")(_record(np.zeros((20, 1, 13, 18), bool)), DecodeConfig(), rng)


def test_random_event_image_keeps_the_count(rng: np.random.Generator) -> None:
    from nrtool.decode.ablations import random_event_image

    img = np.zeros((120, 160), np.int8)
    img[10:20, 10:30] = -1
    out = random_event_image(img, rng)
    assert np.count_nonzero(out) == 200
    assert out.dtype == np.int8
