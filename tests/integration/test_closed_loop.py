"""Qualitative fidelity facts of the closed loop (the paper's Task 1–4 claims, in miniature).

The full protocol (``make reproduce``: ``recipes/paper/*.toml`` through ``nrtool run`` and
``nrtool report paper``) is far too long for the test suite; these tests check the facts it
rests on with a few trials each.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from nrtool.experiments.params import resolve_params
from nrtool.experiments.replay import replay_recording
from nrtool.experiments.scenarios import get_scenario
from nrtool.experiments.trial import FEEDBACKS, build_trial, run_setup
from nrtool.metrics import trial_metrics
from nrtool.sim.loop import TrialSpec, run_trial
from nrtool.sim.scenes import ObstacleMotionSpec, ObstacleSpec, SceneSpec

pytestmark = pytest.mark.sim

DATASET = Path(__file__).resolve().parents[2] / "datasets" / "synthetic" / "trial_s1_snn"


def _trial(sid, feedback, seed=0, params="tuned_task1_v3", overrides=()):
    setup = build_trial(get_scenario(sid), feedback, params, seed, overrides=overrides)
    r = run_setup(setup)
    return r.trajectory, trial_metrics(r.trajectory, delta_g=setup.loop.motion.delta_g)


@pytest.mark.parametrize("sid", ["12", "17", "22", "27"])  # one testing scenario per task
@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_the_baseline_collides_on_every_task(sid):
    _, m = _trial(sid, "none")
    assert m["N_collisions"] >= 1
    assert m["S"] == 0


@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_snn_feedback_pushes_away_from_the_obstacle_and_collides_less():
    # scenario 12 under tuned_task1_v3: 20/20 seeds succeed in the fidelity run (NOTE.md)
    base, mb = _trial("12", "none")
    tr, m = _trial("12", "snn", seed=0)
    assert m["reason"] == "goal"
    assert m["S"] == 1
    assert m["N_collisions"] < mb["N_collisions"]
    assert m["l_Y"] > mb["l_Y"] + 0.03
    # deviation from the straight path in the image plane (y, z)
    dev = np.abs(tr.y[:, 1:] - tr.y[0, 1:]).max()
    dev_base = np.abs(base.y[:, 1:] - base.y[0, 1:]).max()
    assert dev > dev_base + 0.05
    # while φ is applied it points, on balance, from the obstacle to the EE
    active = np.linalg.norm(tr.phi, axis=1) > 0
    assert active.mean() > 0.2
    away = (tr.phi[:, 1:] * (tr.y - tr.obstacle)[:, 1:]).sum(axis=1)
    assert away[active].mean() > 0
    assert (away[active] > 0).mean() > 0.55
    assert np.all(tr.phi[:, 0] == 0)  # T_cam→ee has no depth row


def test_the_bundled_trial_replays_to_its_metrics(tmp_path):
    doc = json.loads((DATASET / "metrics.json").read_text())
    rep = replay_recording(DATASET / "trajectory.h5", tmp_path / "rep", plot=False)
    # The bundled metrics were computed on another machine: floats agree to rounding, not bit
    # for bit (a different CPU or libm moves the last digit); integers and strings exactly.
    # the bundled file predates the perception means (the replay adds them from /perception)
    # and the closest approach to the obstacle (from the trajectory's obstacle column)
    assert set(rep.metrics) - set(doc["metrics"]) == {
        "input_pixels_mean",
        "obstacle_points_mean",
        "d_obs_min",
    }
    assert rep.metrics["input_pixels_mean"] > 0
    assert 0.0 < rep.metrics["d_obs_min"] < 1.0
    for key, want in doc["metrics"].items():
        got = rep.metrics[key]
        if isinstance(want, float):
            assert got == pytest.approx(want, rel=1e-9, abs=1e-12), key
        else:
            assert got == want, key


@pytest.mark.slow
def test_replay_trial_without_params_succeeds_on_scenario_12(tmp_path, cli):
    # what a new user types first: no --params gives the validated set (issue 10 §2)
    wins = 0
    for seed in range(5):
        code, out, err = cli(["replay-trial", "--scenario", "12", "--feedback", "snn",
                              "--seed", seed, "-o", tmp_path / str(seed), "--json",
                              "--no-record"])  # fmt: skip
        assert code == 0, err
        wins += json.loads(out)["S"]
    assert wins >= 4


@pytest.mark.slow
def test_snn_feedback_avoids_in_most_trials_where_the_baseline_never_does():
    # scenario 16 (Task 1, Store, rock): the baseline always collides, SNN feedback
    # succeeds in most trials (20/20 with tuned_task1_v3 in the fidelity run)
    _, mb = _trial("16", "none")
    assert mb["S"] == 0
    ms = [_trial("16", "snn", seed=s)[1] for s in range(3)]
    assert sum(m["S"] for m in ms) >= 2
    assert np.mean([m["N_collisions"] for m in ms]) < mb["N_collisions"]
    assert np.mean([m["l_Y"] for m in ms]) > 1.2 * mb["l_Y"]


@pytest.mark.parametrize(
    ("offset", "axis", "sign"),
    [
        ((0.10, 0.07), 1, -1),  # obstacle left (+y) of the camera → EE pushed right (−y)
        ((-0.10, 0.07), 1, +1),  # right → left
        ((0.0, 0.15), 2, -1),  # above the camera (optical centre at z = 0.4725) → down
        ((0.0, -0.10), 2, +1),  # below → up
    ],
    ids=["left", "right", "up", "down"],
)
@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_phi_points_away_from_an_approaching_obstacle_end_to_end(offset, axis, sign):
    # The whole chain in the sim mount: render → M1 → SNN → FST → PF → T_cam→ee → DMP → arm.
    # A white box approaches the (otherwise holding) EE along −x, offset from the camera axis;
    # the decoded φ and the EE's displacement must point away from it (algorithms.md §8.3 #3).
    res = resolve_params("tuned_task1", ("motion.timeout_s=2.0",))
    start = (0.0, 0.0, 0.40)
    dy, dz = offset
    ob = ObstacleSpec(
        shape="box", color="white", size=0.12, position=(0.6, dy, 0.40 + dz),
        motion=ObstacleMotionSpec(end=(0.15, dy, 0.40 + dz), speed=0.36),
    )  # fmt: skip
    spec = TrialSpec(
        name="sign", task=4, scene=SceneSpec(background="empty", obstacles=(ob,)),
        start=start, goal=start, variant="start", wait_for_obstacle=True,
    )  # fmt: skip
    fb = FEEDBACKS.get("snn")(0, {"config": res.feedback})
    tr = run_trial(spec, res.loop, fb, seed=0).trajectory
    phi = tr.phi_decoded.mean(axis=0)
    other = 3 - axis  # the other image-plane axis (1 ↔ 2)
    assert sign * phi[axis] > 1.0
    assert abs(phi[axis]) > abs(phi[other])
    assert sign * (tr.y[-1, axis] - tr.y[0, axis]) > 0.005
    assert np.all(tr.phi_decoded[:, 0] == 0)


def background_check(sid, params, t_max_s):
    """Mean SNN input pixels per presentation with the obstacle and with it moved away.

    The decoder gain is ≈ 0 (C_δ = 1e-4), so both runs follow the unperturbed path; the recipe
    ``recipes/background_check.toml`` runs the same check through ``nrtool run``.
    """
    out = {}
    for label, away in (("obstacle", False), ("background", True)):
        setup = build_trial(
            get_scenario(sid), "snn", params, 0, obstacles_away=away,
            overrides=("decode.pf.c_delta=0.0001", f"motion.timeout_s={t_max_s}"),
        )  # fmt: skip
        info = [i for i in run_setup(setup).feedback_info if "n_input_pixels" in i]
        out[f"{label}_input_pixels"] = float(np.mean([i["n_input_pixels"] for i in info]))
    return out


@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_tuned_task1_v3_removes_the_store_background_but_not_the_obstacle():
    # The mechanism behind tuned_task1_v3 (NOTE.md round 4): s_BE = 2 at 320×240 erodes the far
    # shelves' sub-2-px ego-motion edges, so without the obstacle the SNN gets no input, while
    # the red box still gives some; at 160×120 without erosion the shelves give as much as the box.
    v3 = background_check("1", "tuned_task1_v3", t_max_s=1.5)
    assert v3["background_input_pixels"] == 0
    assert v3["obstacle_input_pixels"] > 10
    v2 = background_check("1", "tuned_task1_v2", t_max_s=1.5)
    assert v2["background_input_pixels"] > 50


@pytest.mark.slow
def test_task3_layout_leaves_room_to_descend_behind_the_occluder():
    # Tuning scenario 3 (Task 3, Empty, box): with the occluder 0.38 m ahead the EE rises over
    # it and descends to the goal without the trailing bracelet clipping its back edge
    # (8/8 seeds with tuned_task1_v3; 0/8 with the occluder at 0.42 m, NOTE.md round 4).
    _, mb = _trial("3", "none")
    assert mb["N_collisions"] >= 1
    _, m = _trial("3", "snn", seed=0)
    assert m["S"] == 1
    assert m["l_Y"] > 1.2 * mb["l_Y"]


@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_the_task2_obstacle_is_seen_before_it_reaches_the_path():
    # Round 4 of NOTE.md: with the straight (0°) crossing the obstacle entered the camera's view
    # only inside the 0.1 m near plane, so the SNN got no input at all; on the 45° diagonal it
    # is in view while it approaches. Grid scenario (not a testing one), v2 = no erosion.
    row = background_check("t2-empty-buckyball-white-medium", "tuned_task1_v2", t_max_s=3.0)
    assert row["background_input_pixels"] == 0
    assert row["obstacle_input_pixels"] > 20
