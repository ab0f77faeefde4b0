import numpy as np
import pytest

from nrtool.plan import CouplingTerm, Dmp, DmpConfig


def _line_residual(path: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    d = (b - a) / np.linalg.norm(b - a)
    rel = path - a
    perp = rel - np.outer(rel @ d, d)
    return float(np.abs(perp).max())


def test_defaults_are_pydmps():
    cfg = DmpConfig()
    assert (cfg.dt, cfg.ay, cfg.by_value, cfg.ax, cfg.tau, cfg.n_bfs) == (
        0.01,
        25.0,
        6.25,
        1.0,
        1.0,
        50,
    )
    dmp = Dmp([0, 0, 0], [1, 1, 1])
    np.testing.assert_allclose(dmp.c, np.exp(-np.linspace(0, 1, 50)))
    np.testing.assert_allclose(dmp.h, 50**1.5 / dmp.c)


def test_oracle9_straight_line_for_zero_weights_and_phi():
    y0 = np.array([0.3, -0.1, 0.4])
    g = np.array([0.95, 0.2, 0.25])
    dmp = Dmp(y0, g)
    path = np.array([dmp.step() for _ in range(400)])
    assert _line_residual(path, y0, g) < 1e-12
    # converges to the goal, monotonically along the line, without overshoot
    s = (path - y0) @ (g - y0) / np.dot(g - y0, g - y0)
    assert np.all(np.diff(s) >= -1e-15)
    assert s.max() <= 1.0 + 1e-12
    np.testing.assert_allclose(path[-1], g, atol=1e-3)


def test_goal_offset_when_start_equals_goal():
    dmp = Dmp([0.5, 0.0, 0.4], [0.5, 0.0, 0.4])
    np.testing.assert_allclose(dmp.goal - dmp.y0, [1e-4, 1e-4, 1e-4])
    dmp2 = Dmp([0.0, 0.0, 0.0], [0.65, 0.0, 0.0])
    np.testing.assert_allclose(dmp2.goal, [0.65, 1e-4, 1e-4])


def test_oracle9_constant_lateral_phi_gives_steady_offset():
    y0 = np.zeros(3)
    g = np.array([0.65, 0.0, 0.0])
    dmp = Dmp(y0, g)
    phi = np.array([0.0, 30.0, -10.0])
    for _ in range(3000):
        y = dmp.step(external_force=phi)
    expected = phi / (25.0 * 6.25)
    np.testing.assert_allclose(y[1] - dmp.goal[1], expected[1], rtol=1e-6)
    np.testing.assert_allclose(y[2] - dmp.goal[2], expected[2], rtol=1e-6)
    np.testing.assert_allclose(y[0], g[0], atol=1e-9)


def test_step_matches_hand_computed_first_step():
    dmp = Dmp([0.0, 0.0, 0.0], [1.0, 2.0, 3.0])
    y = dmp.step(external_force=[1.0, 0.0, 0.0])
    # ÿ = 25·6.25·(g − 0) + φ ; ẏ = ÿ·dt ; y = ẏ·dt
    ddy = 156.25 * np.array([1.0, 2.0, 3.0]) + [1.0, 0.0, 0.0]
    np.testing.assert_allclose(dmp.ddy, ddy)
    np.testing.assert_allclose(y, ddy * 0.01 * 0.01)
    assert dmp.x == pytest.approx(1.0 - 0.01)


class _ConstCoupling:
    def __init__(self, cdd: np.ndarray) -> None:
        self.cdd = cdd

    def coupling(self, y, yd):
        return np.zeros(3), self.cdd


def test_coupling_term_protocol_equals_external_force():
    term = _ConstCoupling(np.array([0.0, 12.0, 0.0]))
    assert isinstance(term, CouplingTerm)
    a = Dmp([0, 0, 0], [0.65, 0, 0])
    b = Dmp([0, 0, 0], [0.65, 0, 0])
    for _ in range(50):
        ya = a.step(coupling=term)
        yb = b.step(external_force=[0.0, 12.0, 0.0])
    np.testing.assert_array_equal(ya, yb)


def test_reference_rollout_stops_near_goal_and_task4_is_short():
    dmp = Dmp([0.0, 0.0, 0.0], [0.65, 0.0, 0.0])
    ref = dmp.rollout_reference()
    np.testing.assert_array_equal(ref[0], [0.0, 0.0, 0.0])
    assert np.linalg.norm(ref[-1] - dmp.goal) < 1e-3
    assert 10 < len(ref) < 1001
    # the rollout does not disturb the DMP itself
    assert dmp.n_steps == 0


def test_imitate_path_reproduces_a_demo():
    t = np.linspace(0, 1, 200)
    demo = np.stack([0.5 * t, 0.1 * np.sin(np.pi * t), 0.0 * t + 0.2])
    dmp = Dmp.from_demo(demo, DmpConfig(n_bfs=100))
    assert np.abs(dmp.w).sum() > 0
    path = np.array([dmp.step() for _ in range(100)])
    ref = np.stack([np.interp(np.linspace(0.01, 1, 100), t, row) for row in demo]).T
    # shape is followed to a few mm (the DMP lags the demo slightly)
    assert np.abs(path[:, 1] - ref[:, 1]).max() < 0.02
    assert path[:, 1].max() > 0.07


def test_bad_arguments():
    with pytest.raises(ValueError, match="goal"):
        Dmp([0, 0, 0], [0, 0])
    dmp = Dmp([0, 0, 0], [1, 1, 1])
    with pytest.raises(ValueError, match="external_force"):
        dmp.step(external_force=[1.0, 2.0])
