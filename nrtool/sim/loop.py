"""Closed-loop stepper: pybullet Gen3 + wrist camera + pluggable φ feedback → Trajectory.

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

Per-stage wall times (render, emulate, snn, decode, control, physics, collision) are summed
with ``time.perf_counter``; they never influence the trajectory, which is bit-identical for the
same scenario, parameters and seed (``simulation.md`` §6).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from nrtool.core.config import StageConfig
from nrtool.core.frames import FrameStream
from nrtool.core.seeding import stage_rng
from nrtool.core.trajectory import Trajectory
from nrtool.errors import ConfigError, SimError
from nrtool.plan.motion import MotionConfig, MotionLoop
from nrtool.plan.protocols import Feedback, FeedbackResult, ZeroFeedback
from nrtool.plan.safety import Variant
from nrtool.sim._pybullet import pb
from nrtool.sim.assets import AssetCache
from nrtool.sim.camera import CameraConfig, WristCamera, frames_to_stream, start_renderer
from nrtool.sim.collisions import OverlapCounter, pair_overlaps
from nrtool.sim.raster import raster_scene
from nrtool.sim.robot import EE_COLLISION_LINKS, ArmConfig, Gen3, write_gen3_urdf
from nrtool.sim.scenes import SceneBuilder, SceneSpec
from nrtool.sim.world import World

__all__ = [
    "STAGES",
    "LoopConfig",
    "TrialResult",
    "TrialSpec",
    "run_trial",
]

Vec3 = tuple[float, float, float]
STAGES = ("render", "emulate", "snn", "decode", "control", "physics", "collision")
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
        timings_s: summed wall time per stage (:data:`STAGES`) [s].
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


def _steps(period_s: float, physics_hz: float, what: str) -> int:
    n = period_s * physics_hz
    k = round(n)
    if k < 1 or abs(n - k) > 1e-6:
        msg = (
            f"{what} ({period_s:g} s) must be a whole number of physics steps at {physics_hz:g} Hz"
        )
        raise ConfigError(msg)
    return k


@dataclass(slots=True)
class _Clock:
    physics_hz: float
    ctrl: int
    ik: int
    cam: int
    snn: int
    latency: int


def _clock(cfg: LoopConfig) -> _Clock:
    hz = cfg.physics_hz
    return _Clock(
        hz,
        _steps(1.0 / cfg.motion.f_ctrl, hz, "motion.f_ctrl period"),
        _steps(1.0 / cfg.arm.ik_hz, hz, "arm.ik_hz period"),
        _steps(1.0 / cfg.camera.rate_hz, hz, "camera.rate_hz period"),
        _steps(cfg.snn_period_s, hz, "snn_period_s"),
        _steps(cfg.latency_s, hz, "latency_s") if cfg.latency_s > 0 else 0,
    )


def run_trial(
    spec: TrialSpec,
    config: LoopConfig | None = None,
    feedback: Feedback | None = None,
    *,
    seed: int = 0,
    asset_dir: Path | None = None,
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

    Returns:
        The trajectory, per-stage timings and (optionally) the rendered frames.

    Raises:
        SimError: the start pose is unreachable or pybullet fails.
        ConfigError: rates that do not divide the physics rate.
    """
    wall0 = time.perf_counter()
    cfg = config or LoopConfig()
    fb: Feedback = feedback or ZeroFeedback()
    clk = _clock(cfg)
    assets = AssetCache(asset_dir)
    timings = dict.fromkeys(STAGES, 0.0)
    calls = dict.fromkeys(STAGES, 0)
    with World(physics_hz=cfg.physics_hz) as world:
        cid = world.cid
        renderer = start_renderer(cid, cfg.camera.renderer)  # before any body (EGL)
        urdf = write_gen3_urdf(assets.root)
        arm = Gen3(cid, urdf, cfg.arm, base_position=spec.scene.robot_base)
        builder = SceneBuilder(cid, assets)
        scene = builder.build(spec.scene)
        start = np.asarray(spec.start, dtype=np.float64)
        arm.solve_ik(start, TOOL_ROTATION)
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
        loop = MotionLoop(motion_cfg, arm.tool_pose()[0], spec.goal, variant=spec.variant)
        obstacles = list(zip(scene.obstacle_ids, spec.scene.obstacles, strict=True))
        pair_names = tuple(
            f"{ln}|{on}" for _, ln in EE_COLLISION_LINKS for on in scene.obstacle_names
        )
        counter = OverlapCounter(len(pair_names))
        motion_end_s = max((ob.motion_end_s for _, ob in obstacles), default=0.0)
        fb.reset()
        policy = fb.frame_policy
        # record_frames keeps what is rendered; only a baseline (which renders nothing) renders
        # every tick for it, so that recording never changes what a feedback sees
        render_all = (
            cfg.render_baseline or cfg.render_all_ticks or (cfg.record_frames and policy == "none")
        )
        rows: dict[str, list[NDArray[np.float64]]] = {
            k: [] for k in ("y", "y_target", "v_cmd", "phi", "phi_decoded", "q", "obstacle")
        }
        t_rows: list[float] = []
        active_rows: list[bool] = []
        overlap_rows: list[NDArray[np.bool_]] = []
        pending: list[tuple[int, FeedbackResult]] = []  # (step when usable, result)
        phi_now = np.zeros(3)
        buffer: list[NDArray[np.uint8]] = []
        buffer_t: list[int] = []
        kept: list[NDArray[np.uint8]] = []
        kept_t: list[int] = []
        info_rows: list[dict[str, float]] = []
        v_cmd = np.zeros(3)
        reason = "timeout"
        max_steps = math.ceil((motion_cfg.timeout_s + 1.0) * clk.physics_hz)
        dt_phys = 1.0 / clk.physics_hz
        dt_ik = clk.ik / clk.physics_hz
        dt_ctrl = clk.ctrl / clk.physics_hz

        def perceive(
            step: int, frames: list[NDArray[np.uint8]], ts: list[int], usable: int
        ) -> None:
            res = fb(frames_to_stream(frames, ts))
            for k2 in ("emulate", "snn", "decode"):
                if k2 in res.timings_s:
                    timings[k2] += float(res.timings_s[k2])
                    calls[k2] += 1
            # per-call stage times [s] next to the counts: the compute-time table's spread and
            # its split by input (no-stimulus presentations) need them call by call
            per_call = {f"{k2}_s": float(v) for k2, v in res.timings_s.items()}
            info_rows.append({"t_s": step / clk.physics_hz, **dict(res.info), **per_call})
            pending.append((usable, res))

        for s in range(max_steps):
            t = s / clk.physics_hz
            # 1. scripted obstacles
            t0 = time.perf_counter()
            for body, ob in obstacles:
                if ob.motion is not None:
                    pos = ob.position_at(t)
                    quat = pb.getQuaternionFromEuler([0, 0, math.radians(ob.yaw_deg)])
                    pb.resetBasePositionAndOrientation(
                        body, pos.tolist(), quat, physicsClientId=cid
                    )
            timings["physics"] += time.perf_counter() - t0
            # 2.–3. camera and perception
            if s % clk.cam == 0:
                j = s // clk.cam
                # frames the perception will consume: every tick (stateful emulator or
                # synchronous schedule), else the newest frame of an SNN start and its
                # predecessor (frame pairs of a differencing emulator)
                use = policy != "none" and (
                    policy == "all"
                    or cfg.schedule == "synchronous"
                    or _used_by_snn(j, clk)
                    or _used_by_snn(j + 1, clk)
                )
                need = render_all or use
                if need:
                    t0 = time.perf_counter()
                    p, r = arm.tool_pose()
                    frame = camera.render(p, r, stage_rng(seed, "camera", j))
                    timings["render"] += time.perf_counter() - t0
                    calls["render"] += 1
                    t_us = round(t * 1e6)
                    if cfg.record_frames:
                        kept.append(frame)
                        kept_t.append(t_us)
                    if use:
                        buffer.append(frame)
                        buffer_t.append(t_us)
                    if policy != "none" and cfg.schedule == "synchronous":
                        perceive(s, buffer, buffer_t, s)
                        buffer, buffer_t = [], []
            if policy != "none" and cfg.schedule == "realtime" and s % clk.snn == 0:
                j_src = s // clk.cam
                if buffer:
                    perceive(s, buffer, buffer_t, j_src * clk.cam + clk.latency)
                    buffer, buffer_t = [], []
            # newest usable φ
            while pending and pending[0][0] <= s:
                phi_now = np.asarray(pending.pop(0)[1].phi, dtype=np.float64)
            # 4. control tick
            if s % clk.ctrl == 0:
                t0 = time.perf_counter()
                flags = pair_overlaps(
                    cid, arm.body, EE_COLLISION_LINKS, scene.obstacle_ids, cfg.collision_tolerance
                )
                counter.update(flags, dt_ctrl)
                timings["collision"] += time.perf_counter() - t0
                calls["collision"] += 1
                t0 = time.perf_counter()
                y, _ = arm.tool_pose()
                ydot = arm.tool_velocity()
                out = loop.tick(
                    t, y, phi_now, ydot=ydot,
                    obstacle_done=(not spec.wait_for_obstacle) or t >= motion_end_s - 1e-9,
                )  # fmt: skip
                v_cmd = out.v_cmd
                timings["control"] += time.perf_counter() - t0
                calls["control"] += 1
                t_rows.append(t)
                rows["y"].append(y)
                rows["y_target"].append(out.y_target)
                rows["v_cmd"].append(out.v_cmd)
                rows["phi"].append(out.phi)
                rows["phi_decoded"].append(phi_now.copy())
                rows["q"].append(arm.q.copy())
                rows["obstacle"].append(
                    obstacles[0][1].position_at(t) if obstacles else np.full(3, np.nan)
                )
                active_rows.append(out.safety_active)
                overlap_rows.append(flags)
                if out.done:
                    reason = out.reason
                    break
            # 5. twist execution and physics
            t0 = time.perf_counter()
            if s % clk.ik == 0:
                arm.command(v_cmd, dt_ik)
                timings["control"] += time.perf_counter() - t0
                t0 = time.perf_counter()
            arm.apply(dt_phys)
            world.step()
            timings["physics"] += time.perf_counter() - t0
            calls["physics"] += 1
        else:  # pragma: no cover - the motion loop's timeout always fires first
            msg = f"trial {spec.name!r} ran past its timeout without terminating"
            raise SimError(msg)
    n = len(t_rows)
    traj = Trajectory(
        t=np.asarray(t_rows),
        y=np.asarray(rows["y"]),
        y_target=np.asarray(rows["y_target"]),
        v_cmd=np.asarray(rows["v_cmd"]),
        phi=np.asarray(rows["phi"]),
        phi_decoded=np.asarray(rows["phi_decoded"]),
        safety_active=np.asarray(active_rows, dtype=bool),
        overlap=np.asarray(overlap_rows, dtype=bool).reshape(n, len(pair_names)),
        q=np.asarray(rows["q"]),
        obstacle=np.asarray(rows["obstacle"]),
        start=loop.start,
        goal=np.asarray(spec.goal, dtype=np.float64),
        reason=reason,
        pair_names=pair_names,
        meta={
            "trial": spec.name,
            "task": spec.task,
            "seed": seed,
            "schedule": cfg.schedule,
            "control": cfg.arm.control,
            "drive": cfg.arm.drive,
            "renderer": camera.renderer,
            "resolution": f"{cfg.camera.width}x{cfg.camera.height}",
            "shadow": cfg.camera.shadow,
            "physics_hz": cfg.physics_hz,
            "f_ctrl": cfg.motion.f_ctrl,
            "pybullet_api": int(pb.getAPIVersion()),
        },
    )
    frames = frames_to_stream(kept, kept_t) if cfg.record_frames else None
    return TrialResult(
        traj, timings, calls, frames, counter.onsets, time.perf_counter() - wall0, info_rows
    )


def _used_by_snn(j: int, clk: _Clock) -> bool:
    """Whether camera tick ``j`` is the newest frame at some SNN start (realtime schedule)."""
    # SNN iteration k starts at step k·snn and takes tick floor(k·snn / cam).
    s_lo = j * clk.cam
    s_hi = s_lo + clk.cam  # tick j is the newest for starts in [s_lo, s_hi)
    k = -(-s_lo // clk.snn)  # first start ≥ s_lo
    return k * clk.snn < s_hi
