import numpy as np
import pytest

from nrtool.plan import (
    MotionConfig,
    Pid,
    PidConfig,
    PlantConfig,
    error_roots,
    saturate,
    simulate_offline,
)


def _ideal_loop(derivative: str, dt: float, n: int = 400) -> np.ndarray:
    pid = Pid(PidConfig(derivative=derivative), dt=dt)  # type: ignore[arg-type]
    y, target, v = 0.0, 0.1, 0.0
    errs = []
    for _ in range(n):
        e = target - y
        errs.append(e)
        v = float(pid([e, 0.0, 0.0], measured_velocity=[v, 0.0, 0.0])[0])
        y += v * dt
        if abs(y) > 1e6:
            break
    return np.asarray(errs)


@pytest.mark.parametrize("f_ctrl", [13.0, 20.0, 50.0])
def test_per_cycle_is_stable_above_12_5hz(f_ctrl):
    dt = 1.0 / f_ctrl
    roots = error_roots(5.0, 10.0, dt, "per_cycle")
    assert np.abs(roots).max() < 1.0
    assert np.prod(roots).real == pytest.approx(-dt * 10.0)
    errs = _ideal_loop("per_cycle", dt)
    assert abs(errs[-1]) < 1e-6


@pytest.mark.parametrize("f_ctrl", [8.0, 12.0])
def test_per_cycle_unstable_at_low_rates_on_an_ideal_plant(f_ctrl):
    # Jury: stable iff Δt·K_d < 1 and Δt < 2/(K_p + 2K_d) = 0.08 s (12.5 Hz)
    assert np.abs(error_roots(5.0, 10.0, 1 / f_ctrl, "per_cycle")).max() > 1.0


@pytest.mark.parametrize("f_ctrl", [10.0, 20.0, 50.0, 200.0])
def test_textbook_rate_is_unstable_at_every_rate(f_ctrl):
    dt = 1.0 / f_ctrl
    roots = error_roots(5.0, 10.0, dt, "rate")
    assert np.prod(roots).real == pytest.approx(-10.0)
    assert np.abs(roots).max() > 1.0
    errs = _ideal_loop("rate", dt, n=60)
    assert np.abs(errs).max() > 1e3 * abs(errs[0])


def test_a23_roots_at_20hz():
    r = np.sort(error_roots(5.0, 10.0, 0.05, "rate").real)
    np.testing.assert_allclose(r, [-10.23, 0.978], atol=0.01)


def test_measurement_rate_needs_velocity_and_has_no_kick():
    pid = Pid(PidConfig(derivative="measurement_rate"), dt=0.05)
    with pytest.raises(ValueError, match="measured velocity"):
        pid([0.1, 0, 0])
    v = pid([0.1, 0, 0], measured_velocity=[0.0, 0, 0])
    np.testing.assert_allclose(v, [0.5, 0, 0])
    v = pid([0.1, 0, 0], measured_velocity=[0.2, 0, 0])
    np.testing.assert_allclose(v, [0.5 - 2.0, 0, 0])


def test_integral_and_per_cycle_terms():
    pid = Pid(PidConfig(kp=2.0, ki=5.0, kd=5.0), dt=0.1)
    v1 = pid([0.1, 0.0, 0.0])
    # I = 0.01; D = 0.1 − 0
    np.testing.assert_allclose(v1[0], 2 * 0.1 + 5 * 0.01 + 5 * 0.1)
    v2 = pid([0.05, 0.0, 0.0])
    np.testing.assert_allclose(v2[0], 2 * 0.05 + 5 * 0.015 + 5 * (0.05 - 0.1))


def test_saturate():
    np.testing.assert_allclose(np.linalg.norm(saturate(np.array([3.0, 4.0, 0.0]), 0.5)), 0.5)
    v = np.array([0.1, 0.0, 0.0])
    assert saturate(v, 0.5) is v


def test_textbook_derivative_breaks_the_baseline_reach():
    y0 = np.array([0.3, 0.0, 0.4])
    tr = simulate_offline(
        y0,
        y0 + np.array([0.65, 0, 0]),
        MotionConfig(pid=PidConfig(derivative="rate")),
        PlantConfig(),
    )
    # unstable: it either times out or is far slower than the paper's ~6 s
    assert tr.reason == "timeout" or tr.duration_s > 25.0
