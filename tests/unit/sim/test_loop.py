import numpy as np
import pytest

from nrtool.core.frames import FrameStream
from nrtool.errors import ConfigError
from nrtool.experiments.scenarios import get_scenario
from nrtool.metrics import collision_onsets, trial_metrics
from nrtool.plan import FeedbackResult, MotionConfig
from nrtool.sim import AssetCache, LoopConfig, ObstacleSpec, SceneSpec, TrialSpec, World, run_trial
from nrtool.sim._pybullet import pb
from nrtool.sim.collisions import OverlapCounter, pair_overlaps
from nrtool.sim.loop import TOOL_ROTATION
from nrtool.sim.robot import EE_COLLISION_LINKS, Gen3, write_gen3_urdf
from nrtool.sim.scenes import SceneBuilder

pytestmark = pytest.mark.sim


class ImageFeedback:
    """Test φ source: lateral φ from the image's left/right brightness imbalance."""

    def __init__(self, policy="pair"):
        self.policy = policy
        self.calls: list[tuple[int, ...]] = []

    @property
    def frame_policy(self):
        return self.policy

    def reset(self):
        self.calls = []

    def __call__(self, frames: FrameStream) -> FeedbackResult:
        self.calls.append(tuple(int(t) for t in frames.t))
        img = frames.frames[-1].astype(np.float64)
        w = img.shape[1]
        u = (img[:, w // 2 :].mean() - img[:, : w // 2].mean()) / 255.0
        return FeedbackResult(np.array([0.0, 40.0 * u, 0.0]), {"emulate": 1e-4, "snn": 2e-4})


def test_collision_counting_on_scripted_pass_through(asset_dir):
    with World() as world:
        cache = AssetCache(asset_dir)
        robot = Gen3(world.cid, write_gen3_urdf(cache.root), base_position=(0.1, -0.3, 0.0))
        robot.solve_ik([0.0, 0.0, 0.4], TOOL_ROTATION)
        body = SceneBuilder(world.cid, cache).obstacle(
            ObstacleSpec(shape="box", size=0.1, position=(0.5, 0.0, 0.45))
        )
        counter = OverlapCounter(len(EE_COLLISION_LINKS))
        flags_log = []
        # the box passes through the EE along x, leaves, and comes back once more
        xs = np.concatenate([np.linspace(0.5, -0.5, 41), np.linspace(-0.5, 0.5, 41)])
        for x in xs:
            pb.resetBasePositionAndOrientation(
                body, [float(x), 0.0, 0.45], [0, 0, 0, 1], physicsClientId=world.cid
            )
            flags = pair_overlaps(world.cid, robot.body, EE_COLLISION_LINKS, [body])
            counter.update(flags, 0.05)
            flags_log.append(flags)
        log = np.asarray(flags_log)
        assert log.shape == (82, 2)
        # bracelet and camera box each entered twice; the counter matches the metric
        assert collision_onsets(log[:, 0]) == 2
        assert collision_onsets(log[:, 1]) == 2
        assert counter.onsets == 4 == collision_onsets(log)
        assert counter.samples == int(log.sum())


@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_baseline_collides_on_task1(asset_dir):
    spec = get_scenario("12").trial_spec()
    res = run_trial(spec, asset_dir=asset_dir)
    m = trial_metrics(res.trajectory)
    assert m["reason"] == "goal"
    assert m["N_collisions"] >= 1
    assert m["S"] == 0
    # calibration of the pybullet arm (default DLS, 0.1 s twist lag)
    assert 6.3 <= m["T"] <= 7.5
    assert 0.60 <= m["l_Y"] <= 0.66
    assert 0.026 <= m["d_G"] < 0.03
    assert res.calls["render"] == 0  # the baseline renders nothing
    assert res.n_collision_onsets == m["N_collisions"]
    assert set(res.timings_s) == {
        "render",
        "emulate",
        "snn",
        "decode",
        "control",
        "physics",
        "collision",
    }


def _short(schedule, **kw):
    return LoopConfig(schedule=schedule, motion=MotionConfig(timeout_s=1.0), **kw)


@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_realtime_schedule_renders_only_used_pairs(asset_dir):
    spec = get_scenario("4").trial_spec()
    fb = ImageFeedback("pair")
    res = run_trial(spec, _short("realtime"), fb, asset_dir=asset_dir)
    # SNN starts every 0.15 s: 0, 0.15, …, 0.90 → 7 calls, each with the newest camera frame
    # and the one before it (the first has only frame 0)
    assert len(fb.calls) == 7
    assert fb.calls[0] == (0,)
    for k, call in enumerate(fb.calls[1:], start=1):
        newest = (k * 36) // 8  # physics steps at 240 Hz: SNN period 36, camera period 8
        assert call == (round((newest - 1) * 1e6 / 30), round(newest * 1e6 / 30))
    # 13 used frames + tick 30 (t = 1.0 s), the older frame of the next pair, rendered just
    # before the timeout; not all 31 camera ticks
    assert res.calls["render"] == 14
    # φ becomes usable 0.15 s after its source frame
    tr = res.trajectory
    first_nonzero = tr.t[np.flatnonzero(np.abs(tr.phi_decoded[:, 1]) > 0)[0]]
    assert first_nonzero >= 0.15 - 1e-9
    assert res.timings_s["snn"] == pytest.approx(7 * 2e-4)


@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_synchronous_schedule_processes_every_frame(asset_dir):
    spec = get_scenario("4").trial_spec()
    fb = ImageFeedback("pair")
    res = run_trial(spec, _short("synchronous"), fb, asset_dir=asset_dir)
    assert len(fb.calls) == res.calls["render"] == 31
    assert all(len(c) == 1 for c in fb.calls)
    assert res.trajectory.phi_decoded[0, 1] != 0.0  # zero latency


@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_same_seed_is_bit_identical_and_seed_matters(asset_dir):
    spec = get_scenario("13").trial_spec()
    cfg = LoopConfig(motion=MotionConfig(timeout_s=1.0), record_frames=True)
    a = run_trial(spec, cfg, ImageFeedback(), seed=5, asset_dir=asset_dir)
    b = run_trial(spec, cfg, ImageFeedback(), seed=5, asset_dir=asset_dir)
    c = run_trial(spec, cfg, ImageFeedback(), seed=6, asset_dir=asset_dir)
    assert a.trajectory.digest() == b.trajectory.digest()
    np.testing.assert_array_equal(a.frames.frames, b.frames.frames)
    assert trial_metrics(a.trajectory) == trial_metrics(b.trajectory)
    assert not np.array_equal(a.frames.frames, c.frames.frames)  # camera noise follows the seed
    assert a.trajectory.digest() != c.trajectory.digest()


@pytest.mark.slow  # runs a pybullet closed-loop trial
def test_progress_callback_follows_simulated_time_and_changes_nothing(asset_dir):
    spec = get_scenario("13").trial_spec()
    cfg = LoopConfig(motion=MotionConfig(timeout_s=1.0))
    seen: list[tuple[float, float]] = []
    a = run_trial(spec, cfg, ImageFeedback(), seed=5, asset_dir=asset_dir)
    b = run_trial(
        spec, cfg, ImageFeedback(), seed=5, asset_dir=asset_dir,
        on_progress=lambda t, m: seen.append((t, m)),
    )  # fmt: skip
    assert a.trajectory.digest() == b.trajectory.digest()
    ts = [t for t, _ in seen]
    assert ts == sorted(ts) and ts[0] == 0.0 and seen[-1] == (1.0, 1.0)
    assert {m for _, m in seen} == {1.0}
    assert 9 <= len(seen) <= 12  # every 0.1 s simulated, and once at the end


def test_rates_must_divide_the_physics_rate(asset_dir):
    spec = TrialSpec(scene=SceneSpec())
    with pytest.raises(ConfigError, match="whole number of physics steps"):
        run_trial(spec, LoopConfig(motion=MotionConfig(f_ctrl=7.0)), asset_dir=asset_dir)
