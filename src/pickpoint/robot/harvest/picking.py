"""What to pick and how (seed 002 §2.4, §3.4): the picking parameters, the grasp geometry, the
target choice and the force-signal judgement, used by :class:`~.planner.PickPlanner`
(docs/robot.md). Metres, newtons, seconds, degrees; (4, 4) ``T_base_gripper`` poses.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.config_files import check_known_keys, load_config_file
from pickpoint.errors import ConfigError
from pickpoint.rgbd.transforms import check_rigid_transform
from pickpoint.robot.harvest.interfaces import (
    FingerForces,
    PickTarget,
    turn_about_z,
)
from pickpoint.robot.harvest.records import FAILURE_CAUSES

__all__ = [
    "PickConfig",
    "choose_target",
    "grasp_pose",
    "judge_pick",
    "pre_grasp_pose",
    "pull_pose",
    "twist_angle",
]

_POSITIVE = (
    "force_cap_n grip_force_n hold_force_n width_tolerance_m standoff_m move_speed_m_s "
    "approach_speed_m_s pull_speed_m_s retreat_speed_m_s twist_speed_deg_s pregrasp_timeout_s "
    "open_timeout_s approach_timeout_s grip_timeout_s twist_pull_timeout_s cut_timeout_s "
    "retreat_timeout_s min_hold_width_m timeout_grace_s"
).split()


@dataclass(frozen=True)
class PickConfig:
    """Picking parameters; seed 002 §2.4 / §3.4 where it gives them, pickpoint's choice elsewhere
    (docs/robot.md, "Configuration"). Metres, newtons, seconds, degrees.

    Seed: ``grip_margin_m`` 0.01 ("about 1 cm wider than the diameter"), ``force_cap_n`` 10,
    ``twist_deg`` 90 ("a turn of about 90 degrees"), ``pull_m`` 0.075 (the middle of "about
    5-10 cm"), ``attempts`` 2 (§3.4, "the second picking ... with the same positioning
    coordinates"), ``twist_mode`` "simultaneous" ("while pulling"). Ours: the rest.
    """

    grip_margin_m: float = 0.01
    force_cap_n: float = 10.0
    grip_force_n: float = 6.0
    hold_force_n: float = 1.0
    width_tolerance_m: float = 0.006
    min_hold_width_m: float = 0.002
    twist_deg: float = 90.0
    pull_m: float = 0.075
    twist_mode: str = "simultaneous"
    pull_segments: int = 5
    approach_segments: int = 1
    attempts: int = 2
    standoff_m: float = 0.10
    move_speed_m_s: float = 0.25
    approach_speed_m_s: float = 0.05
    pull_speed_m_s: float = 0.05
    retreat_speed_m_s: float = 0.10
    twist_speed_deg_s: float = 90.0
    pregrasp_timeout_s: float = 15.0
    open_timeout_s: float = 3.0
    approach_timeout_s: float = 10.0
    grip_timeout_s: float = 3.0
    twist_pull_timeout_s: float = 10.0
    cut_timeout_s: float = 3.0
    retreat_timeout_s: float = 10.0
    timeout_grace_s: float = 0.5
    release_after_pick: bool = True
    retry_causes: tuple[str, ...] = ("collision", "force_cap", "slip", "not_detached", "timeout")
    halt_causes: tuple[str, ...] = ("obstacle_stop", "sensor_fault")

    def __post_init__(self) -> None:
        for name in _POSITIVE:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0 or v == math.inf:
                raise ConfigError(f"PickConfig.{name} must be a finite number > 0, got {v!r}")
        if not 0.0 <= self.grip_margin_m <= 0.05:
            raise ConfigError(f"PickConfig.grip_margin_m must be in [0, 0.05] m (seed 002 §2.4: "
                              f"0.01), got {self.grip_margin_m!r}")  # fmt: skip
        if not self.hold_force_n < self.grip_force_n <= self.force_cap_n:
            raise ConfigError(
                "PickConfig needs hold_force_n < grip_force_n <= force_cap_n, got "
                f"{self.hold_force_n}, {self.grip_force_n}, {self.force_cap_n} N"
            )
        if not 0.0 <= self.twist_deg <= 180.0:
            raise ConfigError(f"PickConfig.twist_deg must be in [0, 180], got {self.twist_deg!r}")
        if not 0.0 < self.pull_m <= 0.3:
            raise ConfigError(f"PickConfig.pull_m must be in (0, 0.3] m (seed 002 §2.4: 0.05-0.10;"
                              f" centimetres given as metres?), got {self.pull_m!r}")  # fmt: skip
        if self.twist_mode not in ("simultaneous", "sequential"):
            raise ConfigError(f"PickConfig.twist_mode must be 'simultaneous' or 'sequential', "
                              f"got {self.twist_mode!r}")  # fmt: skip
        for name in ("pull_segments", "approach_segments"):
            if not isinstance(getattr(self, name), int) or not 1 <= getattr(self, name) <= 50:
                raise ConfigError(f"PickConfig.{name} must be an int in [1, 50]")
        if self.attempts not in (1, 2):
            raise ConfigError(f"PickConfig.attempts must be 1 or 2 (seed 002 §3.4), got "
                              f"{self.attempts!r}")  # fmt: skip
        for name in ("retry_causes", "halt_causes"):
            bad = [c for c in getattr(self, name) if c not in FAILURE_CAUSES]
            if bad:
                raise ConfigError(f"PickConfig.{name}: unknown causes {bad}; known: "
                                  f"{', '.join(FAILURE_CAUSES)}")  # fmt: skip
        for what, dist, speed, limit in (
            ("approach", self.standoff_m, self.approach_speed_m_s, self.approach_timeout_s),
            ("twist_pull", self.pull_m, self.pull_speed_m_s, self.twist_pull_timeout_s),
            ("retreat", self.standoff_m + self.pull_m, self.retreat_speed_m_s,
             self.retreat_timeout_s),
        ):  # fmt: skip
            if dist / speed > limit:
                raise ConfigError(
                    f"PickConfig: the {what} takes {dist / speed:.1f} s at its speed but its "
                    f"timeout is {limit} s; raise the timeout or the speed"
                )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PickConfig:
        """Build from parsed YAML; unknown keys raise ConfigError naming them."""
        data = check_known_keys(cls, data)
        data = {k: tuple(v) if k.endswith("_causes") else v for k, v in data.items()}
        return cls(**data)

    @classmethod
    def load(cls, path: str | Path) -> PickConfig:
        """Read a YAML (or JSON) file of PickConfig fields; errors name the file."""
        return load_config_file(path, cls.from_dict, "pick config file", "force_cap_n: 10.0")


def grasp_pose(target: PickTarget) -> np.ndarray:
    """(4, 4) ``T_base_gripper`` with the TCP at the target point and z along the approach.

    Gripper x (the closing direction of the fingers) is horizontal, ``up x approach`` with base
    +z up, so that the fingers close across a hanging pedicel rather than along it; for a
    vertical approach x is base +x. y = z x x completes the right-handed frame. Then the frame
    is turned by ``target.roll_deg`` about z and the TCP moved by ``target.grasp_offset_m``
    along the turned y (the clearance planner's choices, default 0).
    """
    z = target.approach_dir_base
    up = np.array([0.0, 0.0, 1.0])
    x = np.cross(up, z)
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0]) - z * z[0]
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = target.point_base_m
    if target.roll_deg:
        T = turn_about_z(T, target.roll_deg)
    T[:3, 3] += target.grasp_offset_m * T[:3, 1]
    return T


def twist_angle(target: PickTarget, config: PickConfig) -> float:
    """The signed wrist turn of the twist and pull: ``config.twist_deg * target.twist_sign``."""
    return float(config.twist_deg) * target.twist_sign


def pre_grasp_pose(target: PickTarget, config: PickConfig | None = None) -> np.ndarray:
    """(4, 4) grasp pose moved back by ``config.standoff_m`` along the approach line.

    Example:
        >>> t = PickTarget(0, "fruit", [0.5, 0.0, 0.3], [1.0, 0.0, 0.0])
        >>> pre_grasp_pose(t)[:3, 3].round(6).tolist(), pre_grasp_pose(t)[:3, 2].tolist()
        ([0.4, 0.0, 0.3], [1.0, 0.0, 0.0])
    """
    config = config or PickConfig()
    T = grasp_pose(target)
    T[:3, 3] -= config.standoff_m * target.approach_dir_base
    return T


def pull_pose(T_grasp: np.ndarray, twist_deg: float, pull_m: float) -> np.ndarray:
    """``T_grasp`` turned by ``twist_deg`` about its z and moved ``pull_m`` back along -z."""
    T = turn_about_z(T_grasp, twist_deg)
    T[:3, 3] -= pull_m * T[:3, 2]
    return T


def choose_target(
    targets: Iterable[PickTarget],
    T_base_camera: np.ndarray | None = None,
    max_occlusion: float = 0.0,
) -> PickTarget | None:
    """The closest fully exposed target (seed 002 §2.4), or None when none is exposed.

    Exposed: ``exposed`` and an occlusion (when known) <= ``max_occlusion``. Closest: to the
    camera centre (``T_base_camera``'s origin), or to the base origin without it. Ties: higher
    score, then lower target_id. Occluded targets wait for re-perception: "most cherry tomatoes
    occluded by others will be exposed once the latter are picked" (§2.4).
    """
    origin = np.zeros(3)
    if T_base_camera is not None:
        origin = check_rigid_transform(T_base_camera, "T_base_camera")[:3, 3]
    ok = [
        t
        for t in targets
        if t.exposed and (math.isnan(t.occlusion) or t.occlusion <= max_occlusion)
    ]
    if not ok:
        return None
    return min(
        ok,
        key=lambda t: (float(np.linalg.norm(t.point_base_m - origin)), -t.score, t.target_id),
    )


def judge_pick(
    readings: Sequence[FingerForces], motion_done: bool, blocked: bool, config: PickConfig
) -> str | None:
    """The force-signal judgement (seed 002 §3.4) of one twist+pull (or cut): None = success.

    ``readings`` are those taken after the grip, during and after the twist/pull (or the cut).
    In this order: ``blocked`` (the pull stopped on contact, or the cut failed) or any reading
    above ``force_cap_n`` (the stem yanked back) -> "not_detached"; any reading with the
    smaller finger force below ``hold_force_n`` -> "slip"; otherwise success when the motion
    completed ("detached = still held after a completed pull"), else "not_detached".
    """
    if blocked or any(r.grip_n > config.force_cap_n + 1e-9 for r in readings):
        return "not_detached"
    if not readings or any(r.hold_n < config.hold_force_n for r in readings):
        return "slip"
    return None if motion_done else "not_detached"
