"""Event-image agreement metrics: oracles (identical, disjoint, flipped) and properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nrtool.metrics import events as em

labels = arrays(np.int8, (3, 5, 6), elements=st.sampled_from([-1, 0, 0, 1]))
nets = arrays(np.int32, (2, 4, 7), elements=st.integers(-3, 3))


def test_identical_images_agree_perfectly(rng: np.random.Generator) -> None:
    img = rng.choice(np.array([-1, 0, 1], np.int8), (4, 20, 30))
    a = em.agreement(img, img)
    assert a == {
        "corr": 1.0,
        "iou": 1.0,
        "precision": 1.0,
        "recall": 1.0,
        "polarity_agreement": 1.0,
    }


def test_disjoint_masks_give_zero_overlap() -> None:
    a = np.zeros((6, 6), np.int8)
    b = np.zeros((6, 6), np.int8)
    a[:3] = 1
    b[3:] = 1
    ov = em.mask_overlap(a, b)
    assert (ov["iou"], ov["precision"], ov["recall"]) == (0.0, 0.0, 0.0)
    assert math.isnan(em.polarity_agreement(a, b))  # no pixel active in both
    assert em.polarity_correlation(a, b) < 0  # ON where the other is quiet, and vice versa


def test_polarity_flip_gives_minus_one(rng: np.random.Generator) -> None:
    img = rng.choice(np.array([-1, 0, 1], np.int8), (30, 40))
    assert em.polarity_correlation(img, -img) == pytest.approx(-1.0)
    assert em.polarity_agreement(img, -img) == 0.0
    assert em.iou(img, -img) == 1.0


def test_undefined_ratios_are_nan_not_numbers() -> None:
    z = np.zeros((4, 4), np.int8)
    one = z.copy()
    one[1, 1] = 1
    assert math.isnan(em.polarity_correlation(z, one))  # constant image
    assert math.isnan(em.iou(z, z))
    assert math.isnan(em.precision(z, one))
    assert em.recall(z, one) == 0.0
    assert math.isnan(em.count_ratio(5, 0))
    assert em.count_ratio(5, 10) == 0.5
    with pytest.raises(ValueError, match="equal shapes"):
        em.iou(z, np.zeros((3, 4), np.int8))


def test_net_polarity_counts_and_active_counts() -> None:
    net_r = np.array([[3, 0, -2, 0]])
    cnt_r = np.array([[3, 2, 2, 0]])  # pixel 1: one ON and one OFF, balanced
    net_e = np.array([[1, 0, 1, 1]])
    cnt_e = np.array([[1, 0, 1, 1]])
    a = em.agreement(net_e, net_r, cnt_e, cnt_r)
    assert a["iou"] == pytest.approx(2 / 4)  # active: ref {0, 1, 2}, emu {0, 2, 3}
    assert a["precision"] == pytest.approx(2 / 3)
    assert a["recall"] == pytest.approx(2 / 3)
    assert a["polarity_agreement"] == pytest.approx(1 / 2)  # pixel 0 agrees, pixel 2 not
    assert a["corr"] == pytest.approx(float(np.corrcoef(net_e.ravel(), net_r.ravel())[0, 1]))


def test_pool_sum_and_pool_labels() -> None:
    img = np.zeros((5, 5), np.int8)
    img[0, 0], img[0, 1], img[4, 4] = 1, -1, -1
    np.testing.assert_array_equal(em.pool_sum(img, 2), [[0, 0, 0], [0, 0, 0], [0, 0, -1]])
    np.testing.assert_array_equal(em.pool_labels(img, 2), [[1, 0, 0], [0, 0, 0], [0, 0, -1]])
    stack = np.stack([img, -img])
    assert em.pool_sum(stack, 3).shape == (2, 2, 2)
    np.testing.assert_array_equal(em.pool_labels(img, 1), img)
    with pytest.raises(ValueError, match=">= 1"):
        em.pool_sum(img, 0)


def test_activity_and_registry() -> None:
    img = np.zeros((2, 5), np.int8)
    img[0, :3] = 1
    a = em.activity(3, 1, 0.5, img)
    assert a["n_events"] == 4
    assert a["on_fraction"] == 0.75
    assert a["events_per_s"] == 8.0
    assert a["active_fraction"] == 0.3
    assert set(em.EVENT_METRICS.names()) >= {"corr", "iou", "precision", "recall"}
    assert em.EVENT_METRICS.get("iou") is em.iou


@settings(max_examples=60, deadline=None)
@given(a=labels, b=labels)
def test_properties_symmetry_bounds_and_sign(a: np.ndarray, b: np.ndarray) -> None:
    r = em.polarity_correlation(a, b)
    if not math.isnan(r):
        assert -1.0 <= r <= 1.0
        assert em.polarity_correlation(b, a) == pytest.approx(r)
        assert em.polarity_correlation(a, -b) == pytest.approx(-r)
        xf = np.corrcoef(a.ravel().astype(float), b.ravel().astype(float))[0, 1]
        assert r == pytest.approx(xf, abs=1e-12)
    ov = em.mask_overlap(a, b)
    if not math.isnan(ov["iou"]):
        assert 0.0 <= ov["iou"] <= 1.0
        assert em.iou(b, a) == ov["iou"]
        for k in ("precision", "recall"):
            if not math.isnan(ov[k]):
                assert ov["iou"] <= ov[k] + 1e-12
    # Pooling never loses activity: a block is active iff one of its pixels is.
    pooled = em.pool_labels(a, 2)
    assert (np.count_nonzero(pooled) > 0) == (np.count_nonzero(a) > 0)


@settings(max_examples=40, deadline=None)
@given(a=nets, b=nets)
def test_integer_correlation_matches_float_formula(a: np.ndarray, b: np.ndarray) -> None:
    r = em.polarity_correlation(a, b)
    rf = em.polarity_correlation(a.astype(np.float64), b.astype(np.float64))
    if math.isnan(r):
        assert math.isnan(rf)
    else:
        assert r == pytest.approx(rf, abs=1e-12)


def test_pairwise_matrix_symmetric() -> None:
    rng = np.random.default_rng(3)
    imgs = {k: rng.choice(np.array([-1, 0, 1], np.int8), (2, 8, 8)) for k in "abc"}
    names, m = em.pairwise_matrix(imgs, em.iou)
    assert names == ["a", "b", "c"]
    np.testing.assert_array_equal(m, m.T)
    np.testing.assert_array_equal(np.diag(m), 1.0)
