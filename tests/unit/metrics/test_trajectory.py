import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nrtool.core.trajectory import Trajectory
from nrtool.metrics import (
    METRICS,
    accelerations,
    closest_approach,
    collision_onsets,
    distance_to_goal,
    execution_time,
    fraction_above_speed,
    heading_changes,
    heading_rates,
    overlap_duration,
    overlap_samples,
    path_length,
    success,
    trial_metrics,
    velocities,
)


def _traj(t, y, overlap=None, goal=None):
    n = len(t)
    ov = np.zeros((n, 0), bool) if overlap is None else np.asarray(overlap, bool).reshape(n, -1)
    return Trajectory(
        t=np.asarray(t, float),
        y=np.asarray(y, float),
        y_target=np.asarray(y, float),
        v_cmd=np.zeros((n, 3)),
        phi=np.zeros((n, 3)),
        phi_decoded=np.zeros((n, 3)),
        safety_active=np.zeros(n, bool),
        overlap=ov,
        q=np.zeros((n, 0)),
        obstacle=np.full((n, 3), np.nan),
        start=np.asarray(y[0], float),
        goal=np.asarray(y[-1] if goal is None else goal, float),
        pair_names=tuple(f"p{i}" for i in range(ov.shape[1])),
    )


def test_oracle10_path_length_of_straight_segment():
    t = np.linspace(0, 2, 41)
    y = np.outer(t / 2, [0.3, 0.4, 0.0])
    assert path_length(y) == pytest.approx(0.5)
    assert execution_time(t) == pytest.approx(2.0)
    np.testing.assert_allclose(velocities(t, y), np.tile([0.15, 0.2, 0.0], (40, 1)))
    np.testing.assert_allclose(accelerations(t, y), 0.0, atol=1e-12)


def test_oracle10_zeta_90_degrees_for_l_path():
    y = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.2, 0.1, 0], [0.2, 0.2, 0]], float)
    t = np.arange(5) * 0.05
    tk, zeta = heading_changes(t, y)
    np.testing.assert_allclose(zeta, [0.0, 90.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(tk, t[1:4])
    np.testing.assert_allclose(heading_rates(t, y), [1800.0, -1800.0])


def test_zeta_skips_short_steps():
    y = np.array([[0, 0, 0], [0.1, 0, 0], [0.1 + 5e-5, 0, 0], [0.1, 0.1, 0]], float)
    _, zeta = heading_changes(np.arange(4.0), y)
    assert zeta.size == 0


def test_oracle10_success_logic():
    assert success(0, 0.02, 0.03)
    assert not success(1, 0.02, 0.03)
    assert not success(0, 0.03, 0.03)
    assert not success(0, 0.5, 0.03)


def test_collision_rising_edges_summed_over_pairs():
    ov = np.array(
        [[0, 0], [1, 0], [1, 1], [0, 1], [1, 0], [0, 0], [1, 1]],
        dtype=bool,
    )
    # pair 0: onsets at 1, 4, 6 → 3 ; pair 1: onsets at 2, 6 → 2
    assert collision_onsets(ov) == 5
    assert collision_onsets(np.array([1, 1, 0], bool)) == 1
    assert collision_onsets(np.zeros((3, 0), bool)) == 0
    assert overlap_samples(ov) == 7
    t = np.arange(7) * 0.1
    # any-overlap at samples 1,2,3,4,6 → intervals after 1..4 count (sample 6 is last)
    assert overlap_duration(t, ov) == pytest.approx(0.4)


def test_fraction_above_speed():
    t = np.arange(5) * 1.0
    y = np.array([[0, 0, 0], [0.1, 0, 0], [0.5, 0, 0], [0.6, 0, 0], [0.9, 0, 0]], float)
    assert fraction_above_speed(t, y, 0.25) == pytest.approx(0.5)


def test_trial_metrics_and_registry():
    t = np.arange(11) * 0.1
    y = np.outer(t, [0.1, 0, 0])
    ov = np.zeros(11, bool)
    ov[3:5] = True
    tr = _traj(t, y, ov, goal=[0.11, 0, 0])
    m = trial_metrics(tr)
    assert m["N_collisions"] == 1
    assert m["S"] == 0
    assert m["d_G"] == pytest.approx(0.01)
    assert m["T"] == pytest.approx(1.0)
    assert m["speed_mean"] == pytest.approx(0.1)
    assert m["zeta_dot_frac_in_band"] == 1.0
    for name in ("T", "l_Y", "N_collisions", "d_G", "S", "speed_mean", "frac_above_speed"):
        assert name.lower() in METRICS
        assert isinstance(METRICS.get(name)(tr), float)
    assert METRICS.get("N_collisions")(tr) == 1.0
    assert distance_to_goal(y, [0.11, 0, 0]) == pytest.approx(0.01)
    assert m["d_obs_min"] is None  # no obstacle in the scene


def test_closest_approach_follows_a_moving_obstacle():
    t = np.arange(5) * 0.1
    y = np.zeros((5, 3))
    # the obstacle passes 0.2 m from the tool at sample 2, farther before and after
    ob = np.array([[0.4, 0.2, 0], [0.2, 0.2, 0], [0.0, 0.2, 0], [-0.2, 0.2, 0], [np.nan] * 3])
    assert closest_approach(y, ob) == pytest.approx(0.2)
    assert closest_approach(y, np.full((5, 3), np.nan)) is None
    tr = dataclasses.replace(_traj(t, y), obstacle=ob)
    assert trial_metrics(tr)["d_obs_min"] == pytest.approx(0.2)


positions = arrays(
    np.float64,
    st.tuples(st.integers(3, 40), st.just(3)),
    elements=st.floats(-1.0, 1.0, allow_nan=False),
)


@given(positions, st.floats(0.01, 10.0))
def test_path_length_properties(y, scale):
    t = np.arange(len(y)) * 0.05
    length = path_length(y)
    # at least the chord, scales linearly, invariant to translation, ζ in [0, 180]
    assert length >= np.linalg.norm(y[-1] - y[0]) - 1e-9
    assert path_length(y * scale) == pytest.approx(length * scale, rel=1e-9, abs=1e-12)
    assert path_length(y + 3.0) == pytest.approx(length, rel=1e-9, abs=1e-9)
    _, zeta = heading_changes(t, y)
    assert np.all((zeta >= 0) & (zeta <= 180))
    # reversing the path keeps l_Y and the ζ multiset
    assert path_length(y[::-1]) == pytest.approx(length, rel=1e-9, abs=1e-12)
    _, zr = heading_changes(t, y[::-1])
    np.testing.assert_allclose(np.sort(zr), np.sort(zeta), atol=1e-6)


@given(arrays(np.bool_, st.tuples(st.integers(1, 50), st.integers(1, 3))))
def test_collision_onsets_properties(ov):
    n_on = collision_onsets(ov)
    assert 0 <= n_on <= overlap_samples(ov)
    # onsets equal the number of runs of True per column
    runs = 0
    for col in ov.T:
        prev = False
        for v in col:
            runs += bool(v and not prev)
            prev = bool(v)
    assert n_on == runs
    assert (n_on == 0) == (not ov.any())
