"""The arm / gripper protocol of the harvest loop, and the planner's input (seed 002 §2.4).

Seed 002 §2.4 picks with a cobot that moves the end effector on a straight line, a two-finger
parallel gripper with a force sensor in each finger, a wrist turn of about 90° and a pull. This
module fixes what the planner (:mod:`pickpoint.robot.harvest.planner`) may ask of any arm and
gripper, so that a test double (:mod:`pickpoint.robot.harvest.fake`), a physics simulator and a
real cobot driver are interchangeable. docs/robot.md, "The protocol", is the long form.

Conventions: metres, newtons, seconds, degrees for the wrist turn; poses are (4, 4) rigid
transforms ``T_base_gripper`` (the gripper TCP frame, origin midway between the fingertips, z
pointing out of the gripper along the approach, fingers closing along x) in the arm's base
frame.

What every driver guarantees:

* **Every call returns within its ``timeout_s``** (plus the driver's stop time), stopping the
  motion and reporting ``reason="timeout"``. The planner also times each call on its own clock,
  but it cannot pre-empt a call that never returns.
* **Impossible commands are refused at the boundary, before anything moves**, by raising
  :class:`~pickpoint.errors.ConfigError` with a message naming the value (the ``check_*``
  helpers below): a non-rigid pose, a speed or timeout <= 0, an opening wider than
  ``max_width_m``, a force limit <= 0. A pose outside the workspace is not an error but a state
  of the world: ``move_linear`` returns ``reached=False, reason="outside workspace"``.
* A stop from outside (the obstacle monitor, a protective stop) ends a motion with
  ``reached=False, reason="stopped"``; contact with anything ends it with ``contact=True``.
* Force readings are the normal force on each finger in newtons; a reading the sensor cannot
  give (dropout) has ``valid=False`` and NaN values; a reading at the sensor's range has
  ``saturated=True``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from pickpoint.errors import ConfigError
from pickpoint.rgbd.transforms import check_rigid_transform

__all__ = [
    "TARGET_KINDS",
    "ActionResult",
    "Arm",
    "CuttingGripper",
    "FingerForces",
    "GraspResult",
    "Gripper",
    "MoveResult",
    "PickTarget",
    "check_force",
    "check_pose",
    "check_positive",
    "check_width",
    "turn_about_z",
]

#: ``PickTarget.kind``: a single fruit (seed 002, twist and pull) or a bunch (seed 000, cut).
TARGET_KINDS = ("fruit", "bunch")


def check_positive(value: float, name: str) -> float:
    """``value`` as a finite float > 0, else :class:`ConfigError` naming ``name``."""
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def check_width(width_m: float, max_width_m: float) -> float:
    """An opening in [0, ``max_width_m``] metres, else :class:`ConfigError` (a refusal)."""
    w = float(width_m)
    if not math.isfinite(w) or w < 0.0 or w > max_width_m + 1e-9:
        raise ConfigError(
            f"gripper opening must be in [0, {max_width_m:.4f}] m (the gripper's max_width_m), "
            f"got {width_m!r} m; refused before moving"
        )
    return w


def check_force(max_force_n: float) -> float:
    """A force limit > 0 N, else :class:`ConfigError`."""
    return check_positive(max_force_n, "max_force_n (N)")


def turn_about_z(T: np.ndarray, angle_deg: float) -> np.ndarray:
    """(4, 4) copy of ``T`` turned by ``angle_deg`` about its own z axis (the TCP's approach
    axis), position unchanged: the wrist turn of :meth:`Arm.rotate_wrist` and of the twist."""
    from scipy.spatial.transform import Rotation

    out = np.array(T, dtype=np.float64)
    out[:3, :3] = out[:3, :3] @ Rotation.from_euler("z", float(angle_deg), degrees=True).as_matrix()
    return out


def check_pose(T: np.ndarray, name: str = "T_base_gripper") -> np.ndarray:
    """A (4, 4) rigid transform in metres (:func:`check_rigid_transform`), else CalibrationError."""
    return check_rigid_transform(T, name)


@dataclass(frozen=True)
class MoveResult:
    """How an arm motion ended.

    Attributes:
        reached: the commanded pose (or turn) was reached within tolerance.
        contact: the motion stopped on contact (collision, or a pull held back).
        pose: (4, 4) ``T_base_gripper`` where the motion ended.
        duration_s: time the motion took, seconds (simulated time in a simulator).
        reason: "" when reached, else "timeout", "stopped", "contact", "outside workspace" or a
            driver's own text.
    """

    reached: bool
    contact: bool
    pose: np.ndarray = field(repr=False)
    duration_s: float
    reason: str = ""


@dataclass(frozen=True)
class ActionResult:
    """How a gripper opening or a cut ended: ``done`` within the timeout, its duration (s) and
    a reason ("" when done, else "timeout" or the driver's text)."""

    done: bool
    duration_s: float
    reason: str = ""


@dataclass(frozen=True)
class GraspResult:
    """How a force-limited close ended.

    Attributes:
        width_m: finger opening at the end, metres.
        force_n: grip force at the end, newtons (NaN: no valid reading).
        holding: the gripper's own judgement that an object is between the fingers.
        saturated: the force sensor read its full range (the reading is a lower bound).
        duration_s: time the close took, seconds.
        reason: "" or "timeout" / the driver's text.
    """

    width_m: float
    force_n: float
    holding: bool
    saturated: bool
    duration_s: float = 0.0
    reason: str = ""


@dataclass(frozen=True)
class FingerForces:
    """One reading of the two finger force sensors (seed 002 §2.1.1), newtons.

    ``valid=False`` (dropout) comes with NaN values. :attr:`grip_n`, the larger finger force, is
    what the 10 N cap of seed 002 §2.4 bounds; :attr:`hold_n`, the smaller one, is what says
    that both fingers still touch the fruit.
    """

    left_n: float
    right_n: float
    valid: bool = True
    saturated: bool = False

    @property
    def grip_n(self) -> float:
        return max(self.left_n, self.right_n) if self.valid else math.nan

    @property
    def hold_n(self) -> float:
        return min(self.left_n, self.right_n) if self.valid else math.nan


@runtime_checkable
class Arm(Protocol):
    """A cobot arm moving the gripper TCP in straight lines (seed 002 §2.4)."""

    def pose(self) -> np.ndarray:
        """The current (4, 4) ``T_base_gripper``."""
        ...

    def move_linear(
        self, T_base_gripper_target: np.ndarray, speed_m_s: float, timeout_s: float
    ) -> MoveResult:
        """Move the TCP on a straight line to ``T_base_gripper_target`` at ``speed_m_s``,
        interpolating orientation (slerp) over the same time; a pure rotation uses the
        driver's default rotation speed. Returns within ``timeout_s``."""
        ...

    def rotate_wrist(self, angle_deg: float, speed_deg_s: float, timeout_s: float) -> MoveResult:
        """Turn the gripper by ``angle_deg`` about its own z axis (the approach axis), the TCP
        position held. Positive is counter-clockwise seen from behind the gripper."""
        ...

    def workspace_contains(self, T_base_gripper: np.ndarray) -> bool:
        """Whether the arm can reach this pose (position and orientation)."""
        ...


@runtime_checkable
class Gripper(Protocol):
    """A two-finger parallel gripper with a force sensor per finger (seed 002 §2.1.1)."""

    @property
    def max_width_m(self) -> float:
        """The widest opening, metres."""
        ...

    def open(self, width_m: float, timeout_s: float) -> ActionResult:
        """Move the fingers to ``width_m`` (releasing whatever they hold)."""
        ...

    def close(self, max_force_n: float, timeout_s: float) -> GraspResult:
        """Close until the grip force reaches ``max_force_n`` or the fingers meet; the force
        never exceeds ``max_force_n`` by the gripper's own doing."""
        ...

    def forces(self) -> FingerForces:
        """One reading of the finger force sensors."""
        ...


@runtime_checkable
class CuttingGripper(Gripper, Protocol):
    """A gripper with a blade that holds a peduncle and cuts it (seed 000's bunch end effector)."""

    def cut(self, timeout_s: float) -> ActionResult:
        """Cut whatever is between the blades, keeping the grip."""
        ...


@dataclass(frozen=True)
class PickTarget:
    """One target handed to the planner: plain numbers, no perception types.

    Attributes:
        target_id: index of the target in its perception result (stable across attempts).
        kind: "fruit" (seed 002: grip, twist, pull) or "bunch" (seed 000: hold the peduncle at
            the picking point and cut).
        point_base_m: (3,) the grasp point (fruit centre, or the bunch's cutting point) in the
            robot base frame, metres.
        approach_dir_base: (3,) unit vector in the base frame from the camera towards the
            target: the straight-line approach of seed 002 §2.4.
        diameter_m: fruit diameter, metres; NaN when unknown (bunches: the peduncle).
        exposed: the target is fully exposed in the view (seed 002 §2.4 picks "the closest and
            fully exposed" fruit; ones occluded by leaves are ignored).
        occlusion: occluded fraction of the target in [0, 1]; NaN when unknown.
        score: detection confidence in [0, 1] (ties in the target choice).
        roll_deg: turn of the finger-closing axis about the approach axis from the default
            horizontal closing of :func:`~pickpoint.robot.harvest.picking.grasp_pose`, degrees
            in [-180, 180]; chosen by :func:`~pickpoint.robot.harvest.clearance.plan_approach`
            so that the fingers pass between neighbouring fruits and leaves (0: the seed's
            straight approach, nothing chosen).
        grasp_offset_m: shift of the TCP along the gripper's y axis (after the roll), metres in
            [-0.02, 0.02]: the pads then cover the fruit a little off its centre, e.g. below a
            stalk that hangs close above it (the clearance planner's choice, default 0).
        twist_sign: +1 or -1, the sense of the wrist turn of the twist and pull (seed 002
            §2.4 gives the angle, about 90°, not the sense).

    Mapping from ``pickpoint.pipeline.result.HarvestResult`` (done by a later integration layer,
    never imported here): ``target_id = i``; ``kind = "bunch"`` for bunch methods (starbl, scm:
    primary point ``cut`` / ``branch``) else ``"fruit"``; ``point_base_m =
    r.xyz_base[i]``; ``approach_dir_base`` from :meth:`from_camera` with the result's
    ``T_base_camera``; ``diameter_m = r.attributes["diameter_m"][i]`` or NaN;
    ``exposed = r.pickable[i]``; ``score = r.confidence[i]``; the order of ``harvest`` is
    ``r.harvest_sequence``. docs/robot.md has the table.

    Example:
        >>> t = PickTarget.from_camera(0, "fruit", [0.5, 0.0, 0.3], np.eye(4), diameter_m=0.025)
        >>> t.approach_dir_base.round(3).tolist()
        [0.857, 0.0, 0.514]
    """

    target_id: int
    kind: str
    point_base_m: np.ndarray
    approach_dir_base: np.ndarray
    diameter_m: float = math.nan
    exposed: bool = True
    occlusion: float = math.nan
    score: float = 1.0
    roll_deg: float = 0.0
    twist_sign: int = 1
    grasp_offset_m: float = 0.0

    def __post_init__(self) -> None:
        where = f"PickTarget {self.target_id!r}"
        if isinstance(self.target_id, bool) or not isinstance(self.target_id, int | np.integer):
            raise ConfigError(f"{where}: target_id must be an integer")
        if self.kind not in TARGET_KINDS:
            raise ConfigError(f"{where}: kind must be one of {TARGET_KINDS}, got {self.kind!r}")
        p = np.asarray(self.point_base_m, dtype=np.float64)
        a = np.asarray(self.approach_dir_base, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ConfigError(f"{where}: point_base_m must be 3 finite metres, got {p.tolist()}")
        if a.shape != (3,) or not np.all(np.isfinite(a)) or abs(np.linalg.norm(a) - 1) > 1e-6:
            raise ConfigError(
                f"{where}: approach_dir_base must be a unit 3-vector, got {a.tolist()} "
                "(use PickTarget.from_camera to compute it)"
            )
        d = float(self.diameter_m)
        if not (math.isnan(d) or 0.0 < d < 1.0):
            raise ConfigError(f"{where}: diameter_m must be in (0, 1) m or NaN, got {d!r}")
        occ = float(self.occlusion)
        if not (math.isnan(occ) or 0.0 <= occ <= 1.0):
            raise ConfigError(f"{where}: occlusion must be in [0, 1] or NaN, got {occ!r}")
        roll = float(self.roll_deg)
        if not (math.isfinite(roll) and -180.0 <= roll <= 180.0):
            raise ConfigError(f"{where}: roll_deg must be in [-180, 180] degrees, got {roll!r}")
        if isinstance(self.twist_sign, bool) or self.twist_sign not in (1, -1):
            raise ConfigError(f"{where}: twist_sign must be +1 or -1, got {self.twist_sign!r}")
        off = float(self.grasp_offset_m)
        if not (math.isfinite(off) and abs(off) <= 0.02):
            raise ConfigError(f"{where}: grasp_offset_m must be in [-0.02, 0.02] m, got {off!r}")
        object.__setattr__(self, "grasp_offset_m", off)
        object.__setattr__(self, "roll_deg", roll)
        object.__setattr__(self, "twist_sign", int(self.twist_sign))
        object.__setattr__(self, "point_base_m", p)
        object.__setattr__(self, "approach_dir_base", a)
        object.__setattr__(self, "diameter_m", d)
        object.__setattr__(self, "occlusion", occ)
        object.__setattr__(self, "exposed", bool(self.exposed))

    @classmethod
    def from_camera(
        cls, target_id: int, kind: str, point_base_m, T_base_camera: np.ndarray, **kwargs
    ) -> PickTarget:
        """A target whose approach runs from the camera centre (``T_base_camera``'s origin) to
        the point; raises ConfigError when the point is at the camera."""
        T = check_rigid_transform(T_base_camera, "T_base_camera")
        p = np.asarray(point_base_m, dtype=np.float64)
        v = p - T[:3, 3]
        n = float(np.linalg.norm(v))
        if not n > 1e-6:
            raise ConfigError(f"target {target_id}: point {p.tolist()} is at the camera centre")
        return cls(target_id, kind, p, v / n, **kwargs)
