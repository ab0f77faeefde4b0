"""The closed loop's parts: clock, frozen state, stepper, recorder (``nrtool.sim.stepper``)."""

import dataclasses

import numpy as np
import pytest

from nrtool.core.timing import Stopwatch
from nrtool.errors import ConfigError
from nrtool.experiments.scenarios import get_scenario
from nrtool.plan import FeedbackResult, MotionConfig
from nrtool.sim import AssetCache, LoopConfig, World, run_trial
from nrtool.sim.loop import build_plant, loop_clock
from nrtool.sim.recorder import TrialRecorder
from nrtool.sim.stepper import (
    STAGES,
    ClosedLoop,
    ControlSample,
    LoopClock,
    LoopState,
    Perception,
    StepOutput,
    StepParams,
    whole_steps,
)


@pytest.mark.parametrize(("cam", "snn"), [(8, 36), (8, 8), (8, 4), (36, 8), (7, 5)])
def test_used_by_snn_is_the_newest_frame_of_some_snn_start(cam, snn):
    clk = LoopClock(240.0, 12, 2, cam, snn, 0)
    n_steps = 40 * max(cam, snn)
    newest = {(k * snn) // cam for k in range(n_steps // snn)}  # tick taken by SNN start k
    for j in range(n_steps // cam - 1):
        assert clk.used_by_snn(j) == (j in newest), j


def test_loop_clock_counts_physics_steps():
    assert loop_clock(LoopConfig()) == LoopClock(240.0, 12, 2, 8, 36, 36)
    assert loop_clock(LoopConfig(latency_s=0.0)).latency == 0
    assert LoopClock(240.0, 12, 2, 8, 36, 36).max_steps(8.0) == 9 * 240
    with pytest.raises(ConfigError, match=r"^snn_period_s \(0.1 s\) must be a whole number"):
        whole_steps(0.1, 25.0, "snn_period_s")
    with pytest.raises(ConfigError, match="whole number of physics steps"):
        whole_steps(0.001, 240.0, "latency_s")  # less than one step


def _sample(t, flags):
    z = np.zeros(3)
    return ControlSample(t, z + t, z, z, z, z, np.zeros(7), z, False, np.asarray(flags, bool))


def test_recorder_counts_calls_onsets_and_perception_rows():
    rec = TrialRecorder(("bracelet|a", "camera|a"), dt_ctrl=0.05)
    res = FeedbackResult(np.array([0.0, 1.0, 0.0]), {"emulate": 0.25, "snn": 0.5}, {"n": 3.0})
    frame = np.zeros((2, 3, 3), np.uint8)
    flags = [(0, 0), (1, 0), (1, 1), (0, 0), (0, 1)]
    for k, f in enumerate(flags):
        rec.record(StepOutput(rendered=1, kept=((k * 100, frame),)))
        rec.record(StepOutput(perceptions=(Perception(0.1 * k, res),)))
        rec.record(StepOutput(sample=_sample(0.05 * k, f), physics=k < len(flags) - 1))
    assert rec.calls == {
        "render": 5, "emulate": 5, "snn": 5, "decode": 0, "control": 5, "physics": 14,
        "collision": 5,
    }  # fmt: skip
    assert rec.overlaps.onsets == 3  # rising edges per pair: bracelet at 1; camera at 2 and 4
    assert rec.overlaps.duration_s == pytest.approx(3 * 0.05)  # 3 samples with an overlap
    assert rec.info[2] == {"t_s": pytest.approx(0.2), "n": 3.0, "emulate_s": 0.25, "snn_s": 0.5}
    tr = rec.trajectory(start=np.zeros(3), goal=np.ones(3), reason="goal", meta={"seed": 1})
    assert tr.overlap.shape == (5, 2) and tr.overlap.dtype == bool
    np.testing.assert_array_equal(tr.y[:, 0], 0.05 * np.arange(5))
    assert tr.reason == "goal" and tr.meta["seed"] == 1
    fs = rec.frame_stream()
    assert fs.frames.shape == (5, 2, 3, 3)
    np.testing.assert_array_equal(fs.t, [0, 100, 200, 300, 400])


def test_loop_state_is_frozen():
    s = LoopState.initial()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.done = True  # type: ignore[misc]
    np.testing.assert_array_equal(s.phi, np.zeros(3))
    assert (s.pending, s.buffer, s.reason) == ((), (), "timeout")


class _ConstFeedback:
    frame_policy = "pair"

    def reset(self):
        pass

    def __call__(self, frames):
        return FeedbackResult(np.array([0.0, 5.0, 0.0]), {"snn": 1e-3}, {"n": float(len(frames))})


@pytest.mark.sim
@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_stepping_by_hand_reproduces_run_trial(asset_dir):
    spec = get_scenario("4").trial_spec()
    cfg = LoopConfig(motion=MotionConfig(timeout_s=1.0))
    ref = run_trial(spec, cfg, _ConstFeedback(), seed=3, asset_dir=asset_dir)
    clock = loop_clock(cfg)
    sw = Stopwatch(dict.fromkeys(STAGES, 0.0))
    with World(physics_hz=cfg.physics_hz) as world:
        plant = build_plant(world, spec, cfg, 3, AssetCache(asset_dir))
        params = StepParams(clock, "realtime", "pair", False, False, 3, 0.0, False, 0.0)
        loop = ClosedLoop(plant, _ConstFeedback(), params, sw)
        rec = TrialRecorder(plant.pair_names, clock.ctrl / clock.physics_hz)
        state = LoopState.initial()
        same_state = []
        for s in range(clock.max_steps(1.0)):
            before = state
            state, out = loop.step(state, s)
            rec.record(out)
            arrives = bool(before.pending) and before.pending[0][0] <= s
            if s % clock.cam and s % clock.ctrl and s % clock.snn and not arrives:
                same_state.append(state is before)  # nothing of the loop's own changed
            if state.done:
                break
    assert state.reason == "timeout" and all(same_state) and same_state
    assert state.phi[1] == 5.0  # a φ arrived; the first is usable at 0.15 s
    tr = ref.trajectory
    np.testing.assert_array_equal(tr.phi_decoded, [s.phi_decoded for s in rec.samples])
    np.testing.assert_array_equal(tr.y, [s.y for s in rec.samples])
    assert rec.calls == ref.calls
    assert set(sw.seconds) == set(STAGES) and sw.seconds["physics"] > 0
    assert sw.seconds["snn"] == pytest.approx(rec.calls["snn"] * 1e-3)
    assert list(ref.timings_s) == list(STAGES)
