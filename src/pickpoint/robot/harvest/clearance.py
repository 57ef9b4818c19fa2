"""A collision-free approach from the depth image: which wrist roll and twist sense to use.

Seed 002 §2.4 approaches "the closest and fully exposed" fruit on a straight line with the
fingers open to its diameter + 1 cm, and retries "with the same positioning coordinates". In a
truss the neighbours of a ripe fruit hang 0-1 cm from it, so fingers that always close
horizontally hit a neighbour on about one pick in five (docs/robot.md, "Approach clearance"),
and the same-coordinates retry repeats the hit. The seed leaves free two things that decide
whether the fingers pass: the roll of the finger-closing axis about the approach line, and the
sense of the 90° twist. This module chooses them from what the camera sees, the way a planner
on the real robot can: the depth image as a point cloud in the base frame.

* :func:`obstacle_points`: the cloud near the target's approach corridor, voxel-thinned, with
  the target fruit's own surface removed (points within ``diameter / 2 + target_margin_m`` of
  its centre).
* :func:`swept_poses`: the gripper's motion of one attempt as sampled TCP poses with their
  finger opening - the approach from the pre-grasp pose (open), the grip (closed on the
  diameter), the twist and pull, the start of the retreat - exactly the poses
  :class:`~pickpoint.robot.harvest.planner.PickPlanner` commands.
* :func:`clearance`: the smallest distance from an obstacle point to the pads and palm over
  those poses (boxes of :class:`~pickpoint.robot.harvest.geometry.GripperGeometry`); negative
  when a point is inside.
* :func:`plan_approach`: the (roll, twist sense, grasp offset) with the largest *margin* over a
  grid (ties within 1 mm: the smallest offset, then the smallest roll, then the positive
  sense), as an :class:`ApproachPlan`.
  Points on a known neighbouring fruit (``neighbours``: the other detected fruits, centre and
  radius) may be entered by up to ``push_m`` - the finger pushes a fruit that hangs on its
  pedicel aside - while every other point (stems, stalks, leaves, what was not recognised) must
  stay ``rigid_margin_m`` away: ``margin = min(rigid clearance - rigid_margin_m, fruit clearance
  + push_m)``, and an approach passes when its margin is >= 0.

Only what the camera sees is avoided: whatever hides behind the target or its neighbours is not
in the cloud (a limit of one view, as on the robot). Our method, not the seed's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from pickpoint.errors import ConfigError
from pickpoint.robot.harvest.geometry import DEFAULT_GRIPPER, GripperGeometry
from pickpoint.robot.harvest.interfaces import PickTarget
from pickpoint.robot.harvest.picking import (
    PickConfig,
    grasp_pose,
    pre_grasp_pose,
    pull_pose,
    twist_angle,
)

__all__ = [
    "DEFAULT_ROLLS_DEG",
    "ApproachPlan",
    "clearance",
    "obstacle_points",
    "plan_approach",
    "swept_poses",
]

#: Rolls tried by :func:`plan_approach`, degrees: 15° steps over half a turn (the two pads are
#: alike, so roll and roll + 180° sweep the same volume).
DEFAULT_ROLLS_DEG = tuple(float(r) for r in range(-75, 91, 15))
#: Grasp offsets tried along the gripper's y axis, metres: the pads (20 mm wide) keep the
#: fruit's equator between them up to about 8 mm off centre.
DEFAULT_OFFSETS_M = (0.0, -0.005, 0.005, -0.009, 0.009)
#: Sample spacing along the approach's last stand-off and the pull, metres; before it (free
#: space in front of the plant, seen by the camera) every 1 cm - less than the palm's 12 mm
#: thickness, so no point can pass between two samples of the palm.
_STEP_M, _FAR_STEP_M = 0.005, 0.01


@dataclass(frozen=True)
class ApproachPlan:
    """The chosen approach of one target.

    Attributes:
        target: the target with ``roll_deg`` and ``twist_sign`` set.
        margin_m: the approach's margin (module docstring), metres; >= 0 passes, ``inf`` when
            nothing was seen near the corridor.
        rigid_clearance_m: smallest distance from a point not on a known fruit to the swept
            gripper, metres (negative: a point inside).
        fruit_clearance_m: the same for points on the known neighbouring fruits.
        points: obstacle points considered.
        alternative: the best other passing approach (margin >= 0) whose roll differs by at
            least 30° or whose offset by at least 4 mm - a different way between the same
            neighbours for a second attempt - or None.
        tried: ``(roll_deg, twist_sign, grasp_offset_m, margin_m)`` of every candidate, in
            grid order.
    """

    target: PickTarget
    margin_m: float
    rigid_clearance_m: float
    fruit_clearance_m: float
    points: int
    alternative: PickTarget | None
    tried: tuple[tuple[float, int, float, float], ...]


def _check_points(points_base: np.ndarray) -> np.ndarray:
    p = np.asarray(points_base, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ConfigError(f"obstacle points must be (N, 3) metres, got shape {p.shape}")
    return p[np.all(np.isfinite(p), axis=1)]


def _target_radius(target: PickTarget) -> float:
    return 0.015 if math.isnan(target.diameter_m) else target.diameter_m / 2


def obstacle_points(
    points_base: np.ndarray,
    target: PickTarget,
    config: PickConfig | None = None,
    geometry: GripperGeometry = DEFAULT_GRIPPER,
    voxel_m: float = 0.003,
    target_margin_m: float = 0.004,
    start_back_m: float | None = None,
) -> np.ndarray:
    """The points of ``points_base`` (N, 3) that may meet the gripper on ``target``: inside a
    cylinder about the approach line (radius: the gripper's reach from the axis + 2 cm; from
    behind the start of the approach to 3 cm past the target), minus the target's own surface,
    thinned to one point per ``voxel_m`` cube. (M, 3) metres, base frame."""
    config = config or PickConfig()
    p = _check_points(points_base)
    a = target.approach_dir_base
    rel = p - target.point_base_m
    along = rel @ a
    radial = np.linalg.norm(rel - along[:, None] * a, axis=1)
    reach = math.hypot(max(geometry.palm_half_m[0], geometry.max_width_m / 2 + 2 *
                           geometry.pad_half_m[0]), geometry.palm_half_m[1]) + 0.02  # fmt: skip
    start = max(config.standoff_m, start_back_m or 0.0)
    back = start + config.pull_m + abs(geometry.palm_z_m) + geometry.palm_half_m[2]
    keep = (radial <= reach) & (along >= -back) & (along <= 0.03)
    keep &= np.linalg.norm(rel, axis=1) > _target_radius(target) + target_margin_m
    p = p[keep]
    if len(p) == 0 or voxel_m <= 0:
        return p
    _, first = np.unique(np.floor(p / voxel_m).astype(np.int64), axis=0, return_index=True)
    return p[np.sort(first)]


def swept_poses(
    target: PickTarget, config: PickConfig | None = None, start_back_m: float | None = None
) -> list[tuple[np.ndarray, float]]:
    """The TCP poses of one attempt on ``target`` (its ``roll_deg`` and ``twist_sign``
    included) as ``(T_base_gripper (4, 4), finger opening m)``, in motion order. The approach
    starts at the pre-grasp pose, or ``start_back_m`` back along the approach line when that is
    farther (e.g. from the viewing pose of an eye-in-hand camera: the arm then moves along the
    line of sight, space the camera has seen)."""
    config = config or PickConfig()
    T_pre, T_grasp = pre_grasp_pose(target, config), grasp_pose(target)
    if start_back_m is not None and start_back_m > config.standoff_m:
        T_pre = T_grasp.copy()
        T_pre[:3, 3] -= start_back_m * target.approach_dir_base
    d = target.diameter_m
    opening = 0.04 if math.isnan(d) else d + config.grip_margin_m
    closed = opening if math.isnan(d) else d
    out = []
    length = float(np.linalg.norm(T_grasp[:3, 3] - T_pre[:3, 3]))
    near = min(length, config.standoff_m)  # fine steps over the last stand-off
    far = np.arange(length, near, -_FAR_STEP_M)
    fine = np.linspace(near, 0.0, max(2, int(math.ceil(near / _STEP_M)) + 1))
    for back in np.concatenate([far, fine]):
        T = T_grasp.copy()
        T[:3, 3] -= back * target.approach_dir_base
        out.append((T, opening))
    out.append((T_grasp, closed))
    if target.kind == "fruit":
        twist = twist_angle(target, config)
        n_pull = max(2, int(math.ceil(config.pull_m / _STEP_M)))
        out += [(pull_pose(T_grasp, twist * k / n_pull, config.pull_m * k / n_pull), closed)
                for k in range(1, n_pull + 1)]  # fmt: skip
    return out


def _box_distance(qx, qy, qz, half) -> np.ndarray:
    """Signed distance to an axis-aligned box of half sizes ``half`` centred at the origin, of
    points given by their coordinates ``qx, qy, qz`` (same shapes) in the box's frame."""
    dx, dy, dz = np.abs(qx) - half[0], np.abs(qy) - half[1], np.abs(qz) - half[2]
    outside = np.sqrt(np.maximum(dx, 0) ** 2 + np.maximum(dy, 0) ** 2 + np.maximum(dz, 0) ** 2)
    return outside + np.minimum(np.maximum(np.maximum(dx, dy), dz), 0.0)


