import numpy as np
import pytest

from nrtool.plan import SafetyConfig, SafetyState, closest_point_on_polyline, safety_step


def test_closest_point_projection():
    poly = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 1.0, 0]])
    q, d = closest_point_on_polyline([0.5, 0.3, 0.0], poly)
    np.testing.assert_allclose(q, [0.5, 0, 0])
    assert d == pytest.approx(0.3)
    q, d = closest_point_on_polyline([1.4, 0.5, 0.0], poly)
    np.testing.assert_allclose(q, [1.0, 0.5, 0])
    q, d = closest_point_on_polyline([-1.0, 0.0, 0.0], poly)
    np.testing.assert_allclose(q, [0, 0, 0])
    q, d = closest_point_on_polyline([2.0, 0, 0], poly[:1])
    assert d == pytest.approx(2.0)


def _run(cfg, ys, phis, variant="path"):
    ref = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    st = SafetyState.initial()
    out = []
    for y, phi in zip(ys, phis, strict=True):
        dec, st = safety_step(np.asarray(y, float), np.asarray(phi, float), st, cfg, variant, ref)
        out.append(dec)
    return out


def test_c1_uses_greater_than_and_c2_needs_moving_away():
    cfg = SafetyConfig(delta_path=0.2)
    ys = [[0.5, 0.1, 0], [0.5, 0.2, 0], [0.5, 0.25, 0], [0.5, 0.3, 0], [0.5, 0.28, 0]]
    phis = [[0, 1.0, 0]] * 5
    dec = _run(cfg, ys, phis)
    # d = 0.1, 0.2 (not > 0.2), 0.25 (> and away), 0.3 (> and away), 0.28 (coming back)
    assert [d.active for d in dec] == [False, False, True, True, False]
    assert dec[2].v_scale == 0.5
    assert dec[4].v_scale == 1.0


def test_phi_compounds_geometrically_and_resets_when_conditions_lapse():
    cfg = SafetyConfig(delta_path=0.2, gamma_a_path=0.5)
    ys = [[0.5, 0.1, 0], [0.5, 0.25, 0], [0.5, 0.3, 0], [0.5, 0.35, 0], [0.5, 0.3, 0]]
    phis = [[0, 8.0, 0], [0, 8.0, 0], [0, 7.0, 0], [0, 6.0, 0], [0, 5.0, 0]]
    dec = _run(cfg, ys, phis)
    got = [float(d.phi[1]) for d in dec]
    assert got == [8.0, 4.0, 2.0, 1.0, 5.0]
    dec2 = _run(cfg.model_copy(update={"phi_mode": "scale_decoded"}), ys, phis)
    assert [float(d.phi[1]) for d in dec2] == [8.0, 4.0, 3.5, 3.0, 5.0]


def test_variant_start_uses_initial_position():
    cfg = SafetyConfig(delta_start=0.15)
    ref = np.array([[0.0, 0.0, 0.0], [10.0, 0, 0]])
    st = SafetyState.initial()
    dec, st = safety_step(np.array([0.0, 0.1, 0]), np.zeros(3), st, cfg, "start", ref)
    dec, st = safety_step(np.array([0.0, 0.16, 0]), np.zeros(3), st, cfg, "start", ref)
    assert dec.active
    assert dec.distance == pytest.approx(0.16)


def test_disabled():
    cfg = SafetyConfig(enabled=False)
    dec = _run(cfg, [[0.5, 0.3, 0], [0.5, 0.5, 0]], [[0, 1, 0]] * 2)
    assert not any(d.active for d in dec)
