"""Closed-loop trial: pybullet Gen3 + wrist camera + pluggable φ feedback → Trajectory.

Time base: one master counter of physics steps (default 240 Hz). Every other rate must divide
it exactly (checked): control (20 Hz), resolved-rate twist execution (120 Hz), camera (30 Hz)
and the SNN period (0.15 s = 36 steps). Trial time 0 is the execution trigger; dynamic
obstacles start moving then (``algorithms.md`` §9.6).

Per physics step s (t = s/f_phys), in this order:

1. move scripted obstacles kinematically (``resetBasePositionAndOrientation``);
2. camera tick (s multiple of the camera period): render if the schedule needs this frame;
3. perception — the :class:`~nrtool.plan.protocols.Feedback` is called with the frames rendered
   since its previous call:

   * ``schedule = "synchronous"``: every camera frame, at once, zero latency;
   * ``schedule = "realtime"`` (the paper's asynchronous ROS timing, §1): an SNN iteration
     starts every ``snn_period_s`` on the **newest** camera frame (older ones are dropped, queue
     size 1) and its φ becomes usable ``latency_s`` after that frame. Only the frames that are
     used are rendered: the newest frame and, for ``frame_policy = "pair"``, the camera tick
     before it (``"all"`` renders every tick for stateful emulators; ``"none"`` renders nothing);
4. control tick (s multiple of the control period): read the tool position, test EE/obstacle
   overlap, run :class:`~nrtool.plan.motion.MotionLoop` with the newest usable φ, record a
   sample; stop on termination;
5. resolved-rate twist execution (s multiple of the IK period), joint integration, physics step.

The loop is an explicit stepper (:mod:`nrtool.sim.stepper`: a frozen loop state, one
``ClosedLoop.step(state, s)`` per physics step) with a recorder (:mod:`nrtool.sim.recorder`)
and a :class:`~nrtool.core.timing.Stopwatch` as separate collaborators; :func:`run_trial` builds
the simulation (:func:`build_plant`) and drives them. Per-stage wall times (render, emulate,
snn, decode, control, physics, collision) never influence the trajectory, which is
bit-identical for the same scenario, parameters and seed (``simulation.md`` §6).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

from nrtool.core.config import StageConfig
from nrtool.core.frames import FrameStream
from nrtool.core.seeding import stage_rng
from nrtool.core.timing import Stopwatch
from nrtool.core.trajectory import Trajectory
from nrtool.errors import SimError
from nrtool.plan.motion import MotionConfig, MotionLoop
from nrtool.plan.protocols import Feedback, FramePolicy, ZeroFeedback
from nrtool.plan.safety import Variant
from nrtool.sim._pybullet import pb
from nrtool.sim.assets import AssetCache
from nrtool.sim.camera import CameraConfig, WristCamera, start_renderer
from nrtool.sim.raster import raster_scene
from nrtool.sim.recorder import TrialRecorder
from nrtool.sim.robot import EE_COLLISION_LINKS, ArmConfig, Gen3, write_gen3_urdf
from nrtool.sim.scenes import SceneBuilder, SceneSpec
from nrtool.sim.stepper import (
    STAGES,
    ClosedLoop,
    LoopClock,
    LoopState,
    SimPlant,
    StepParams,
    whole_steps,
)
from nrtool.sim.world import World

__all__ = [
    "TOOL_ROTATION",
    "LoopConfig",
    "TrialResult",
    "TrialSpec",
    "build_plant",
    "loop_clock",
    "run_trial",
]

Vec3 = tuple[float, float, float]
# tool orientation holding the camera horizontal and looking along world +x:
# tool z (approach) = +x, tool y (camera up) = +z, tool x = +y
TOOL_ROTATION = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


class TrialSpec(StageConfig):
    """A fully resolved trial: scene, start, goal and the task-specific rules."""

    name: str = "trial"
    task: int = Field(1, ge=1, le=4)
    scene: SceneSpec = Field(default_factory=SceneSpec)
    start: Vec3 = (0.0, 0.0, 0.40)
    goal: Vec3 = (0.65, 0.0, 0.40)
    variant: Variant = Field("path", description="safety reference (Task 4: 'start')")
    wait_for_obstacle: bool = Field(False, description="A26: success only after the motion ends")
    workspace_lo: Vec3 = (-math.inf, -math.inf, -math.inf)
    workspace_hi: Vec3 = (math.inf, math.inf, math.inf)


class LoopConfig(StageConfig):
    """Closed-loop settings."""

    physics_hz: float = Field(240.0, gt=0)
    schedule: Literal["realtime", "synchronous"] = "realtime"
    snn_period_s: float = Field(0.15, gt=0, description="SNN iteration period [s]")
    latency_s: float = Field(0.15, ge=0, description="φ delay after its source frame [s]")
    motion: MotionConfig = Field(default_factory=MotionConfig)
    arm: ArmConfig = Field(default_factory=ArmConfig)
    camera: CameraConfig = Field(default_factory=CameraConfig)
    record_frames: bool = Field(False, description="keep every rendered frame in the result")
    render_baseline: bool = Field(
        False, description="render camera frames even when the feedback needs none"
    )
    render_all_ticks: bool = Field(
        False,
        description="render every camera tick (recordings, videos); the trajectory is unchanged",
    )
    collision_tolerance: float = Field(0.0, ge=0, description="penetration depth to count [m]")


@dataclass(slots=True)
class TrialResult:
    """Outcome of :func:`run_trial`.

    Attributes:
        trajectory: per-tick record.
        timings_s: summed wall time per stage (:data:`nrtool.sim.stepper.STAGES`, in order) [s].
        calls: number of calls per stage.
        frames: rendered frames when ``record_frames`` (else None).
        n_collision_onsets: rising edges counted during the run.
        wall_s: wall time of the whole trial including scene building [s].
        feedback_info: per perception call, the feedback's ``info`` plus ``t_s``.
    """

    trajectory: Trajectory
    timings_s: dict[str, float]
    calls: dict[str, int]
    frames: FrameStream | None
    n_collision_onsets: int
    wall_s: float
    feedback_info: list[dict[str, float]] = field(default_factory=list)


def loop_clock(cfg: LoopConfig) -> LoopClock:
    """The rates of ``cfg`` in physics steps.

    Raises:
        ConfigError: a period that is not a whole number of physics steps.
    """
    hz = cfg.physics_hz
    return LoopClock(
        hz,
        whole_steps(1.0 / cfg.motion.f_ctrl, hz, "motion.f_ctrl period"),
        whole_steps(1.0 / cfg.arm.ik_hz, hz, "arm.ik_hz period"),
        whole_steps(1.0 / cfg.camera.rate_hz, hz, "camera.rate_hz period"),
        whole_steps(cfg.snn_period_s, hz, "snn_period_s"),
        whole_steps(cfg.latency_s, hz, "latency_s") if cfg.latency_s > 0 else 0,
    )


def build_plant(
    world: World, spec: TrialSpec, cfg: LoopConfig, seed: int, assets: AssetCache
) -> SimPlant:
    """Load the arm and the scene into ``world``, place the arm at the start, set up the camera.

    Raises:
        SimError: the start pose is unreachable or pybullet fails.
    """
    cid = world.cid
    renderer = start_renderer(cid, cfg.camera.renderer)  # before any body (EGL)
    arm = Gen3(cid, write_gen3_urdf(assets.root), cfg.arm, base_position=spec.scene.robot_base)
    builder = SceneBuilder(cid, assets)
    scene = builder.build(spec.scene)
    arm.solve_ik(np.asarray(spec.start, dtype=np.float64), TOOL_ROTATION)
    raster = (
        raster_scene(cid, builder.body_textures, skip_bodies=(arm.body,))
        if renderer == "raster"
        else None
    )
    camera = WristCamera(
        cid, cfg.camera, scene.lighting, stage_rng(seed, "camera"), renderer, raster
    )
    motion_cfg = cfg.motion.model_copy(
        update={"workspace_lo": spec.workspace_lo, "workspace_hi": spec.workspace_hi}
    )
    motion = MotionLoop(motion_cfg, arm.tool_pose()[0], spec.goal, variant=spec.variant)
    pairs = tuple(f"{ln}|{on}" for _, ln in EE_COLLISION_LINKS for on in scene.obstacle_names)
    obstacles = tuple(spec.scene.obstacles)
    return SimPlant(world, arm, camera, motion, tuple(scene.obstacle_ids), obstacles, pairs)


def _step_params(
    spec: TrialSpec, cfg: LoopConfig, clock: LoopClock, policy: FramePolicy, seed: int
) -> StepParams:
    # record_frames keeps what is rendered; only a baseline (which renders nothing) renders
    # every tick for it, so that recording never changes what a feedback sees
    render_all = (
        cfg.render_baseline or cfg.render_all_ticks or (cfg.record_frames and policy == "none")
    )
    motion_end_s = max((ob.motion_end_s for ob in spec.scene.obstacles), default=0.0)
    return StepParams(
        clock, cfg.schedule, policy, render_all, cfg.record_frames, seed,
        cfg.collision_tolerance, spec.wait_for_obstacle, motion_end_s,
    )  # fmt: skip


def run_trial(
    spec: TrialSpec,
    config: LoopConfig | None = None,
    feedback: Feedback | None = None,
    *,
    seed: int = 0,
    asset_dir: Path | None = None,
    on_progress: Callable[[float, float], None] | None = None,
) -> TrialResult:
    """Run one closed-loop trial in a fresh DIRECT world.

    Args:
        spec: the resolved trial.
        config: loop settings.
        feedback: φ source (None: the ``none`` baseline, φ = 0).
        seed: root seed; the pixel noise of camera tick j draws from
            ``stage_rng(seed, "camera", j)``, so rendering more or fewer ticks (recordings,
            ``render_all_ticks``) never changes the frames the feedback sees.
        asset_dir: asset cache root (default ``$NRTOOL_CACHE_DIR`` or ``~/.cache/nrtool``).
        on_progress: called with (simulated seconds so far, the timeout in s) every 0.1 s of
            simulated time and once at the end (a progress bar; it cannot change the trial).

    Returns:
        The trajectory, per-stage timings and (optionally) the rendered frames.

    Raises:
        SimError: the start pose is unreachable or pybullet fails.
        ConfigError: rates that do not divide the physics rate.
    """
    wall0 = time.perf_counter()
    cfg = config or LoopConfig()
    fb: Feedback = feedback or ZeroFeedback()
    clock = loop_clock(cfg)
    stopwatch = Stopwatch(dict.fromkeys(STAGES, 0.0))
    with World(physics_hz=cfg.physics_hz) as world:
        plant = build_plant(world, spec, cfg, seed, AssetCache(asset_dir))
        fb.reset()
        params = _step_params(spec, cfg, clock, fb.frame_policy, seed)
        stepper = ClosedLoop(plant, fb, params, stopwatch)
        recorder = TrialRecorder(plant.pair_names, clock.ctrl / clock.physics_hz)
        state = LoopState.initial()
        timeout_s = cfg.motion.timeout_s
        every = max(1, round(0.1 * clock.physics_hz))  # progress every 0.1 s simulated
        for s in range(clock.max_steps(timeout_s)):
            state, out = stepper.step(state, s)
            recorder.record(out)
            if on_progress is not None and s % every == 0:
                on_progress(s / clock.physics_hz, timeout_s)
            if state.done:
                break
        else:  # pragma: no cover - the motion loop's timeout always fires first
            msg = f"trial {spec.name!r} ran past its timeout without terminating"
            raise SimError(msg)
        if on_progress is not None:
            on_progress(timeout_s, timeout_s)
    traj = recorder.trajectory(
        start=plant.motion.start,
        goal=np.asarray(spec.goal, dtype=np.float64),
        reason=state.reason,
        meta=_meta(spec, cfg, seed, plant.camera.renderer),
    )
    frames = recorder.frame_stream() if cfg.record_frames else None
    wall_s = time.perf_counter() - wall0
    return TrialResult(
        traj, stopwatch.seconds, recorder.calls, frames, recorder.overlaps.onsets, wall_s,
        recorder.info,
    )  # fmt: skip


def _meta(spec: TrialSpec, cfg: LoopConfig, seed: int, renderer: str) -> dict[str, Any]:
    """The trajectory's metadata (what the trial ran with)."""
    return {
        "trial": spec.name,
        "task": spec.task,
        "seed": seed,
        "schedule": cfg.schedule,
        "control": cfg.arm.control,
        "drive": cfg.arm.drive,
        "renderer": renderer,
        "resolution": f"{cfg.camera.width}x{cfg.camera.height}",
        "shadow": cfg.camera.shadow,
        "physics_hz": cfg.physics_hz,
        "f_ctrl": cfg.motion.f_ctrl,
        "pybullet_api": int(pb.getAPIVersion()),
    }