def _pose_clearances(
    points: np.ndarray, poses: list[tuple[np.ndarray, float]], geometry: GripperGeometry
) -> np.ndarray:
    """(P,) smallest signed distance of ``points`` (N, 3) to the pads and palm at each pose."""
    if len(points) == 0:
        return np.full(len(poses), math.inf)
    R = np.stack([T[:3, :3] for T, _ in poses]).astype(np.float32)  # (P, 3, 3)
    t = np.stack([T[:3, 3] for T, _ in poses])  # (P, 3)
    rel = (points[None, :, :] - t[:, None, :]).astype(np.float32)  # (P, N, 3)
    lx, ly, lz = (np.einsum("pnk,pk->pn", rel, R[:, :, j]) for j in range(3))
    x = np.array([w / 2 + geometry.pad_half_m[0] for _, w in poses], np.float32)[:, None]
    pad = geometry.pad_half_m
    zp = lz - np.float32(geometry.pad_z_m)
    best = np.minimum(_box_distance(lx - x, ly, zp, pad).min(axis=1),
                      _box_distance(lx + x, ly, zp, pad).min(axis=1))  # fmt: skip
    centre, half = geometry.palm_box()
    palm = _box_distance(lx - centre[0], ly - centre[1], lz - np.float32(centre[2]), half)
    return np.minimum(best, palm.min(axis=1)).astype(np.float64)


