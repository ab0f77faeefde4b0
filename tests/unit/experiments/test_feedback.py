import tomllib
from pathlib import Path

import numpy as np
import pytest

from nrtool.core.frames import FrameStream
from nrtool.errors import ConfigError, UnknownPluginError
from nrtool.experiments.feedback import FeedbackConfig, make_feedback, split_overrides
from nrtool.experiments.params import PARAMETER_SETS, load_params, resolve_params
from nrtool.experiments.trial import FEEDBACKS

REPO = Path(__file__).resolve().parents[3]


def _frames(n, blob_cols=None, shift=0, hw=(120, 160), t0=0):
    """Grey frames; a black square on the given columns that grows by ``shift`` px per frame."""
    h, w = hw
    out = np.full((n, h, w, 3), 128, np.uint8)
    if blob_cols is not None:
        c0, c1 = blob_cols
        for k in range(n):
            out[k, 30 - k * shift : 90 + k * shift, c0 - k * shift : c1] = 0
    t = t0 + np.arange(n, dtype=np.int64) * 33_333
    return FrameStream(out, t, "bgr")


def test_factories_are_registered():
    for name in ("snn", "raw-events", "random-events"):
        fb = FEEDBACKS.get(name)(0, {})
        assert fb.frame_policy == "pair"
    assert make_feedback("snn", 0, {"method": "M5"}).frame_policy == "all"
    assert make_feedback("snn", 0, {"method": "dvs"}).frame_policy == "all"


def test_first_frame_has_no_event_image_and_phi_stays_zero():
    fb = make_feedback("snn", 0, {})
    res = fb(_frames(1, (100, 150)))
    np.testing.assert_array_equal(res.phi, 0.0)
    assert res.info["presented"] == 0.0


def _appearing(cols, t0=0):
    """A bright block appears on the given columns between two grey frames (ON events)."""
    f = _frames(2, t0=t0)
    frames = f.frames.copy()
    frames[1, 30:90, cols[0] : cols[1]] = 255
    return FrameStream(frames, f.t, "bgr")


@pytest.mark.parametrize("mode", ["snn", "raw-events"])
def test_obstacle_on_the_image_right_moves_the_ee_left(mode):
    # events on the image's right half: φ_y > 0 (the EE moves left, spec §13.8)
    fb = make_feedback(mode, 0, {})
    fb.reset()
    res = fb(_appearing((110, 160)))
    assert res.info["n_events"] == 60 * 50
    assert res.info["n_obstacle_points"] > 0
    assert res.phi[0] == 0.0
    assert res.phi[1] > 0.5
    assert set(res.timings_s) == {"emulate", "snn", "decode"}
    left = make_feedback(mode, 0, {})(_appearing((0, 50)))
    assert left.phi[1] < -0.5


def test_snn_feedback_is_deterministic_and_reset_replays():
    stream = [_frames(2, (100, 150), shift=2, t0=k * 150_000) for k in range(5)]
    a = make_feedback("snn", 3, {"snn": {"erosion": 0}})
    b = make_feedback("snn", 3, {"snn": {"erosion": 0}})
    pa = [a(f).phi for f in stream]
    pb = [b(f).phi for f in stream]
    np.testing.assert_array_equal(pa, pb)
    a.reset()
    np.testing.assert_array_equal([a(f).phi for f in stream], pa)
    c = make_feedback("snn", 4, {"snn": {"erosion": 0}})
    spikes_a = [a(f).info["n_spikes"] for f in stream]
    spikes_c = [c(f).info["n_spikes"] for f in stream]
    assert spikes_a != spikes_c  # Poisson trains follow the trial seed


def test_random_events_keep_the_event_count():
    fb = make_feedback("random-events", 0, {"snn": {"erosion": 0}})
    res = fb(_frames(2, (100, 150), shift=3))
    assert res.info["n_input_pixels"] > 0
    assert res.info["n_spikes"] == 0  # the ablation bypasses the network


