"""Kinematic test doubles of the arm and gripper protocol: scripted, exact, no physics.

:class:`KinematicArm` and :class:`KinematicGripper` implement
:mod:`pickpoint.robot.harvest.interfaces` for tests and dry runs of the planner of seed 002 §2.4.
**They are not a simulator**: poses are reached exactly on straight lines, there are no
dynamics, contacts or friction, and each fruit (:class:`FakeFruit`) follows a scripted rule -
it detaches when it has been twisted by ``detach_twist_deg`` and pulled until the stem tension
``stem_stiffness_n_m * pull`` reaches ``detach_force_n``; otherwise the pull stalls when the
tension reaches ``stall_force_n`` (a cobot's protective stop); it slips out of the fingers at
``slip_at_pull_m`` on scripted attempts or with ``slip_probability`` (drawn from a
``numpy.random.Generator`` seeded by ``seed``: same seed, same run). A physics simulation
(MuJoCo) will implement the same protocol separately.

Scripted sensor faults: from the ``fault_from_read``-th force reading on (1-based, counting the
reading inside ``close()`` and every ``forces()``), the finger sensors ``"saturate"`` (read
``sensor_range_n``) or ``"dropout"`` (invalid, NaN). Scripted stalls: the ``move_linear`` calls
numbered in ``stall_on_moves`` never arrive and return ``reason="timeout"`` after ``timeout_s``.

Durations are simulated seconds (distance / speed), never wall time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from pickpoint.errors import ConfigError
from pickpoint.robot.harvest.interfaces import (
    ActionResult,
    FingerForces,
    GraspResult,
    MoveResult,
    check_force,
    check_pose,
    check_positive,
    check_width,
    turn_about_z,
)

__all__ = [
    "BoxWorkspace",
    "FakeFruit",
    "KinematicArm",
    "KinematicCuttingGripper",
    "KinematicGripper",
    "SphereWorkspace",
]

#: A leaf in front of a ``blocked_by_leaf`` fruit stops the approach this far (m) from its skin.
LEAF_GAP_M = 0.02


@dataclass(frozen=True)
class SphereWorkspace:
    """Reachable TCP positions: a ball of ``radius_m`` about ``center_m`` (base frame)."""

    center_m: tuple[float, float, float] = (0.0, 0.0, 0.3)
    radius_m: float = 0.85

    def contains(self, p: np.ndarray) -> bool:
        return bool(np.linalg.norm(np.asarray(p) - np.asarray(self.center_m)) <= self.radius_m)


@dataclass(frozen=True)
class BoxWorkspace:
    """Reachable TCP positions: the axis-aligned box ``lo_m`` <= p <= ``hi_m``."""

    lo_m: tuple[float, float, float]
    hi_m: tuple[float, float, float]

    def contains(self, p: np.ndarray) -> bool:
        p = np.asarray(p)
        return bool(np.all(p >= np.asarray(self.lo_m)) and np.all(p <= np.asarray(self.hi_m)))


@dataclass
class FakeFruit:
    """A scripted fruit (or a bunch's peduncle) at ``point_base_m``; see the module docstring.

    ``blocked_by_leaf``: the approach stops on contact :data:`LEAF_GAP_M` before the skin.
    ``leaf_in_grip``: the fingers close on a leaf: force limit at 2 mm, not holding.
    ``spike_force_n``: finger reading when a pull stalls (None: the grip force stays).
    State (changed by the fakes): ``attached``, ``grips`` (closes on it), ``picked``.
    """

    point_base_m: tuple[float, float, float]
    diameter_m: float = 0.025
    detach_twist_deg: float = 45.0
    detach_force_n: float = 3.0
    stem_stiffness_n_m: float = 100.0
    stall_force_n: float = 8.0
    slip_probability: float = 0.0
    slip_on_attempts: tuple[int, ...] = ()
    slip_at_pull_m: float = 0.02
    blocked_by_leaf: bool = False
    leaf_in_grip: bool = False
    spike_force_n: float | None = None
    squeeze_n_m: float = 5000.0
    attached: bool = True
    grips: int = 0
    picked: bool = False
    slip_now: bool = field(default=False, repr=False)

    @property
    def point(self) -> np.ndarray:
        return np.asarray(self.point_base_m, dtype=np.float64)


def _rotvec(R: np.ndarray) -> np.ndarray:
    """Axis * angle (rad) of a rotation matrix."""
    return Rotation.from_matrix(R).as_rotvec()


class KinematicArm:
    """A test double of :class:`~pickpoint.robot.harvest.interfaces.Arm` (not a simulator).

    Args:
        fruits: the scripted fruits it may touch.
        workspace: a :class:`SphereWorkspace` (default: 0.85 m about (0, 0, 0.3)) or
            :class:`BoxWorkspace`.
        start_pose: (4, 4) initial ``T_base_gripper`` (default: identity rotation at
            (0.2, 0, 0.3)).
        seed: seeds the slip draws.
        stall_on_moves: 1-based numbers of ``move_linear`` calls that never arrive.
        rotation_speed_deg_s: wrist speed of a move_linear with a rotation.

    Attributes:
        moves: ``move_linear`` / ``rotate_wrist`` calls so far; commands: their log.
        held: the fruit between the fingers, or None.
    """

    def __init__(
        self,
        fruits: list[FakeFruit] | tuple[FakeFruit, ...] = (),
        workspace: SphereWorkspace | BoxWorkspace | None = None,
        start_pose: np.ndarray | None = None,
        seed: int = 0,
        stall_on_moves: tuple[int, ...] = (),
        rotation_speed_deg_s: float = 90.0,
    ) -> None:
        self.fruits = list(fruits)
        self.workspace = workspace or SphereWorkspace()
        if start_pose is None:
            start_pose = np.eye(4)
            start_pose[:3, 3] = (0.2, 0.0, 0.3)
        self._pose = check_pose(start_pose, "start_pose").copy()
        self.rng = np.random.default_rng(seed)
        self.stall_on_moves = tuple(stall_on_moves)
        self.rotation_speed_deg_s = check_positive(rotation_speed_deg_s, "rotation_speed_deg_s")
        self.moves = 0
        self.commands: list[tuple[str, tuple[float, ...]]] = []
        self.held: FakeFruit | None = None
        self.grip_pose: np.ndarray | None = None
        self.spike_n: float | None = None
        self.slipped = False

    def pose(self) -> np.ndarray:
        return self._pose.copy()

    def workspace_contains(self, T_base_gripper: np.ndarray) -> bool:
        return self.workspace.contains(check_pose(T_base_gripper)[:3, 3])

    def rotate_wrist(self, angle_deg: float, speed_deg_s: float, timeout_s: float) -> MoveResult:
        speed = check_positive(speed_deg_s, "speed_deg_s")
        T = turn_about_z(self._pose, angle_deg)
        return self._motion(T, abs(float(angle_deg)) / speed, timeout_s, "rotate_wrist")

    def move_linear(
        self, T_base_gripper_target: np.ndarray, speed_m_s: float, timeout_s: float
    ) -> MoveResult:
        T = check_pose(T_base_gripper_target, "T_base_gripper_target")
        speed = check_positive(speed_m_s, "speed_m_s")
        dist = float(np.linalg.norm(T[:3, 3] - self._pose[:3, 3]))
        angle = math.degrees(np.linalg.norm(_rotvec(self._pose[:3, :3].T @ T[:3, :3])))
        duration = max(dist / speed, angle / self.rotation_speed_deg_s)
        return self._motion(T, duration, timeout_s, "move_linear")

    def _motion(self, T: np.ndarray, duration: float, timeout_s: float, name: str) -> MoveResult:
        timeout = check_positive(timeout_s, "timeout_s")
        self.moves += 1
        self.commands.append((name, tuple(T[:3, 3].round(6))))
        if not self.workspace.contains(T[:3, 3]):
            return MoveResult(False, False, self.pose(), 0.0, "outside workspace")
        if self.moves in self.stall_on_moves:
            return MoveResult(False, False, self.pose(), timeout, "timeout")
        p0, R0 = self._pose[:3, 3].copy(), self._pose[:3, :3].copy()
        w = _rotvec(R0.T @ T[:3, :3])
        s_max = 1.0 if duration <= timeout else timeout / duration
        steps = max(2, int(math.ceil(200 * s_max)))
        for i in range(1, steps + 1):
            s = s_max * i / steps
            P = np.eye(4)
            P[:3, :3], P[:3, 3] = (
                R0 @ Rotation.from_rotvec(w * s).as_matrix(),
                p0 + (T[:3, 3] - p0) * s,
            )
            if self._blocked(P):
                return MoveResult(False, True, self.pose(), duration * s, "contact")
            self._pose = P
        if s_max < 1.0:
            return MoveResult(False, False, self.pose(), timeout, "timeout")
        self._pose = T.copy()
        return MoveResult(True, False, self.pose(), duration, "")

    def _blocked(self, P: np.ndarray) -> bool:
        """Apply the fruit rules at pose ``P``; True when the motion must stop there."""
        f = self.held
        if f is None:
            return any(
                g.blocked_by_leaf and g.attached and not g.picked
                and np.linalg.norm(P[:3, 3] - g.point) < g.diameter_m / 2 + LEAF_GAP_M
                for g in self.fruits
            )  # fmt: skip
        if not f.attached:
            return False
        pull = float(np.linalg.norm(P[:3, 3] - f.point))
        assert self.grip_pose is not None
        twist = math.degrees(np.linalg.norm(_rotvec(self.grip_pose[:3, :3].T @ P[:3, :3])))
        tension = f.stem_stiffness_n_m * pull
        if f.slip_now and pull >= f.slip_at_pull_m:
            self.held, self.slipped = None, True  # the fruit stays on its stem
            return False
        if twist >= f.detach_twist_deg - 1e-9 and tension >= f.detach_force_n:
            f.attached = False
            return False
        if tension >= f.stall_force_n:
            self.spike_n = f.spike_force_n
            return True
        return False


class KinematicGripper:
    """A test double of :class:`~pickpoint.robot.harvest.interfaces.Gripper` (not a simulator).

    Args:
        arm: the :class:`KinematicArm` it is mounted on (it finds fruits through it).
        max_width_m: widest opening (default 0.06 m, ours).
        finger_speed_m_s: opening / closing speed.
        sensor_range_n: what a saturated sensor reads.
        fault_from_read: 1-based force reading from which the sensors fail (None: never).
        fault: "saturate" or "dropout".
        grip_tolerance_m: how far the TCP may be from a fruit's centre for a grip.

    Attributes:
        width_m, force_n, reads, commands (the log of its calls).
    """

    def __init__(
        self,
        arm: KinematicArm,
        max_width_m: float = 0.06,
        finger_speed_m_s: float = 0.05,
        sensor_range_n: float = 20.0,
        fault_from_read: int | None = None,
        fault: str = "saturate",
        grip_tolerance_m: float = 0.005,
    ) -> None:
        if fault not in ("saturate", "dropout"):
            raise ConfigError(f"fault must be 'saturate' or 'dropout', got {fault!r}")
        self.arm = arm
        self._max = check_positive(max_width_m, "max_width_m")
        self.finger_speed_m_s = check_positive(finger_speed_m_s, "finger_speed_m_s")
        self.sensor_range_n = check_positive(sensor_range_n, "sensor_range_n")
        self.fault_from_read, self.fault = fault_from_read, fault
        self.grip_tolerance_m = grip_tolerance_m
        self.width_m, self.force_n, self.reads = self._max, 0.0, 0
        self.commands: list[tuple[str, float]] = []

    @property
    def max_width_m(self) -> float:
        return self._max

    def _release(self) -> None:
        if self.arm.held is not None:
            self.arm.held.picked = not self.arm.held.attached
        self.arm.held, self.arm.spike_n, self.force_n = None, None, 0.0

    def _sample(self) -> tuple[float, bool, bool]:
        """(force, valid, saturated) of the next reading, with the scripted faults."""
        self.reads += 1
        if self.arm.slipped:  # the fruit slid out: the fingers close on nothing
            self.force_n, self.width_m, self.arm.slipped = 0.0, 0.0, False
        force = self.arm.spike_n if self.arm.spike_n is not None else self.force_n
        if self.fault_from_read is not None and self.reads >= self.fault_from_read:
            if self.fault == "saturate":
                return self.sensor_range_n, True, True
            return math.nan, False, False
        return min(force, self.sensor_range_n), True, force >= self.sensor_range_n

    def open(self, width_m: float, timeout_s: float) -> ActionResult:
        w = check_width(width_m, self._max)
        timeout = check_positive(timeout_s, "timeout_s")
        self.commands.append(("open", w))
        duration = abs(w - self.width_m) / self.finger_speed_m_s
        self._release()
        if duration > timeout:
            self.width_m += (w - self.width_m) * timeout / duration
            return ActionResult(False, timeout, "timeout")
        self.width_m = w
        return ActionResult(True, duration, "")

    def close(self, max_force_n: float, timeout_s: float) -> GraspResult:
        limit = check_force(max_force_n)
        check_positive(timeout_s, "timeout_s")
        self.commands.append(("close", limit))
        tcp = self.arm.pose()[:3, 3]
        fruit = next(
            (f for f in self.arm.fruits if not f.picked and f.diameter_m <= self.width_m
             and np.linalg.norm(tcp - f.point) <= self.grip_tolerance_m),
            None,
        )  # fmt: skip
        start = self.width_m
        if fruit is not None and fruit.leaf_in_grip:
            self.width_m, self.force_n, holding = 0.002, limit, False
        elif fruit is not None:
            self.width_m = fruit.diameter_m - limit / fruit.squeeze_n_m
            self.force_n, holding = limit, True
            fruit.grips += 1
            draw = self.arm.rng.random()
            fruit.slip_now = fruit.grips in fruit.slip_on_attempts or draw < fruit.slip_probability
            self.arm.held, self.arm.grip_pose = fruit, self.arm.pose()
        else:
            self.width_m, self.force_n, holding = 0.0, 0.0, False
        force, valid, saturated = self._sample()
        duration = abs(start - self.width_m) / self.finger_speed_m_s
        return GraspResult(self.width_m, force if valid else math.nan, holding, saturated,
                           duration)  # fmt: skip

    def forces(self) -> FingerForces:
        force, valid, saturated = self._sample()
        if not valid:
            return FingerForces(math.nan, math.nan, False, False)
        return FingerForces(force, force, True, saturated)


class KinematicCuttingGripper(KinematicGripper):
    """:class:`KinematicGripper` with a blade (seed 000's bunch end effector): ``cut()`` frees
    the held peduncle; ``cut_fails=True`` scripts a jammed blade. ``cuts`` counts the calls."""

    def __init__(self, arm: KinematicArm, cut_fails: bool = False, **kwargs) -> None:
        super().__init__(arm, **kwargs)
        self.cut_fails, self.cuts = cut_fails, 0

    def cut(self, timeout_s: float) -> ActionResult:
        check_positive(timeout_s, "timeout_s")
        self.cuts += 1
        self.commands.append(("cut", 0.0))
        if self.cut_fails:
            return ActionResult(False, min(0.5, timeout_s), "blade jammed")
        if self.arm.held is not None:
            self.arm.held.attached = False
        return ActionResult(True, min(0.5, timeout_s), "")