def clearance(
    points_base: np.ndarray,
    target: PickTarget,
    config: PickConfig | None = None,
    geometry: GripperGeometry = DEFAULT_GRIPPER,
    start_back_m: float | None = None,
) -> float:
    """Smallest signed distance (metres) from ``points_base`` (N, 3) to the pads and palm over
    :func:`swept_poses`; ``inf`` for no points. Give points from :func:`obstacle_points`."""
    p = _check_points(points_base)
    poses = swept_poses(target, config, start_back_m)
    return float(_pose_clearances(p, poses, geometry).min())


def _on_neighbours(points: np.ndarray, neighbours, margin_m: float = 0.003) -> np.ndarray:
    """(N,) bool: the point lies within ``margin_m`` of a neighbour sphere's surface."""
    on = np.zeros(len(points), dtype=bool)
    for centre, radius in neighbours:
        c = np.asarray(centre, dtype=np.float64)
        on |= np.linalg.norm(points - c, axis=1) <= float(radius) + margin_m
    return on


def plan_approach(
    target: PickTarget,
    points_base: np.ndarray,
    config: PickConfig | None = None,
    geometry: GripperGeometry = DEFAULT_GRIPPER,
    neighbours: tuple[tuple[np.ndarray, float], ...] = (),
    push_m: float = 0.006,
    rigid_margin_m: float = 0.002,
    start_back_m: float | None = None,
    rolls_deg: tuple[float, ...] = DEFAULT_ROLLS_DEG,
    offsets_m: tuple[float, ...] = DEFAULT_OFFSETS_M,
    tie_m: float = 0.001,
) -> ApproachPlan:
    """Choose ``roll_deg`` and ``twist_sign`` for ``target`` from the seen ``points_base``
    (N, 3, base frame, e.g. the depth image back-projected with ``T_base_camera``) and the
    known ``neighbours`` (``(centre (3,) m, radius m)`` of the other fruits). Module docstring
    for the margin; the plan passes when ``plan.margin_m >= 0``.
    """
    config = config or PickConfig()
    if not rolls_deg:
        raise ConfigError("plan_approach: rolls_deg is empty")
    if push_m < 0 or rigid_margin_m < 0:
        raise ConfigError(f"plan_approach: push_m and rigid_margin_m must be >= 0 m, got "
                          f"{push_m!r}, {rigid_margin_m!r}")  # fmt: skip
    pts = obstacle_points(points_base, target, config, geometry, start_back_m=start_back_m)
    fruit = _on_neighbours(pts, neighbours)
    rigid_pts, fruit_pts = pts[~fruit], pts[fruit]
    tried = []
    for off in offsets_m or (0.0,):
        for roll in rolls_deg:
            for sign in (1, -1):
                cand = replace(target, roll_deg=float(roll), twist_sign=sign,
                               grasp_offset_m=float(off))  # fmt: skip
                poses = swept_poses(cand, config, start_back_m)
                rigid = float(_pose_clearances(rigid_pts, poses, geometry).min())
                pushed = float(_pose_clearances(fruit_pts, poses, geometry).min())
                tried.append((cand, min(rigid - rigid_margin_m, pushed + push_m), rigid, pushed))
    top = max(t[1] for t in tried)
    ok = [t for t in tried if t[1] >= top - tie_m]
    best = min(ok, key=lambda t: (abs(t[0].grasp_offset_m), abs(t[0].roll_deg), -t[0].twist_sign))
    b = best[0]

    def different(c: PickTarget) -> bool:
        turn = abs((c.roll_deg - b.roll_deg + 90.0) % 180.0 - 90.0)
        return turn >= 30.0 - 1e-9 or abs(c.grasp_offset_m - b.grasp_offset_m) >= 0.004 - 1e-9

    others = [t for t in tried if t[1] >= 0.0 and different(t[0])]
    alt = max(others, key=lambda t: t[1])[0] if others else None
    return ApproachPlan(b, best[1], best[2], best[3], len(pts), alt,
                        tuple((t[0].roll_deg, t[0].twist_sign, t[0].grasp_offset_m, t[1])
                              for t in tried))  # fmt: skip
