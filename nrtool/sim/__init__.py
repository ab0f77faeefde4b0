"""pybullet simulation of the paper's Kinova Gen3 experiments (``simulation.md``).

The only package that imports pybullet at module level.
"""

from nrtool.sim.assets import AssetCache, default_cache_dir
from nrtool.sim.camera import CameraConfig, WristCamera
from nrtool.sim.collisions import OverlapCounter, pair_overlaps
from nrtool.sim.gen3_model import gen3_urdf
from nrtool.sim.loop import LoopConfig, TrialResult, TrialSpec, run_trial
from nrtool.sim.robot import ArmConfig, Gen3
from nrtool.sim.scenes import (
    BACKGROUNDS,
    ObstacleMotionSpec,
    ObstacleSpec,
    SceneBuilder,
    SceneSpec,
    TableSpec,
)
from nrtool.sim.stepper import STAGES
from nrtool.sim.world import World

__all__ = [
    "BACKGROUNDS",
    "STAGES",
    "ArmConfig",
    "AssetCache",
    "CameraConfig",
    "Gen3",
    "LoopConfig",
    "ObstacleMotionSpec",
    "ObstacleSpec",
    "OverlapCounter",
    "SceneBuilder",
    "SceneSpec",
    "TableSpec",
    "TrialResult",
    "TrialSpec",
    "World",
    "WristCamera",
    "default_cache_dir",
    "gen3_urdf",
    "pair_overlaps",
    "run_trial",
]
