"""Forward obstacle zones from the AGV's ToF sensor (seed 002 §2.2.1).

:func:`detect_obstacles` finds obstacles in one registered colour + depth frame,
:class:`ObstacleMonitor` turns frames into stop/slow/go with hysteresis and a blind state,
:mod:`~pickpoint.robot.obstacles.aisle_scene` renders synthetic greenhouse-aisle frames with
exact truth, and :func:`evaluate_monitor` scores the monitor on them (docs/obstacles.md).
"""

from pickpoint.robot.obstacles.aisle_scene import (
    AisleObject,
    AisleScene,
    AisleTruth,
    FloorPatch,
    ObjectTruth,
    ToFNoise,
    aisle_sequence,
    box_object,
    cylinder_object,
    person_object,
    render_aisle,
    render_scene,
    sphere_object,
    vine_object,
)
from pickpoint.robot.obstacles.config import ObstacleConfig, SensorMount, tof30_intrinsics
from pickpoint.robot.obstacles.detect import (
    Obstacle,
    ObstacleDetection,
    check_frame,
    detect_obstacles,
    floor_region,
)
from pickpoint.robot.obstacles.evaluate import ObstacleReport, evaluate_monitor
from pickpoint.robot.obstacles.monitor import ObstacleDecision, ObstacleMonitor

__all__ = [
    "AisleObject",
    "AisleScene",
    "AisleTruth",
    "FloorPatch",
    "ObjectTruth",
    "Obstacle",
    "ObstacleConfig",
    "ObstacleDecision",
    "ObstacleDetection",
    "ObstacleMonitor",
    "ObstacleReport",
    "SensorMount",
    "ToFNoise",
    "aisle_sequence",
    "box_object",
    "check_frame",
    "cylinder_object",
    "detect_obstacles",
    "evaluate_monitor",
    "floor_region",
    "person_object",
    "render_aisle",
    "render_scene",
    "sphere_object",
    "tof30_intrinsics",
    "vine_object",
]
