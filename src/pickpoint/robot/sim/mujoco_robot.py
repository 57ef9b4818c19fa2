"""The protocol's ``Arm`` and ``Gripper`` on a :class:`~.mujoco_world.HarvestWorld`.

Real versions of the kinematic doubles of :mod:`pickpoint.robot.harvest.fake`: every call steps
MuJoCo physics and every duration is simulated seconds (``data.time``), never wall time.
docs/robot.md, "The MuJoCo simulation", has the long form.

* :class:`MujocoArm` moves the mocap hand on a straight line at the commanded speed, slerping
  the orientation over the same time (a rotation alone at ``rotation_speed_deg_s``). It stops
  with ``contact=True`` when a hand geom pushes into anything other than the target fruit (the
  fruit nearest the start or end TCP of the motion, or one held between the pads) - a
  neighbouring fruit only once the contact force reaches ``push_force_n`` - and when the
  wrist force along the approach axis (the pads' contact forces on the fruits, i.e. a wrist
  force sensor) reaches ``stall_force_n`` (a pull held back by the pedicel). Workspace: a shell
  of ``reach_m = (0.3, 0.9)`` metres about the base origin.
* :class:`MujocoGripper` drives the two finger actuators; ``close`` caps the actuator force at
  ``max_force_n`` (``forcerange``) and ends when both touch sensors read >= 95 % of it or the
  fingers stop; ``holding`` when both pads touch the same fruit.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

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
from pickpoint.robot.sim.mujoco_world import HarvestWorld

__all__ = ["MujocoArm", "MujocoGripper"]


class MujocoArm:
    """:class:`~pickpoint.robot.harvest.interfaces.Arm` on a :class:`HarvestWorld`.

    Args:
        world: the simulated world.
        reach_m: (min, max) distance of a reachable TCP from the base origin, metres.
        rotation_speed_deg_s: wrist speed of a rotation, degrees/s.
        stall_force_n: wrist force along the approach axis that stops a motion, newtons.
        finger_guard_n: a finger force (either pad's touch sensor) that stops a motion, newtons,
            or None: the protective stop of a gripper with a force sensor in each finger, set
            below the grip force cap (seed 002 §2.4: 10 N) so that a stalk yanking the fruit
            against a pad during the pull cannot drive the reading past the cap.
        target_radius_m: a fruit whose centre is this close to the start or end TCP of a motion
            is its target (contact with it is not a collision), metres.
        push_force_n: a neighbouring fruit still on its pedicel may be pushed aside with a
            contact force below this (newtons): cherry tomatoes hang on pedicels a few
            centimetres long and swing away from a finger, as in seed 002's trusses; at or
            above it, or any contact with the plant (stems, stalks, leaves), is a collision.

    Attributes:
        moves: motion calls so far; last_contact: what stopped the last motion ("" if none);
        contacts: every such reason so far, in order.
    """

    def __init__(
        self,
        world: HarvestWorld,
        reach_m: tuple[float, float] = (0.3, 0.9),
        rotation_speed_deg_s: float = 90.0,
        stall_force_n: float = 8.0,
        finger_guard_n: float | None = None,
        target_radius_m: float = 0.03,
        push_force_n: float = 2.0,
    ) -> None:
        self.world = world
        self.reach_m = (float(reach_m[0]), float(reach_m[1]))
        self.rotation_speed_deg_s = check_positive(rotation_speed_deg_s, "rotation_speed_deg_s")
        self.stall_force_n = check_positive(stall_force_n, "stall_force_n")
        self.finger_guard_n = (None if finger_guard_n is None
                               else check_positive(finger_guard_n, "finger_guard_n"))  # fmt: skip
        self.target_radius_m = float(target_radius_m)
        self.push_force_n = check_positive(push_force_n, "push_force_n")
        self.moves = 0
        self.last_contact = ""
        self.contacts: list[str] = []

    def pose(self) -> np.ndarray:
        return self.world.hand_pose()

    def workspace_contains(self, T_base_gripper: np.ndarray) -> bool:
        r = float(np.linalg.norm(check_pose(T_base_gripper)[:3, 3]))
        return self.reach_m[0] <= r <= self.reach_m[1]

    def rotate_wrist(self, angle_deg: float, speed_deg_s: float, timeout_s: float) -> MoveResult:
        speed = check_positive(speed_deg_s, "speed_deg_s")
        T = turn_about_z(self.pose(), angle_deg)
        return self._motion(T, abs(float(angle_deg)) / speed, timeout_s)

    def move_linear(
        self, T_base_gripper_target: np.ndarray, speed_m_s: float, timeout_s: float
    ) -> MoveResult:
        T = check_pose(T_base_gripper_target, "T_base_gripper_target")
        speed = check_positive(speed_m_s, "speed_m_s")
        P = self.pose()
        dist = float(np.linalg.norm(T[:3, 3] - P[:3, 3]))
        angle = math.degrees(Rotation.from_matrix(P[:3, :3].T @ T[:3, :3]).magnitude())
        return self._motion(T, max(dist / speed, angle / self.rotation_speed_deg_s), timeout_s)

    # -- motion ---------------------------------------------------------------------------------
    def _targets(self, p0: np.ndarray, p1: np.ndarray) -> set[int]:
        w = self.world
        near = set()
        for i in range(len(w.fruits)):
            c = w.fruit_pose(i)[:3, 3]
            if min(np.linalg.norm(c - p0), np.linalg.norm(c - p1)) <= self.target_radius_m:
                near.add(i)
        left, right = w.pad_contacts()
        return near | (left & right)

    def _blocked(self, v: np.ndarray, z: np.ndarray, targets: set[int]) -> str:
        """What stops the motion now ("" if nothing): v = TCP velocity, z = approach axis."""
        w, d, m = self.world, self.world.data, self.world.model
        pull = np.zeros(3)
        f6 = np.zeros(6)
        for k in range(d.ncon):
            c = d.contact[k]
            g1, g2 = int(c.geom1), int(c.geom2)
            if g1 in w.hand_geoms:
                other, sign = g2, 1.0
            elif g2 in w.hand_geoms:
                other, sign = g1, -1.0
            else:
                continue
            fruit = w.fruit_of_geom(other)
            if fruit is not None and fruit in targets:
                if w.fruit_attached(fruit):
                    mujoco.mj_contactForce(m, d, k, f6)
                    frame = np.asarray(c.frame).reshape(3, 3)
                    pull += sign * (frame.T @ f6[:3])  # force of the hand on the fruit, world
                continue
            n = np.asarray(c.frame[:3])  # from geom1 to geom2
            if fruit is not None and w.fruit_attached(fruit):  # a neighbour on its pedicel
                mujoco.mj_contactForce(m, d, k, f6)
                if abs(float(f6[0])) < self.push_force_n:  # pushed aside, not a collision
                    continue
            if sign * float(n @ v) > 1e-6:  # the hand moves into it
                name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, other) or f"geom {other}"
                return f"contact with {name}"
        if self.finger_guard_n is not None and max(w.touch()) >= self.finger_guard_n:
            return f"finger force {max(w.touch()):.1f} N at the guard {self.finger_guard_n:.1f} N"
        if abs(float(pull @ z)) >= self.stall_force_n:
            return f"held back: {abs(float(pull @ z)):.1f} N along the approach axis"
        return ""

    def _motion(self, T: np.ndarray, duration: float, timeout_s: float) -> MoveResult:
        timeout = check_positive(timeout_s, "timeout_s")
        self.moves += 1
        self.last_contact = ""
        w = self.world
        if not self.workspace_contains(T):
            return MoveResult(False, False, self.pose(), 0.0, "outside workspace")
        P = self.pose()
        p0, p1 = P[:3, 3].copy(), T[:3, 3].copy()
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([P[:3, :3], T[:3, :3]])))
        dt = w.timestep
        n = max(1, int(math.ceil(duration / dt)))
        v = (p1 - p0) / (n * dt)
        targets = self._targets(p0, p1)
        t0 = w.time_s
        for k in range(1, n + 1):
            if w.time_s - t0 >= timeout - 1e-12:
                return MoveResult(False, False, self.pose(), w.time_s - t0, "timeout")
            s = k / n
            Q = np.eye(4)
            Q[:3, :3], Q[:3, 3] = slerp(s).as_matrix(), p0 + (p1 - p0) * s
            w.set_hand_pose(Q)
            w.step(1)
            why = self._blocked(v, Q[:3, 2], targets)
            if why:
                self.last_contact = why
                self.contacts.append(why)
                return MoveResult(False, True, self.pose(), w.time_s - t0, "contact")
        w.set_hand_pose(T)
        return MoveResult(True, False, self.pose(), w.time_s - t0, "")


class MujocoGripper:
    """:class:`~pickpoint.robot.harvest.interfaces.Gripper` on a :class:`HarvestWorld`.

    Args:
        world: the simulated world (its ``max_width_m`` is the fingers' travel).
        max_width_m: widest opening the driver accepts, metres (<= the world's).
        finger_speed_m_s: speed of the actuator set-point ramp, metres/s (both fingers together).
        open_force_n: actuator force limit while opening, newtons.
        settle_s: time the grip is held after the force is reached, seconds.
    """

    def __init__(
        self,
        world: HarvestWorld,
        max_width_m: float = 0.08,
        finger_speed_m_s: float = 0.05,
        open_force_n: float = 20.0,
        settle_s: float = 0.05,
    ) -> None:
        self.world = world
        self._max = min(check_positive(max_width_m, "max_width_m"), world.max_width_m)
        self.finger_speed_m_s = check_positive(finger_speed_m_s, "finger_speed_m_s")
        self.open_force_n = check_positive(open_force_n, "open_force_n")
        self.settle_s = float(settle_s)

    @property
    def max_width_m(self) -> float:
        return self._max

    def forces(self) -> FingerForces:
        left, right = self.world.touch()
        top = self.world.sensor_range_n - 1e-6
        return FingerForces(left, right, True, left >= top or right >= top)

    def _ramp(self, target_half: float, timeout: float, stop) -> tuple[bool, float]:
        """Ramp both set-points to ``target_half`` and step until ``stop()``; (done, seconds)."""
        w = self.world
        d = w.data
        t0 = w.time_s
        rate = self.finger_speed_m_s / 2 * w.timestep
        while w.time_s - t0 < timeout - 1e-12:
            d.ctrl[:] = [c + float(np.clip(target_half - c, -rate, rate)) for c in d.ctrl]
            w.step(1)
            if stop():
                return True, w.time_s - t0
        return False, w.time_s - t0

    def open(self, width_m: float, timeout_s: float) -> ActionResult:
        half = check_width(width_m, self._max) / 2
        timeout = check_positive(timeout_s, "timeout_s")
        w = self.world
        w.set_finger_force_limit(self.open_force_n)
        done, t = self._ramp(
            half, timeout, lambda: bool(np.all(np.abs(w.data.qpos[w.finger_qadr] - half) < 5e-4))
        )
        return ActionResult(done, t, "" if done else "timeout")

    def close(self, max_force_n: float, timeout_s: float) -> GraspResult:
        cap = check_force(max_force_n)
        timeout = check_positive(timeout_s, "timeout_s")
        w = self.world
        w.set_finger_force_limit(cap)
        reached: list[float] = []

        def stop() -> bool:
            f = self.forces()
            if f.hold_n >= 0.95 * cap:
                reached.append(w.time_s)
            if reached and w.time_s - reached[0] >= self.settle_s:
                return True
            vel = np.abs(w.data.qvel[w.finger_dadr])
            return bool(np.all(np.abs(w.data.ctrl) < 1e-9) and np.all(vel < 1e-3))

        done, t = self._ramp(0.0, timeout, stop)
        f = self.forces()
        left, right = w.pad_contacts()
        holding = bool(left & right) and f.hold_n > 0.0
        return GraspResult(
            w.finger_width(), f.grip_n, holding, f.saturated, t, "" if done else "timeout"
        )
