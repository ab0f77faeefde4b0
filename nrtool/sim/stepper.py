"""One physics step of the closed loop: ``ClosedLoop.step(state, s) -> (state, output)``.

The loop is split Norse-style into explicit parts (``nrtool.sim.loop.run_trial`` drives them):

* :class:`LoopState` — the loop's own state between physics steps (newest usable φ, the
  commanded twist, φ results still in flight, frames waiting for the next perception,
  termination), frozen: a step returns a new one;
* :class:`StepParams` — what never changes during a trial (the :class:`LoopClock`, schedule,
  frame policy, seed …);
* :class:`SimPlant` — the simulated collaborators the step acts on (pybullet world, arm,
  camera, the :class:`~nrtool.plan.motion.MotionLoop`). Their state is physical (pybullet's
  bodies, the arm's joints) or the controller's own (DMP/PID), and stays in those objects;
* :class:`StepOutput` — what a step produced for the recorder (:mod:`nrtool.sim.recorder`);
* a :class:`~nrtool.core.timing.Stopwatch` that the step's stages are timed into; the times
  never influence the trajectory.

Per physics step s (t = s/f_phys), in this order (``nrtool.sim.loop`` has the whole schedule):
move scripted obstacles; camera tick (render the frames the schedule uses); perception (the
:class:`~nrtool.plan.protocols.Feedback` gets the frames rendered since its previous call);
newest usable φ; control tick (overlap flags, ``MotionLoop.tick``, one :class:`ControlSample`;
stop on termination); resolved-rate twist execution, joint integration and the physics step.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal, TypeVar

import numpy as np
from numpy.typing import NDArray

from nrtool.core.seeding import stage_rng
from nrtool.core.timing import Stopwatch
from nrtool.errors import ConfigError
from nrtool.plan.motion import MotionLoop, TickOutput
from nrtool.plan.protocols import Feedback, FeedbackResult, FramePolicy
from nrtool.sim._pybullet import pb
from nrtool.sim.camera import WristCamera, frames_to_stream
from nrtool.sim.collisions import pair_overlaps
from nrtool.sim.robot import EE_COLLISION_LINKS, Gen3
from nrtool.sim.scenes import ObstacleSpec
from nrtool.sim.world import World

__all__ = [
    "FEEDBACK_STAGES",
    "STAGES",
    "ClosedLoop",
    "ControlSample",
    "LoopClock",
    "LoopState",
    "Perception",
    "SimPlant",
    "StepOutput",
    "StepParams",
    "whole_steps",
]

T = TypeVar("T")

#: the stages a trial's wall time is split into (``TrialResult.timings_s`` keys, in this order)
STAGES = ("render", "emulate", "snn", "decode", "control", "physics", "collision")

#: the stages a feedback reports itself (``FeedbackResult.timings_s``)
FEEDBACK_STAGES = ("emulate", "snn", "decode")


def whole_steps(period_s: float, physics_hz: float, what: str) -> int:
    """``period_s`` as a whole number (≥ 1) of physics steps at ``physics_hz``.

    Raises:
        ConfigError: the period is not a whole number of steps (``what`` names the option).
    """
    n = period_s * physics_hz
    k = round(n)
    if k < 1 or abs(n - k) > 1e-6:
        msg = (
            f"{what} ({period_s:g} s) must be a whole number of physics steps at {physics_hz:g} Hz"
        )
        raise ConfigError(msg)
    return k


@dataclass(frozen=True, slots=True)
class LoopClock:
    """The loop's rates as whole numbers of physics steps (one master counter).

    Attributes:
        physics_hz: physics rate [Hz].
        ctrl: control period [steps].
        ik: resolved-rate (twist execution) period [steps].
        cam: camera period [steps].
        snn: SNN iteration period [steps] (``realtime`` schedule).
        latency: delay of φ after its source frame [steps].
    """

    physics_hz: float
    ctrl: int
    ik: int
    cam: int
    snn: int
    latency: int

    def used_by_snn(self, j: int) -> bool:
        """Whether camera tick ``j`` is the newest frame at some SNN start (realtime schedule)."""
        # SNN iteration k starts at step k·snn and takes tick floor(k·snn / cam).
        s_lo = j * self.cam
        s_hi = s_lo + self.cam  # tick j is the newest for starts in [s_lo, s_hi)
        k = -(-s_lo // self.snn)  # first start ≥ s_lo
        return k * self.snn < s_hi

    def max_steps(self, timeout_s: float) -> int:
        """Physics steps after which a trial has certainly timed out (timeout + 1 s)."""
        return math.ceil((timeout_s + 1.0) * self.physics_hz)


@dataclass(frozen=True, slots=True)
class StepParams:
    """What a trial's steps share (fixed for the trial).

    Attributes:
        clock: the rates.
        schedule: ``"realtime"`` (an SNN iteration every ``clock.snn`` steps on the newest
            frame, φ usable ``clock.latency`` steps after that frame) or ``"synchronous"``
            (every frame, zero latency).
        policy: the feedback's frame policy (``"none"`` renders nothing for it).
        render_all: render every camera tick (recordings, baselines); the trajectory is
            unchanged.
        record_frames: hand every rendered frame to the recorder.
        seed: root seed; camera tick j's pixel noise draws from ``stage_rng(seed, "camera", j)``.
        collision_tolerance: penetration depth to count as an overlap [m].
        wait_for_obstacle: success only after the obstacles' scripted motion ends (A26).
        motion_end_s: when the last scripted obstacle motion ends [s].
    """

    clock: LoopClock
    schedule: Literal["realtime", "synchronous"]
    policy: FramePolicy
    render_all: bool
    record_frames: bool
    seed: int
    collision_tolerance: float
    wait_for_obstacle: bool
    motion_end_s: float


@dataclass(frozen=True, slots=True)
class SimPlant:
    """The simulated collaborators of a trial (built by :func:`nrtool.sim.loop.build_plant`).

    Attributes:
        world: the pybullet client.
        arm: the Gen3.
        camera: the wrist camera.
        motion: the motion loop (DMP, PID, safety; explicit state inside).
        obstacle_ids: pybullet body ids of the obstacles, in spec order.
        obstacles: their specs, in the same order.
        pair_names: ``"<EE link>|<obstacle>"`` of every overlap flag, link-major.
    """

    world: World
    arm: Gen3
    camera: WristCamera
    motion: MotionLoop
    obstacle_ids: tuple[int, ...]
    obstacles: tuple[ObstacleSpec, ...]
    pair_names: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class LoopState:
    """The loop's state between two physics steps.

    Attributes:
        phi: float64 (3,), newest usable φ (DMP acceleration units).
        v_cmd: float64 (3,), newest commanded linear twist [m/s].
        pending: φ results in flight, ``(step from which usable, φ)`` in arrival order.
        buffer: uint8 (H, W, 3) BGR frames rendered for the next perception call.
        buffer_t: their timestamps [µs].
        done: the motion loop terminated.
        reason: why (``"goal"``/``"timeout"``; ``"timeout"`` until done).
    """

    phi: NDArray[np.float64]
    v_cmd: NDArray[np.float64]
    pending: tuple[tuple[int, NDArray[np.float64]], ...] = ()
    buffer: tuple[NDArray[np.uint8], ...] = ()
    buffer_t: tuple[int, ...] = ()
    done: bool = False
    reason: str = "timeout"

    @classmethod
    def initial(cls) -> LoopState:
        """The state at trial time 0: φ = 0, at rest, nothing in flight."""
        return cls(np.zeros(3), np.zeros(3))


@dataclass(frozen=True, slots=True)
class ControlSample:
    """One control tick's record (a trajectory row; shapes as in :class:`Trajectory`).

    Attributes:
        t: trial time [s].
        y: float64 (3,), tool position [m].
        y_target: float64 (3,), waypoint [m].
        v_cmd: float64 (3,), commanded twist [m/s].
        phi: float64 (3,), φ applied.
        phi_decoded: float64 (3,), newest usable φ.
        q: float64 (7,), joint positions [rad].
        obstacle: float64 (3,), first obstacle's position [m] (NaN without obstacles).
        safety_active: C1 ∧ C2 held.
        overlap: bool (n_pairs,), EE/obstacle overlap flags.
    """

    t: float
    y: NDArray[np.float64]
    y_target: NDArray[np.float64]
    v_cmd: NDArray[np.float64]
    phi: NDArray[np.float64]
    phi_decoded: NDArray[np.float64]
    q: NDArray[np.float64]
    obstacle: NDArray[np.float64]
    safety_active: bool
    overlap: NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class Perception:
    """One feedback call: the step it ran at [s] and its result."""

    t_s: float
    result: FeedbackResult


@dataclass(frozen=True, slots=True)
class StepOutput:
    """What one physics step produced.

    Attributes:
        rendered: frames rendered this step (0 or 1).
        kept: ``(t [µs], frame)`` of the rendered frame when frames are recorded.
        perceptions: the feedback calls of this step.
        sample: the control tick's record (None off control ticks).
        physics: a physics step ran (not on the terminating tick).
    """

    rendered: int = 0
    kept: tuple[tuple[int, NDArray[np.uint8]], ...] = ()
    perceptions: tuple[Perception, ...] = ()
    sample: ControlSample | None = None
    physics: bool = True


_PHYSICS_ONLY = StepOutput()


class ClosedLoop:
    """The closed-loop stepper: ``step(state, s)`` advances the trial by physics step ``s``.

    Args:
        plant: the simulated collaborators.
        feedback: the φ source (already reset).
        params: the trial's fixed settings.
        stopwatch: stage wall times are added to it (:data:`STAGES`; the feedback's own
            :data:`FEEDBACK_STAGES` times as it reports them).
    """

    def __init__(
        self, plant: SimPlant, feedback: Feedback, params: StepParams, stopwatch: Stopwatch
    ) -> None:
        self.plant = plant
        self.feedback = feedback
        self.params = params
        self.stopwatch = stopwatch
        clk = params.clock
        self._dt_phys = 1.0 / clk.physics_hz
        self._dt_ik = clk.ik / clk.physics_hz
        self._perceives = params.policy != "none"
        # scripted obstacles with the (constant) orientation they are reset to
        self._moving = tuple(
            (body, ob, pb.getQuaternionFromEuler([0, 0, math.radians(ob.yaw_deg)]))
            for body, ob in zip(plant.obstacle_ids, plant.obstacles, strict=True)
            if ob.motion is not None
        )

    def step(self, state: LoopState, s: int) -> tuple[LoopState, StepOutput]:
        """Advance by physics step ``s`` (time ``s / physics_hz`` since the trigger).

        Returns:
            The next state (``state`` itself when nothing of it changed) and the step's output.
        """
        p, clk = self.params, self.params.clock
        t = s / clk.physics_hz
        if self._moving:
            self._timed("physics", self._move_obstacles, t)
        out = _PHYSICS_ONLY
        # 2.–3. camera and perception
        if s % clk.cam == 0:
            state, out = self._camera_tick(state, s, t)
        if self._perceives and p.schedule == "realtime" and s % clk.snn == 0 and state.buffer:
            usable = (s // clk.cam) * clk.cam + clk.latency
            state, perceived = self._perceive(state, s, usable)
            out = replace(out, perceptions=(*out.perceptions, perceived))
        # newest usable φ
        if state.pending and state.pending[0][0] <= s:
            phi, pending = state.phi, state.pending
            while pending and pending[0][0] <= s:
                phi, pending = pending[0][1], pending[1:]
            state = replace(state, phi=phi, pending=pending)
        # 4. control tick
        if s % clk.ctrl == 0:
            state, sample = self._control_tick(state, t)
            out = replace(out, sample=sample, physics=not state.done)
            if state.done:
                return state, out
        # 5. twist execution and physics
        if s % clk.ik == 0:
            self._timed("control", self.plant.arm.command, state.v_cmd, self._dt_ik)
        self._timed("physics", self._physics_step)
        return state, out

    # -- the stages --------------------------------------------------------------------------

    def _timed(self, stage: str, fn: Callable[..., T], *args: Any) -> T:
        """``fn(*args)``, its wall time added to ``stage``.

        (``Stopwatch.add`` with two clock reads: the ``with stopwatch(stage)`` form costs
        ≈ 3 µs a call, ≈ 5 % of a baseline trial at 240 Hz.)
        """
        t0 = time.perf_counter()
        try:
            return fn(*args)
        finally:
            self.stopwatch.add(stage, time.perf_counter() - t0)

    def _physics_step(self) -> None:
        self.plant.arm.apply(self._dt_phys)
        self.plant.world.step()

    def _move_obstacles(self, t: float) -> None:
        cid = self.plant.world.cid
        for body, ob, quat in self._moving:
            pos = ob.position_at(t)
            pb.resetBasePositionAndOrientation(body, pos.tolist(), quat, physicsClientId=cid)

    def _camera_tick(self, state: LoopState, s: int, t: float) -> tuple[LoopState, StepOutput]:
        p, clk = self.params, self.params.clock
        j = s // clk.cam
        # frames the perception will consume: every tick (stateful emulator or synchronous
        # schedule), else the newest frame of an SNN start and its predecessor (frame pairs of
        # a differencing emulator)
        use = self._perceives and (
            p.policy == "all"
            or p.schedule == "synchronous"
            or clk.used_by_snn(j)
            or clk.used_by_snn(j + 1)
        )
        if not (p.render_all or use):
            return state, _PHYSICS_ONLY
        frame = self._timed("render", self._render, j)
        t_us = round(t * 1e6)
        kept = ((t_us, frame),) if p.record_frames else ()
        if not use:
            return state, StepOutput(rendered=1, kept=kept)
        state = replace(state, buffer=(*state.buffer, frame), buffer_t=(*state.buffer_t, t_us))
        perceptions: tuple[Perception, ...] = ()
        if p.schedule == "synchronous":
            state, perceived = self._perceive(state, s, s)
            perceptions = (perceived,)
        return state, StepOutput(rendered=1, kept=kept, perceptions=perceptions)

    def _render(self, j: int) -> NDArray[np.uint8]:
        """Camera tick ``j``: uint8 (H, W, 3) BGR from the current tool pose."""
        pos, rot = self.plant.arm.tool_pose()
        return self.plant.camera.render(pos, rot, stage_rng(self.params.seed, "camera", j))

    def _perceive(self, state: LoopState, s: int, usable: int) -> tuple[LoopState, Perception]:
        """Call the feedback on the buffered frames; its φ becomes usable at step ``usable``."""
        res = self.feedback(frames_to_stream(list(state.buffer), list(state.buffer_t)))
        for k in FEEDBACK_STAGES:
            if k in res.timings_s:
                self.stopwatch.add(k, float(res.timings_s[k]))
        phi = np.asarray(res.phi, dtype=np.float64)
        state = replace(state, pending=(*state.pending, (usable, phi)), buffer=(), buffer_t=())
        return state, Perception(s / self.params.clock.physics_hz, res)

    def _control_tick(self, state: LoopState, t: float) -> tuple[LoopState, ControlSample]:
        plant, arm = self.plant, self.plant.arm
        flags = self._timed(
            "collision", pair_overlaps, plant.world.cid, arm.body, EE_COLLISION_LINKS,
            plant.obstacle_ids, self.params.collision_tolerance,
        )  # fmt: skip
        y, tick = self._timed("control", self._motion_tick, state.phi, t)
        first = plant.obstacles[0].position_at(t) if plant.obstacles else np.full(3, np.nan)
        sample = ControlSample(
            t, y, tick.y_target, tick.v_cmd, tick.phi, state.phi.copy(), arm.q.copy(), first,
            tick.safety_active, flags,
        )  # fmt: skip
        if tick.done:
            return replace(state, v_cmd=tick.v_cmd, done=True, reason=tick.reason), sample
        return replace(state, v_cmd=tick.v_cmd), sample

    def _motion_tick(
        self, phi: NDArray[np.float64], t: float
    ) -> tuple[NDArray[np.float64], TickOutput]:
        """Read the tool and run the motion loop with φ; (tool position (3,) [m], tick)."""
        p, arm = self.params, self.plant.arm
        y, _ = arm.tool_pose()
        ydot = arm.tool_velocity()
        tick = self.plant.motion.tick(
            t, y, phi, ydot=ydot,
            obstacle_done=(not p.wait_for_obstacle) or t >= p.motion_end_s - 1e-9,
        )  # fmt: skip
        return y, tick