def test_pair_policy_uses_only_the_newest_pair():
    # an earlier frame in the same call must not change the newest event image
    fb1 = make_feedback("raw-events", 0, {"snn": {"erosion": 0}, "record": True})
    fb2 = make_feedback("raw-events", 0, {"snn": {"erosion": 0}, "record": True})
    f = _frames(3, (100, 150), shift=3)
    fb1(f)
    fb2(FrameStream(f.frames[1:], f.t[1:], "bgr"))
    np.testing.assert_array_equal(fb1.presentations[-1].image, fb2.presentations[-1].image)
    assert fb1.presentations[-1].t_us == int(f.t[-1])


def test_config_errors_name_the_key():
    with pytest.raises(ConfigError, match="theta"):
        make_feedback("snn", 0, {"emulate": {"theta": -1}})
    with pytest.raises(ConfigError, match="bogus: unknown key"):
        make_feedback("snn", 0, {"emulate": {"bogus": 1}})
    with pytest.raises(ConfigError, match=r"snn\.erosionn: unknown key"):
        make_feedback("snn", 0, {"overrides": ["snn.erosionn=1"]})
    with pytest.raises(UnknownPluginError):
        make_feedback("snn", 0, {"method": "m9"})


def test_split_overrides_and_resolve_params():
    loop, fb = split_overrides(["motion.delta_y=0.02", "emulate.theta=30", "snn.erosion=1"])
    assert loop == ["motion.delta_y=0.02"]
    assert fb == ["emulate.theta=30", "snn.erosion=1"]
    r = resolve_params("tuned_task1", ["emulate.theta=30", "motion.delta_obs=0.03"], method="M3")
    assert r.feedback.method == "m3"
    assert r.feedback.emulate == {"theta": 30}
    assert r.loop.motion.delta_obs == 0.03
    assert isinstance(r.feedback, FeedbackConfig)
    with pytest.raises(ConfigError, match=r"--set motion\.nope: unknown key"):
        resolve_params(None, ["motion.nope=1"])
    with pytest.raises(ConfigError, match="--params 'nope'"):
        resolve_params("nope")


def test_tuned_recipe_matches_the_registered_set():
    for name in PARAMETER_SETS:
        if not PARAMETER_SETS[name]:  # default / spec-defaults: the spec's values, an empty set
            continue
        recipe = REPO / "recipes" / f"{name}.toml"
        with recipe.open("rb") as fh:
            raw = tomllib.load(fh)
        prov = raw.pop("provenance", None)  # how a tuned set was found, not a parameter
        assert prov is None or prov["tool"] == "nrtool tune"
        assert raw == PARAMETER_SETS[name]
        assert load_params(recipe) == PARAMETER_SETS[name]
        resolve_params(recipe)  # validates


def test_the_validated_set_is_the_default_and_names_keep_their_meaning():
    none = resolve_params(None)
    assert none.source == "paper-sim"
    assert load_params(None) == PARAMETER_SETS["paper-sim"] == PARAMETER_SETS["tuned_task1_v3"]
    assert (none.loop.camera.width, none.loop.camera.height) == (320, 240)
    assert none.feedback.emulate["theta"] == 20.0
    # the spec's untuned values stay available under both of their names
    for name in ("spec-defaults", "default"):
        spec = resolve_params(name)
        assert spec.source == name
        assert (spec.loop.camera.width, spec.loop.camera.height) == (160, 120)
        assert spec.loop.motion.pid.kp == 5.0 and spec.loop.motion.delta_y == 0.01
    real = resolve_params("paper-real")
    pid = real.loop.motion.pid
    assert (pid.kp, pid.kd, pid.ki) == (2.0, 5.0, 5.0)  # the paper's real-robot changes
    assert real.loop.motion.delta_y == 0.02
    assert real.feedback.emulate["theta"] == 45.0
    assert (real.loop.camera.width, real.loop.camera.height) == (320, 240)  # else as paper-sim
