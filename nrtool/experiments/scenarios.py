"""Scenario registry: the paper's scenarios 0–31 and R1–R4, the 416-scenario grid, TOML ones.

A *scenario* is a task instance with one value per task variable (the paper's Table "task
variables"): Task 1 background × obstacle type × colour (64), Task 2 also × speed (192),
Task 3 background × colour (16; the obstacle type is not a variable there, nrtool uses a box),
Task 4 background (no Office) × type × colour × speed (144) — 416 in all. Appendix B's scenarios
0–31 keep their ids and roles (pre-tuning, tuning, validation, testing). Two of them are outside
the grid as printed in the paper: 0 (the "cracker box" pre-tuning object) and 8 (Task 4 in the
Office, a background the table does not list for Task 4).

The paper's real-robot scenarios R1–R4 (its table "List of real robot experiment task
scenarios", role ``real``) are simulated in the lab scenes of :mod:`nrtool.sim.lab`: R1 Task 1,
Lab Background 1, wooden block (on a stand: "the object in Task 1 was suspended but is now
placed on a surface"); R2–R4 Task 2, Lab Background 2, with a hand, a metal bar and the wooden
block. They use the Task 1 and Task 2 geometry below unchanged. The paper moved the real Task 2
obstacles by hand and prints no speed; nrtool uses the medium speed (0.17 m/s).

Every scenario resolves to a :class:`nrtool.sim.loop.TrialSpec` through
:meth:`Scenario.trial_spec`. The geometry (task frame: x toward the goal, the arm starts at
(0, 0, 0.40) and the baseline reach is 0.65 m along +x) is built so that the **baseline path
collides**, as in the paper:

* Task 1 — a static obstacle centred 0.38 m ahead, 2 cm left and 1 cm up of the path;
* Task 2 — the obstacle crosses the path 0.40 m ahead, from ahead-left to behind-right on a
  45° diagonal (``cross_angle_deg``), timed with the offline baseline model
  (:func:`nrtool.plan.motion.simulate_offline`) so that its centre is on the path when the
  baseline EE arrives there. Until round 4 of the fidelity report it crossed straight from the
  left (0°): the wrist camera's view cone then contained it only once it was closer than the
  0.1 m near plane, so no method could see it (0 SNN input pixels in every presentation);
* Task 3 — a table (top 0.20 m) with an object at 0.72 m; the goal is 8 cm in front of and
  4 cm above the object's centre; a static box on the table 0.38 m ahead occludes it (0.42 m
  until round 4 of the fidelity report: the trailing bracelet then clipped the box's back edge
  on the descent to the goal, whatever φ did); the workspace is bounded below at table top +
  0.02 m (``algorithms.md`` §11.2 #22);
* Task 4 — the goal is the start; the obstacle approaches along −x from 0.75 m ahead (3 cm left,
  2 cm up) to 0.40 m behind the EE, and success counts only after its motion ends (A26).

Custom scenarios come from TOML (``[[scenario]]`` tables, keys as in :class:`Scenario`,
geometry overrides under ``[scenario.geometry]``); unknown keys are rejected.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pydantic import Field, ValidationError, model_validator

from nrtool.core.config import StageConfig, load_toml
from nrtool.errors import ConfigError
from nrtool.plan.motion import MotionConfig, simulate_offline

if TYPE_CHECKING:
    from nrtool.sim.loop import TrialSpec

__all__ = [
    "BACKGROUNDS_BY_TASK",
    "COLORS",
    "OBSTACLE_TYPES",
    "PAPER_SCENARIOS",
    "REAL_SCENARIOS",
    "SPEEDS",
    "Geometry",
    "Role",
    "Scenario",
    "get_scenario",
    "grid_scenarios",
    "iter_scenarios",
    "load_scenarios_toml",
    "paper_scenarios",
    "real_scenarios",
    "task_variables",
    "unseen_grid_draw",
    "with_obstacles_away",
]

Role = Literal["pre-tuning", "tuning", "validation", "testing", "real", "grid", "custom"]
BackgroundName = Literal["empty", "office", "store", "kitchen", "lab1", "lab2"]
ObstacleType = Literal[
    "box", "buckyball", "spiky_sphere", "rock", "cracker_box", "wooden_block", "hand", "metal_bar"
]
ColorName = Literal["white", "red", "yellow_black", "brick", "cracker", "wood", "skin", "metal"]
SpeedName = Literal["low", "medium", "high"]

SPEEDS: dict[str, float] = {"low": 0.09, "medium": 0.17, "high": 0.36}  # m/s (paper)
OBSTACLE_TYPES: tuple[str, ...] = ("box", "buckyball", "spiky_sphere", "rock")
COLORS: tuple[str, ...] = ("white", "red", "yellow_black", "brick")
BACKGROUNDS_BY_TASK: dict[int, tuple[str, ...]] = {
    1: ("empty", "office", "store", "kitchen"),
    2: ("empty", "office", "store", "kitchen"),
    3: ("empty", "office", "store", "kitchen"),
    4: ("empty", "store", "kitchen"),
}


class Geometry(StageConfig):
    """Task geometry in the task frame (defaults reproduce nrtool's built-in scenarios)."""

    start: tuple[float, float, float] = (0.0, 0.0, 0.40)
    reach: float = Field(0.65, gt=0, description="baseline reach along +x [m] (Tasks 1, 2)")
    obstacle_size: float = Field(0.18, gt=0, description="obstacle diameter / edge [m]")
    obstacle_ahead: float = Field(0.38, description="Task 1: obstacle centre ahead of start [m]")
    obstacle_offset: tuple[float, float] = Field(
        (0.02, 0.01), description="(left, up) offset of the obstacle from the path [m]"
    )
    obstacle_stand: bool = Field(
        False, description="Task 1: the obstacle stands on a visual-only stand (real R1)"
    )
    cross_ahead: float = Field(0.40, description="Task 2: crossing point ahead of start [m]")
    cross_end: float = Field(
        -0.60,
        description="Task 2: minus the distance the obstacle goes on past the path along its "
        "heading [m] (at cross_angle_deg = 0: its final y)",
    )
    cross_angle_deg: float = Field(
        45.0, ge=0, lt=90,
        description="Task 2: obstacle heading from the −y axis towards −x [deg] (0: straight "
        "across the path; > 0: it approaches diagonally from ahead-left)",
    )  # fmt: skip
    approach_from: float = Field(0.75, description="Task 4: obstacle start ahead of the EE [m]")
    approach_to: float = Field(-0.40, description="Task 4: obstacle end (behind the EE) [m]")
    approach_offset: tuple[float, float] = Field((0.03, 0.02), description="Task 4 (left, up) [m]")
    table_top: float = Field(0.20, gt=0, description="Task 3 table-top height [m]")
    object_ahead: float = Field(0.72, description="Task 3 object centre ahead of start [m]")
    occluder_ahead: float = Field(0.38, description="Task 3 occluding box ahead of start [m]")
    workspace_margin: float = Field(0.02, ge=0, description="Task 3: δ⁻_z = table + margin [m]")


class Scenario(StageConfig):
    """One scenario: a task and one value per task variable."""

    id: str = Field(min_length=1, description="paper number, grid id or custom name")
    task: int = Field(ge=1, le=4)
    background: BackgroundName
    obstacle: ObstacleType = "box"
    color: ColorName = "white"
    speed: SpeedName | None = None
    role: Role = "custom"
    description: str = ""
    geometry: Geometry = Field(default_factory=Geometry)

    @model_validator(mode="after")
    def _check_speed(self) -> Scenario:
        dynamic = self.task in (2, 4)
        if dynamic and self.speed is None:
            msg = f"scenario {self.id!r}: Task {self.task} needs a speed (low, medium or high)"
            raise ValueError(msg)
        if not dynamic and self.speed is not None:
            msg = f"scenario {self.id!r}: Task {self.task} has a static obstacle; remove 'speed'"
            raise ValueError(msg)
        return self

    @property
    def speed_mps(self) -> float | None:
        """Obstacle speed [m/s] (None for static obstacles)."""
        return None if self.speed is None else SPEEDS[self.speed]

    @property
    def variables(self) -> dict[str, Any]:
        """The task variables as a flat dict."""
        return {
            "task": self.task,
            "background": self.background,
            "obstacle": self.obstacle,
            "color": self.color,
            "speed": self.speed,
        }

    def label(self) -> str:
        """Human-readable specification (Appendix B style)."""
        parts = [f"Task {self.task}", self.background.capitalize(), self.color, self.obstacle]
        if self.speed:
            parts.append(f"{self.speed} speed")
        return ", ".join(parts)

    def trial_spec(self, motion: MotionConfig | None = None) -> TrialSpec:
        """Resolve to a :class:`nrtool.sim.loop.TrialSpec` (imports pybullet lazily).

        Args:
            motion: the motion parameters the trial runs with. A Task 2 obstacle is timed to
                cross the path when the baseline arm gets there, and how fast the arm gets
                there depends on them (``paper-real``'s PID gains reach the crossing in 1.95 s,
                ``paper-sim``'s in 3.55 s); None: the defaults.
        """
        # nrtool.sim imports pybullet: kept out of ``import nrtool.experiments`` (cold start)
        from nrtool.sim.loop import TrialSpec
        from nrtool.sim.scenes import ObstacleMotionSpec, ObstacleSpec, SceneSpec, TableSpec

        g = self.geometry
        sx, sy, sz = g.start
        size = g.obstacle_size
        obst = {"shape": self.obstacle, "color": self.color, "size": size}
        lo = (float("-inf"),) * 3
        table = None
        variant: Literal["path", "start"] = "path"
        wait = False
        goal = (sx + g.reach, sy, sz)
        if self.task == 1:
            dy, dz = g.obstacle_offset
            ob = ObstacleSpec(
                **obst, position=(sx + g.obstacle_ahead, sy + dy, sz + dz), stand=g.obstacle_stand
            )
        elif self.task == 2:
            t_cross = _baseline_arrival_s(g.start, goal, g.cross_ahead, motion)
            v = SPEEDS[self.speed or "medium"]
            x = sx + g.cross_ahead
            a = math.radians(g.cross_angle_deg)
            dx, dy = -math.sin(a), -math.cos(a)  # heading in (x, y)
            back, past = v * t_cross, -g.cross_end  # reaches (x, sy) at t_cross, then goes on
            ob = ObstacleSpec(
                **obst,
                position=(x - back * dx, sy - back * dy, sz),
                motion=ObstacleMotionSpec(end=(x + past * dx, sy + past * dy, sz), speed=v),
            )
        elif self.task == 3:
            obj_x = sx + g.object_ahead
            obj = (obj_x, sy, g.table_top + 0.05)
            goal = (obj_x - 0.08, sy, obj[2] + 0.04)
            table = TableSpec(
                top_z=g.table_top,
                x_range=(sx + 0.30, sx + 1.0),
                y_range=(sy - 0.45, sy + 0.45),
                object_position=obj,
                object_size=(0.06, 0.06, 0.10),
            )
            ob = ObstacleSpec(
                **obst, position=(sx + g.occluder_ahead, sy + 0.01, g.table_top + size / 2)
            )
            lo = (float("-inf"), float("-inf"), g.table_top + g.workspace_margin)
        else:
            goal = g.start
            dy, dz = g.approach_offset
            v = SPEEDS[self.speed or "medium"]
            ob = ObstacleSpec(
                **obst,
                position=(sx + g.approach_from, sy + dy, sz + dz),
                motion=ObstacleMotionSpec(end=(sx + g.approach_to, sy + dy, sz + dz), speed=v),
            )
            variant = "start"
            wait = True
        scene = SceneSpec(background=self.background, obstacles=(ob,), table=table)
        return TrialSpec(
            name=f"scenario-{self.id}",
            task=self.task,
            scene=scene,
            start=g.start,
            goal=goal,
            variant=variant,
            wait_for_obstacle=wait,
            workspace_lo=lo,
        )


@functools.lru_cache(maxsize=64)
def _baseline_arrival_s(
    start: tuple[float, float, float],
    goal: tuple[float, float, float],
    ahead: float,
    motion: MotionConfig | None = None,
) -> float:
    """Time at which the offline baseline EE first gets ``ahead`` metres along +x [s]."""
    import numpy as np

    tr = simulate_offline(start, goal, motion)
    progress = tr.y[:, 0] - start[0]
    idx = int(np.argmax(progress >= ahead)) if bool(np.any(progress >= ahead)) else len(tr) - 1
    return float(tr.t[idx])


# -- the paper's Appendix B -------------------------------------------------------------------

_P = tuple[str, int, str, str, str, str | None]
PAPER_SCENARIOS: tuple[_P, ...] = (
    # id, task, background, obstacle, colour, speed ; role by id range below
    ("0", 1, "empty", "cracker_box", "cracker", None),
    ("1", 1, "store", "box", "red", None),
    ("2", 4, "store", "rock", "brick", "medium"),
    ("3", 3, "empty", "box", "brick", None),
    ("4", 1, "office", "buckyball", "red", None),
    ("5", 1, "office", "rock", "yellow_black", None),
    ("6", 1, "empty", "spiky_sphere", "brick", None),
    ("7", 4, "empty", "box", "yellow_black", "medium"),
    ("8", 4, "office", "buckyball", "yellow_black", "high"),
    ("9", 4, "store", "spiky_sphere", "white", "low"),
    ("10", 3, "office", "box", "white", None),
    ("11", 3, "store", "box", "yellow_black", None),
    ("12", 1, "empty", "spiky_sphere", "yellow_black", None),
    ("13", 1, "store", "buckyball", "brick", None),
    ("14", 1, "kitchen", "buckyball", "white", None),
    ("15", 1, "empty", "box", "yellow_black", None),
    ("16", 1, "store", "rock", "yellow_black", None),
    ("17", 2, "office", "buckyball", "red", "high"),
    ("18", 2, "office", "rock", "red", "medium"),
    ("19", 2, "store", "box", "brick", "medium"),
    ("20", 2, "kitchen", "box", "yellow_black", "high"),
    ("21", 2, "empty", "spiky_sphere", "red", "medium"),
    ("22", 3, "empty", "box", "red", None),
    ("23", 3, "empty", "box", "yellow_black", None),
    ("24", 3, "kitchen", "box", "white", None),
    ("25", 3, "kitchen", "box", "red", None),
    ("26", 3, "store", "box", "red", None),
    ("27", 4, "store", "buckyball", "yellow_black", "low"),
    ("28", 4, "store", "buckyball", "red", "high"),
    ("29", 4, "empty", "spiky_sphere", "yellow_black", "medium"),
    ("30", 4, "empty", "box", "yellow_black", "low"),
    ("31", 4, "empty", "buckyball", "brick", "low"),
)


def _paper_role(i: int) -> Role:
    if i == 0:
        return "pre-tuning"
    if i <= 3:
        return "tuning"
    if i <= 11:
        return "validation"
    return "testing"


@functools.lru_cache(maxsize=1)
def paper_scenarios() -> tuple[Scenario, ...]:
    """The paper's scenarios 0–31 (Appendix B) with their roles."""
    out = []
    for sid, task, bg, ob, col, speed in PAPER_SCENARIOS:
        sc = Scenario(
            id=sid,
            task=task,
            background=bg,
            obstacle=ob,
            color=col,
            speed=speed,
            role=_paper_role(int(sid)),
        )
        out.append(sc.model_copy(update={"description": sc.label()}))
    return tuple(out)


#: The paper's real-robot scenarios: id, task, background, obstacle, colour, speed.
REAL_SCENARIOS: tuple[_P, ...] = (
    ("R1", 1, "lab1", "wooden_block", "wood", None),
    ("R2", 2, "lab2", "hand", "skin", "medium"),
    ("R3", 2, "lab2", "metal_bar", "metal", "medium"),
    ("R4", 2, "lab2", "wooden_block", "wood", "medium"),
)


@functools.lru_cache(maxsize=1)
def real_scenarios() -> tuple[Scenario, ...]:
    """The paper's real-robot scenarios R1–R4 (role ``real``), simulated in the lab scenes."""
    out = []
    for sid, task, bg, ob, col, speed in REAL_SCENARIOS:
        geometry = Geometry(obstacle_stand=task == 1)
        sc = Scenario(
            id=sid, task=task, background=bg, obstacle=ob, color=col, speed=speed, role="real",
            geometry=geometry,
        )  # fmt: skip
        out.append(sc.model_copy(update={"description": sc.label()}))
    return tuple(out)


def _grid_id(task: int, bg: str, ob: str, col: str, speed: str | None) -> str:
    base = f"t{task}-{bg}-{ob}-{col}"
    return f"{base}-{speed}" if speed else base


@functools.lru_cache(maxsize=1)
def grid_scenarios() -> tuple[Scenario, ...]:
    """The full task-variable distribution (416 scenarios)."""
    out = []
    speeds = tuple(SPEEDS)
    for task in (1, 2, 3, 4):
        obstacles = ("box",) if task == 3 else OBSTACLE_TYPES
        speed_opts: tuple[str | None, ...] = speeds if task in (2, 4) else (None,)
        for bg, ob, col, sp in itertools.product(
            BACKGROUNDS_BY_TASK[task], obstacles, COLORS, speed_opts
        ):
            sc = Scenario(
                id=_grid_id(task, bg, ob, col, sp),
                task=task,
                background=bg,
                obstacle=ob,
                color=col,
                speed=sp,
                role="grid",
            )
            out.append(sc.model_copy(update={"description": sc.label()}))
    return tuple(out)


def with_obstacles_away(spec: TrialSpec, distance_m: float = 3.0) -> TrialSpec:
    """A trial spec with every obstacle (and its scripted path) moved ``distance_m`` in +x, +y.

    The background check: the camera then sees the scene without the obstacle, so what the SNN
    still receives comes from the background (ego-motion edges) alone.
    """

    def move(p: tuple[float, float, float]) -> tuple[float, float, float]:
        return (p[0] + distance_m, p[1] + distance_m, p[2])

    moved = []
    for ob in spec.scene.obstacles:
        upd: dict[str, Any] = {"position": move(ob.position)}
        if ob.motion is not None:
            upd["motion"] = ob.motion.model_copy(update={"end": move(ob.motion.end)})
        moved.append(ob.model_copy(update=upd))
    scene = spec.scene.model_copy(update={"obstacles": tuple(moved)})
    return spec.model_copy(update={"scene": scene})


def unseen_grid_draw(seed: int, per_task: int) -> tuple[str, ...]:
    """A rule-drawn sample of the grid outside the paper's scenarios 0–31 (``unseen_grid``).

    Rule: for each task 1–4, the grid scenarios whose variables (background, obstacle, colour,
    speed) equal those of none of the paper's scenarios 0–31 are sorted by id, and ``per_task``
    of them are drawn without replacement with ``numpy.random.default_rng(seed)`` (one draw per
    task, in task order). The result is sorted by task, then id. The draw depends only on
    ``seed`` and ``per_task``: a recipe lists its ids and a test checks them against this rule,
    so the set is frozen before it is run.

    Returns:
        Grid ids, ``4 * per_task`` of them.
    """
    import numpy as np

    seen = {(sc.task, sc.background, sc.obstacle, sc.color, sc.speed) for sc in paper_scenarios()}
    rng = np.random.default_rng(seed)
    out: list[str] = []
    for task in (1, 2, 3, 4):
        pool = sorted(
            sc.id
            for sc in grid_scenarios()
            if sc.task == task
            and (sc.task, sc.background, sc.obstacle, sc.color, sc.speed) not in seen
        )
        pick = rng.choice(len(pool), size=per_task, replace=False)
        out.extend(sorted(pool[int(i)] for i in pick))
    return tuple(out)


def task_variables() -> dict[str, Any]:
    """The task-variable table as data (for ``nrtool scenarios``)."""
    return {
        "tasks": {
            "1": "reach a goal behind a static obstacle",
            "2": "reach a goal while a dynamic obstacle crosses the path",
            "3": "reach an object on a table partly occluded by a static obstacle",
            "4": "hold the initial position while an obstacle approaches",
        },
        "backgrounds": {str(k): list(v) for k, v in BACKGROUNDS_BY_TASK.items()},
        "obstacle_types": {
            "1": list(OBSTACLE_TYPES),
            "2": list(OBSTACLE_TYPES),
            "3": ["box"],
            "4": list(OBSTACLE_TYPES),
        },
        "colors": list(COLORS),
        "speeds_mps": dict(SPEEDS),
        "n_grid": len(grid_scenarios()),
    }


def iter_scenarios(kind: Literal["paper", "real", "grid", "all"] = "all") -> Iterator[Scenario]:
    """Paper scenarios 0–31, the real ones R1–R4, grid scenarios, or all (in that order)."""
    if kind in ("paper", "all"):
        yield from paper_scenarios()
    if kind in ("real", "all"):
        yield from real_scenarios()
    if kind in ("grid", "all"):
        yield from grid_scenarios()


def load_scenarios_toml(path: str | Path) -> tuple[Scenario, ...]:
    """Read custom scenarios from ``[[scenario]]`` tables of a TOML file.

    Raises:
        ConfigError: the file is missing/invalid, or a scenario has unknown or bad keys
            (the message names the file, the scenario index and the key).
    """
    p = Path(path)
    data = load_toml(p)
    extra = sorted(set(data) - {"scenario"})
    if extra:
        msg = f"{p}: unknown top-level key(s) {', '.join(extra)}; expected [[scenario]] tables"
        raise ConfigError(msg)
    items = data.get("scenario", [])
    if not isinstance(items, list) or not items:
        msg = f"{p}: expected at least one [[scenario]] table"
        raise ConfigError(msg)
    out = []
    for i, item in enumerate(items):
        try:
            out.append(Scenario.model_validate({"role": "custom", **item}))
        except ValidationError as err:
            parts = []
            for e in err.errors():
                loc = ".".join(str(x) for x in e["loc"]) or "(root)"
                what = "unknown key" if e["type"] == "extra_forbidden" else e["msg"]
                parts.append(f"{loc}: {what}")
            msg = f"{p}: scenario[{i}]: " + "; ".join(parts)
            raise ConfigError(msg) from None
    ids = [s.id for s in out]
    dup = sorted({x for x in ids if ids.count(x) > 1})
    if dup:
        msg = f"{p}: duplicate scenario id(s) {', '.join(dup)}"
        raise ConfigError(msg)
    return tuple(out)


def get_scenario(key: str, extra: tuple[Scenario, ...] = ()) -> Scenario:
    """Look a scenario up by id: paper number ("12"), real ("R1"), grid id or custom.

    Raises:
        ConfigError: unknown id (the message suggests close matches).
    """
    k = key.strip().lower()
    everything = (*extra, *paper_scenarios(), *real_scenarios(), *grid_scenarios())
    for sc in everything:
        if sc.id.lower() == k:
            return sc
    import difflib

    known = {s.id.lower(): s.id for s in everything}  # matched as the lookup is: any case
    close = [known[c] for c in difflib.get_close_matches(k, list(known), n=3, cutoff=0.6)]
    hint = f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    msg = (
        f"--scenario {key!r}: unknown scenario; use a paper id 0-31 or R1-R4, a grid id such as "
        f"'t1-empty-box-red', or a custom id from --scenarios-file.{hint}"
    )
    raise ConfigError(msg)
