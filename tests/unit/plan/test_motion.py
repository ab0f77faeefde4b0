import numpy as np
import pytest

from nrtool.core.config import build_config
from nrtool.errors import ConfigError
from nrtool.metrics import distance_to_goal, path_length
from nrtool.plan import LagPlant, MotionConfig, MotionLoop, PlantConfig, simulate_offline

Y0 = np.array([0.3, 0.0, 0.4])
G = Y0 + np.array([0.65, 0.0, 0.0])


def test_baseline_reach_calibration_section_9_3():
    """Spec §9.3: T ≈ 6.3–7.0 s, mean speed ≈ 0.09–0.10 m/s, d_G ≈ 0.028–0.030 m."""
    tr = simulate_offline(Y0, G, MotionConfig(), PlantConfig())
    assert tr.reason == "goal"
    T = tr.duration_s
    l_y = path_length(tr.y)
    d_g = distance_to_goal(tr.y, G)
    assert 6.3 <= T <= 7.0
    assert 0.09 <= l_y / T <= 0.10
    assert 0.027 <= d_g < 0.030
    assert 0.60 < l_y < 0.65
    # the path stays on the straight line
    assert np.abs(tr.y[:, 1:] - Y0[1:]).max() < 2e-4


@pytest.mark.parametrize(("f_ctrl", "tau_a"), [(10.0, 0.1), (50.0, 0.05), (20.0, 0.2)])
def test_calibration_holds_over_rates_and_lags(f_ctrl, tau_a):
    tr = simulate_offline(Y0, G, MotionConfig(f_ctrl=f_ctrl), PlantConfig(tau_a=tau_a))
    assert tr.reason == "goal"
    assert 5.8 <= tr.duration_s <= 7.2
    assert 0.026 <= distance_to_goal(tr.y, G) < 0.030


def test_lag_plant_first_order_response():
    p = LagPlant([0, 0, 0], PlantConfig(tau_a=0.1, substeps=1000))
    p.step([1.0, 0, 0], 0.1)
    assert p.v[0] == pytest.approx(1 - np.exp(-1), rel=2e-3)
    ideal = LagPlant([0, 0, 0], PlantConfig(ideal=True))
    np.testing.assert_allclose(ideal.step([0.2, 0, 0], 0.5), [0.1, 0, 0])


def test_one_dmp_step_per_tick_and_tolerances():
    cfg = MotionConfig()
    loop = MotionLoop(cfg, Y0, G)
    out = loop.tick(0.0, Y0)
    assert out.stepped
    n0 = loop.dmp.n_steps
    # far from the target: no DMP step
    out = loop.tick(0.05, Y0 - [0.05, 0, 0])
    assert not out.stepped
    assert loop.dmp.n_steps == n0
    # 0.015 m away: outside δ_y but inside δ_obs, so only an active φ advances the DMP
    tgt = loop.y_target
    out = loop.tick(0.1, tgt - [0.015, 0, 0])
    assert not out.stepped
    out = loop.tick(0.15, tgt - [0.015, 0, 0], [0.0, 1.0, 0.0])
    assert out.stepped


def test_workspace_clip_commanded_target_only():
    cfg = MotionConfig(workspace_lo=(-np.inf, -np.inf, 0.38))
    goal = Y0 + np.array([0.5, 0, -0.2])
    loop = MotionLoop(cfg, Y0, goal)
    y = Y0.copy()
    for k in range(400):
        out = loop.tick(k * 0.05, y)
        y = out.y_target.copy()  # perfect tracking
    assert out.y_target[2] == pytest.approx(0.38)
    assert loop.dmp.y[2] < 0.38  # internal state untouched (A21)
    loop_wb = MotionLoop(cfg.model_copy(update={"clip_writeback": True}), Y0, goal)
    y = Y0.copy()
    for k in range(400):
        out = loop_wb.tick(k * 0.05, y)
        y = out.y_target.copy()
    assert loop_wb.dmp.y[2] >= 0.38 - 1e-12


def test_timeout_and_task4_rule():
    tr = simulate_offline(Y0, G, MotionConfig(timeout_s=2.0))
    assert tr.reason == "timeout"
    assert tr.duration_s == pytest.approx(2.0)
    # Task 4: goal = start; without the A26 rule the trial ends at once
    tr0 = simulate_offline(Y0, Y0, MotionConfig(), variant="start")
    assert tr0.duration_s == 0.0
    assert tr0.reason == "goal"
    tr4 = simulate_offline(Y0, Y0, MotionConfig(), variant="start", obstacle_done_s=3.0)
    assert tr4.reason == "goal"
    assert tr4.duration_s == pytest.approx(3.0)


def test_lateral_phi_pushes_ee_sideways_then_returns():
    def phi_fn(t, y):
        return [0.0, 30.0, 0.0] if 1.0 <= t < 3.0 else [0.0, 0.0, 0.0]

    tr = simulate_offline(Y0, G, MotionConfig(), phi_fn=phi_fn)
    assert tr.y[:, 1].max() > 0.05
    assert tr.reason == "goal"
    assert path_length(tr.y) > path_length(simulate_offline(Y0, G).y) + 0.04


def test_config_rejects_unknown_keys_and_bad_workspace():
    with pytest.raises(ConfigError, match="unknown key"):
        build_config(MotionConfig, {"f_ctrl": 20, "deltay": 0.01})
    with pytest.raises(ConfigError, match="workspace_hi"):
        build_config(MotionConfig, {"workspace_lo": [0, 0, 1], "workspace_hi": [1, 1, 0.5]})


def test_offline_is_deterministic():
    a = simulate_offline(Y0, G, phi_fn=lambda t, y: [0, np.sin(t), 0])
    b = simulate_offline(Y0, G, phi_fn=lambda t, y: [0, np.sin(t), 0])
    assert a.digest() == b.digest()
