"""Potential field and avoidance vector (spec §8) — §13 oracles 7 and 8."""

from __future__ import annotations

import numpy as np
import pytest

from nrtool.decode import (
    AvoidanceDecoder,
    PotentialFieldConfig,
    clip_phi,
    pf_step,
    potential,
    potential_field,
    to_end_effector,
)

CFG1 = PotentialFieldConfig(c_delta=1.0)


def _blob(rows: slice, cols: slice) -> np.ndarray:
    m = np.zeros((13, 18), bool)
    m[rows, cols] = True
    return m


def test_mean_gradient_telescopes_to_the_borders(rng: np.random.Generator) -> None:
    m = rng.random((13, 18)) < 0.15
    res = potential_field(m, CFG1)
    U = res.U
    for axis, g in ((0, res.grad_r), (1, res.grad_c)):
        u = np.moveaxis(U, axis, 0)
        tele = 1.5 * (u[-1] - u[0]) - 0.5 * (u[-2] - u[1])
        assert np.allclose(np.moveaxis(g, axis, 0).sum(axis=0), tele)
    assert res.phi_img[0] == pytest.approx(-res.grad_c.mean())


def test_centred_symmetric_blob_gives_zero() -> None:
    res = potential_field(_blob(slice(4, 9), slice(6, 12)), CFG1)
    assert np.allclose(res.phi_img, 0.0, atol=1e-12)


def test_right_blob_pushes_left_with_the_spec_numbers() -> None:
    m = _blob(slice(3, 9), slice(12, 18))
    num = potential_field(m, CFG1).phi_img
    ana = potential_field(m, CFG1.model_copy(update={"grad": "analytic"})).phi_img
    assert num == pytest.approx([-0.166, 0.014], abs=1.5e-3)
    assert ana == pytest.approx([-0.166, 0.015], abs=1.5e-3)
    assert num[0] < 0  # leftward
    khatib = potential_field(m, CFG1.model_copy(update={"form": "khatib"})).phi_img
    assert khatib[0] < 0  # same direction, other magnitude


def test_potential_values_and_clamp() -> None:
    m = np.zeros((13, 18), bool)
    m[6, 9] = True
    U = potential(m, CFG1)
    assert U[6, 9] == pytest.approx(0.5 * (1.0 - 0.1))  # p clamped to p_min = 1
    assert U[6, 12] == pytest.approx(0.5 * (1 / 3 - 0.1))
    assert U[0, 0] == 0.0  # beyond p0 = 10
    assert potential(np.zeros((13, 18), bool), CFG1).sum() == 0.0


def test_clip_and_history_and_transform_oracle_8() -> None:
    assert np.linalg.norm(clip_phi(np.array([300.0, 400.0]), 30.0)) == pytest.approx(30.0)
    assert clip_phi(np.array([300.0, -5.0]), 30.0, "element").tolist() == [30.0, -5.0]
    assert clip_phi(np.zeros(2), 30.0).tolist() == [0.0, 0.0]
    # Image right (+u) maps to −y: an obstacle on the right (u < 0) moves the EE to +y (left).
    phi = to_end_effector(np.array([-2.0, 1.0]), PotentialFieldConfig().t_cam_ee)
    assert phi.tolist() == [0.0, 2.0, -1.0]


def test_right_obstacle_moves_the_end_effector_left() -> None:
    dec = AvoidanceDecoder()
    step = dec.update(_blob(slice(3, 9), slice(12, 18)))
    assert step.phi_ee[1] > 0
    assert step.phi_ee[0] == 0.0
    left = AvoidanceDecoder().update(_blob(slice(3, 9), slice(0, 6)))
    assert left.phi_ee[1] < 0
    bottom = AvoidanceDecoder().update(_blob(slice(9, 13), slice(6, 12)))
    assert bottom.phi_img_raw[1] < 0
    assert bottom.phi_ee[2] > 0


def test_history_is_a_boxcar_including_zero_frames() -> None:
    cfg = PotentialFieldConfig(n_phi=3, phi_max=1e9)
    m = _blob(slice(3, 9), slice(12, 18))
    empty = np.zeros((13, 18), bool)
    s1, h = pf_step(m, (), cfg)
    assert np.allclose(s1.phi_img_avg, s1.phi_img_clipped)
    s2, h = pf_step(empty, h, cfg)
    assert np.allclose(s2.phi_img_avg, s1.phi_img_clipped / 2)
    s3, h = pf_step(empty, h, cfg)
    s4, h = pf_step(empty, h, cfg)
    assert np.allclose(s3.phi_img_avg, s1.phi_img_clipped / 3)
    assert np.allclose(s4.phi_img_avg, 0.0)
    assert len(h) == 3


def test_weight_by_activation_and_coupling() -> None:
    m = _blob(slice(3, 9), slice(12, 18))
    w = np.full((13, 18), 0.5, np.float32)
    full = potential_field(m, CFG1).phi_img
    half = potential_field(m, CFG1, w).phi_img
    assert np.allclose(half, full / 2)
    dec = AvoidanceDecoder()
    dec.update(m)
    cd, cdd = dec.coupling(np.zeros(3), np.zeros(3))
    assert cd.tolist() == [0.0, 0.0, 0.0]
    assert np.array_equal(cdd, dec.phi_ee)
    dec.reset()
    assert dec.coupling(np.zeros(3), np.zeros(3))[1].tolist() == [0.0, 0.0, 0.0]
