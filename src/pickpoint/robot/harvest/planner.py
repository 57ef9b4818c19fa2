"""Picking one target after another: the harvest planner of seed 002 §2.4 and §3.4.

Seed 002 §2.4: approach the closest fully exposed fruit on a straight line, open the fingers
about 1 cm wider than its diameter, grip with the force capped at 10 N, turn about 90° while
pulling 5-10 cm away from the vine; §3.4: judge success from the force sensor and, after a
first failure, try again "with the same positioning coordinates"; then give up and move on.
Bunches (seed 000's cutting end effector, seed 002 §4 future work): approach the picking point,
close to hold the peduncle, cut, check.

:class:`PickPlanner` is an explicit state machine (:class:`State`, :data:`TRANSITIONS`) over the
protocol of :mod:`pickpoint.robot.harvest.interfaces`; every step has a timeout, every transition
is logged (``logging``, logger ``pickpoint.robot.harvest.planner``) and kept in
``PickPlanner.transitions``. Each attempt ends in one
:class:`~pickpoint.robot.harvest.records.AttemptRecord`. docs/robot.md has the tables.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from pickpoint.errors import ConfigError
from pickpoint.robot.harvest.interfaces import (
    Arm,
    CuttingGripper,
    FingerForces,
    Gripper,
    MoveResult,
    PickTarget,
)
from pickpoint.robot.harvest.picking import (
    PickConfig,
    choose_target,
    grasp_pose,
    judge_pick,
    pre_grasp_pose,
    pull_pose,
    twist_angle,
)
from pickpoint.robot.harvest.records import AttemptRecord
from pickpoint.robot.harvest.states import TRANSITIONS, State

__all__ = [
    "TRANSITIONS",
    "PickConfig",
    "PickPlanner",
    "State",
    "choose_target",
    "grasp_pose",
    "judge_pick",
    "pre_grasp_pose",
    "pull_pose",
]

logger = logging.getLogger(__name__)
_S = State


def _faulty(r: FingerForces) -> bool:
    return (not r.valid) or r.saturated or not (math.isfinite(r.left_n + r.right_n))


@dataclass
class _Attempt:
    target: PickTarget
    attempt: int
    T_pre: np.ndarray
    T_grasp: np.ndarray
    cause: str | None = None
    success: bool = False
    note: str = ""
    forces: list[float] = field(default_factory=list)
    readings: list[FingerForces] = field(default_factory=list)
    duration_s: float = 0.0
    at_fruit: bool = False
    closed: bool = False
    motion_done: bool = False
    blocked: bool = False

    def fail(self, cause: str, note: str) -> None:
        if self.cause is None and not self.success:
            self.cause, self.note = cause, note
        else:
            self.note += f"; then {cause}: {note}"


class PickPlanner:
    """Pick targets with an :class:`Arm` and a :class:`Gripper` (seed 002 §2.4, §3.4).

    Args:
        arm, gripper: protocol implementations (a fake, a simulator, a driver).
        config: :class:`PickConfig` (defaults from the seed).
        stop_requested: polled between steps and motion segments; True stops the attempt with
            ``obstacle_stop`` and no further motion (the obstacle monitor plugs in here).
        on_attempt: called with each AttemptRecord as soon as the attempt ends.
        on_transition: called with ``(target_id, attempt, from_state, to_state)`` after each
            step (a recorder, a GUI).
        retarget: called with ``(target, failed AttemptRecord)`` before a second attempt; it
            returns the target to retry - the same ``target_id`` and ``point_base_m`` (seed 002
            §3.4: "the same positioning coordinates"), possibly another wrist roll, twist sense
            or grasp offset (e.g. the clearance planner's alternative after a collision).
        clock: seconds, for the planner's own step timing (default ``time.monotonic``).

    Attributes:
        transitions: ``(target_id, attempt, from_state, to_state)`` in order.
        halted: the cause that stopped the loop (``config.halt_causes``, or
            ``"retreat_failed"``), else None.
    """

    def __init__(
        self,
        arm: Arm,
        gripper: Gripper,
        config: PickConfig | None = None,
        stop_requested: Callable[[], bool] | None = None,
        on_attempt: Callable[[AttemptRecord], None] | None = None,
        on_transition: Callable[[int, int, State, State], None] | None = None,
        retarget: Callable[[PickTarget, AttemptRecord], PickTarget] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not isinstance(arm, Arm):
            raise ConfigError(f"arm {type(arm).__name__} does not implement the Arm protocol")
        if not isinstance(gripper, Gripper):
            raise ConfigError(f"gripper {type(gripper).__name__} does not implement Gripper")
        self.arm, self.gripper = arm, gripper
        self.config = config or PickConfig()
        self._stop = stop_requested or (lambda: False)
        self._on_attempt = on_attempt
        self.on_transition = on_transition
        self._retarget = retarget
        self._clock = clock
        self.transitions: list[tuple[int, int, State, State]] = []
        self.halted: str | None = None

    # -- public -------------------------------------------------------------------------------
    def check_target(self, target: PickTarget) -> None:
        """Raise ConfigError for a target this hardware can never pick (a bunch without a
        cutting gripper), before anything moves."""
        if target.kind == "bunch" and not isinstance(self.gripper, CuttingGripper):
            raise ConfigError(
                f"target {target.target_id} is a bunch: it needs a gripper with cut() (seed "
                f"000's cutting end effector); {type(self.gripper).__name__} has none"
            )

    def harvest(self, targets: Sequence[PickTarget]) -> list[AttemptRecord]:
        """Pick ``targets`` in the given order; stop early when the loop is halted."""
        for t in targets:
            self.check_target(t)
        records: list[AttemptRecord] = []
        for t in targets:
            records += self.pick(t)
            if self.halted:
                logger.warning("harvest halted (%s) after target %d", self.halted, t.target_id)
                break
        return records

    def pick(self, target: PickTarget) -> list[AttemptRecord]:
        """All attempts (1 or 2) on one target, as AttemptRecords."""
        self.check_target(target)
        self.halted = None
        cfg, records = self.config, []
        handlers = {
            State.PREGRASP: self._pregrasp, State.OPEN: self._open,
            State.APPROACH: self._approach, State.GRIP: self._grip,
            State.TWIST_PULL: self._twist_pull, State.CUT: self._cut,
            State.CHECK: self._check, State.RETREAT: self._retreat,
        }  # fmt: skip
        ctx = self._new_attempt(target, 1)
        state = State.PREGRASP
        while state not in (State.DONE, State.GIVE_UP):
            if self._stop():  # no further motion; a success already judged stays one
                ctx.fail("obstacle_stop", f"stop requested before {state.value}")
                self.halted = "obstacle_stop"
                nxt = State.GIVE_UP
            else:
                nxt = handlers[state](ctx)
            if nxt not in TRANSITIONS[state]:
                raise RuntimeError(f"planner bug: {state} -> {nxt} is not a transition")
            self.transitions.append((target.target_id, ctx.attempt, state, nxt))
            if self.on_transition is not None:
                self.on_transition(target.target_id, ctx.attempt, state, nxt)
            logger.info("target %d attempt %d: %s -> %s%s", target.target_id, ctx.attempt,
                        state.value, nxt.value, f" ({ctx.cause})" if ctx.cause else "")  # fmt: skip
            if nxt in (State.GIVE_UP, State.DONE) or (state, nxt) == (State.RETREAT, _S.PREGRASP):
                records.append(self._record(ctx))
                if nxt is State.PREGRASP:
                    ctx = self._new_attempt(self._retry_target(target, records[-1]),
                                            ctx.attempt + 1)  # fmt: skip
            state = nxt
        assert len(records) <= cfg.attempts
        return records

    # -- helpers ------------------------------------------------------------------------------
    def _retry_target(self, target: PickTarget, failed: AttemptRecord) -> PickTarget:
        if self._retarget is None:
            return target
        new = self._retarget(target, failed)
        if new.target_id != target.target_id or not np.allclose(new.point_base_m,
                                                                target.point_base_m):  # fmt: skip
            raise ConfigError(
                f"retarget must keep target {target.target_id}'s id and coordinates (seed 002 "
                f"§3.4), got target {new.target_id} at {new.point_base_m.tolist()}"
            )
        return new

    def _new_attempt(self, target: PickTarget, attempt: int) -> _Attempt:
        T_grasp = grasp_pose(target)
        return _Attempt(target, attempt, pre_grasp_pose(target, self.config), T_grasp)

    def _record(self, ctx: _Attempt) -> AttemptRecord:
        if ctx.cause in self.config.halt_causes:
            self.halted = ctx.cause
        finite = [f for f in ctx.forces if math.isfinite(f)]
        rec = AttemptRecord(
            target_id=int(ctx.target.target_id), attempt=ctx.attempt, success=ctx.success,
            cause=None if ctx.success else ctx.cause,
            point_base_m=tuple(float(v) for v in ctx.target.point_base_m),
            max_force_n=max(finite, default=0.0), duration_s=ctx.duration_s,
            forces_n=tuple(ctx.forces), note=ctx.note,
        )  # fmt: skip
        if self._on_attempt is not None:
            self._on_attempt(rec)
        return rec

    def _opening(self, target: PickTarget) -> float:
        d = target.diameter_m
        return self.gripper.max_width_m if math.isnan(d) else d + self.config.grip_margin_m

    def _late(self, t0: float, timeout_s: float) -> bool:
        return self._clock() - t0 > timeout_s + self.config.timeout_grace_s

    def _move(
        self, ctx: _Attempt, T: np.ndarray, speed: float, timeout: float, step: str,
        contact_cause: str = "collision",
    ) -> MoveResult | None:  # fmt: skip
        """Run one motion; None (and ``ctx.cause`` set) when it failed."""
        t0 = self._clock()
        r = self.arm.move_linear(T, speed, timeout)
        ctx.duration_s += r.duration_s
        late = self._late(t0, timeout) or r.duration_s > timeout + self.config.timeout_grace_s
        if r.reached and not late:
            return r
        if r.reason == "stopped" or self._stop():
            ctx.fail("obstacle_stop", f"{step}: stopped ({r.reason or 'stop requested'})")
        elif r.reason == "timeout" or late:
            ctx.fail("timeout", f"{step}: no arrival within {timeout:.1f} s")
        elif r.reason == "outside workspace":
            ctx.fail("unreachable", f"{step}: outside the workspace")
        elif r.contact:
            ctx.fail(contact_cause, f"{step}: contact ({r.reason or 'stopped on contact'})")
        else:
            ctx.fail("timeout", f"{step}: not reached ({r.reason or 'no reason given'})")
        return None

    def _after_failure(self, ctx: _Attempt) -> State:
        return State.GIVE_UP if ctx.cause == "obstacle_stop" else State.RETREAT

    def _read(self, ctx: _Attempt, step: str) -> FingerForces | None:
        r = self.gripper.forces()
        ctx.readings.append(r)
        ctx.forces.append(r.grip_n if r.valid else math.nan)
        if _faulty(r):
            what = "saturated" if r.saturated else "dropped out"
            ctx.fail("sensor_fault", f"{step}: force sensor {what}")
            return None
        return r

    # -- states -------------------------------------------------------------------------------
    def _pregrasp(self, ctx: _Attempt) -> State:
        t, cfg = ctx.target, self.config
        if not t.exposed or (not math.isnan(t.occlusion) and t.occlusion > 0.0):
            ctx.fail("occluded", "target not fully exposed: refused before moving")
            return State.GIVE_UP
        if self._opening(t) > self.gripper.max_width_m + 1e-12:
            need, have = self._opening(t), self.gripper.max_width_m
            ctx.fail("too_wide", f"needs {need:.3f} m open, gripper max {have:.3f} m: refused")
        T_end = pull_pose(ctx.T_grasp, twist_angle(t, cfg), cfg.pull_m)
        poses = {"pre-grasp": ctx.T_pre, "grasp": ctx.T_grasp, "pull end": T_end}
        if t.kind == "bunch":
            del poses["pull end"]
        for name, T in poses.items():
            if ctx.cause is None and not self.arm.workspace_contains(T):
                ctx.fail("unreachable", f"{name} pose outside the workspace: refused")
        if ctx.cause is not None:
            return State.GIVE_UP
        ok = self._move(ctx, ctx.T_pre, cfg.move_speed_m_s, cfg.pregrasp_timeout_s, "pregrasp")
        return State.OPEN if ok else self._after_failure(ctx)

    def _open(self, ctx: _Attempt) -> State:
        t0 = self._clock()
        r = self.gripper.open(self._opening(ctx.target), self.config.open_timeout_s)
        ctx.duration_s += r.duration_s
        if not r.done or self._late(t0, self.config.open_timeout_s):
            ctx.fail("timeout", f"open: {r.reason or 'late'}")
            return State.RETREAT
        return State.APPROACH

    def _approach(self, ctx: _Attempt) -> State:
        cfg, n = self.config, self.config.approach_segments
        ctx.at_fruit = True
        for k in range(1, n + 1):
            if k > 1 and self._stop():
                ctx.fail("obstacle_stop", f"stop requested during approach ({k - 1}/{n})")
                return State.GIVE_UP
            T = ctx.T_grasp.copy()
            T[:3, 3] = ctx.T_pre[:3, 3] + (ctx.T_grasp[:3, 3] - ctx.T_pre[:3, 3]) * k / n
            if not self._move(ctx, T, cfg.approach_speed_m_s, cfg.approach_timeout_s / n,
                              "approach"):  # fmt: skip
                return self._after_failure(ctx)
        return State.GRIP

    def _grip(self, ctx: _Attempt) -> State:
        cfg, t = self.config, ctx.target
        t0 = self._clock()
        g = self.gripper.close(cfg.grip_force_n, cfg.grip_timeout_s)
        ctx.closed = True
        ctx.duration_s += g.duration_s
        ctx.forces.append(g.force_n)
        if g.reason == "timeout" or self._late(t0, cfg.grip_timeout_s):
            ctx.fail("timeout", f"grip: no close within {cfg.grip_timeout_s:.1f} s")
            return State.RETREAT
        if g.saturated or not math.isfinite(g.force_n):
            ctx.fail("sensor_fault", "grip: force sensor saturated or dropped out")
            return State.RETREAT
        r = self._read(ctx, "grip")
        if r is None:
            return State.RETREAT
        if max(g.force_n, r.grip_n) > cfg.force_cap_n + 1e-9:
            ctx.fail("force_cap", f"grip: {max(g.force_n, r.grip_n):.1f} N over the cap")
            return State.RETREAT
        d = t.diameter_m
        width_ok = g.width_m >= cfg.min_hold_width_m and (
            math.isnan(d) or abs(g.width_m - d) <= cfg.width_tolerance_m
        )
        if g.holding and width_ok and r.hold_n >= cfg.hold_force_n:
            return State.CUT if t.kind == "bunch" else State.TWIST_PULL
        if g.force_n >= 0.95 * cfg.grip_force_n:
            ctx.fail("force_cap", f"grip: force limit reached at {g.width_m * 1000:.1f} mm "
                                  "without holding the target")  # fmt: skip
        else:
            ctx.fail("slip", f"grip: closed empty at {g.width_m * 1000:.1f} mm")
        return State.RETREAT

    def _twist_pull(self, ctx: _Attempt) -> State:
        cfg, n = self.config, self.config.pull_segments
        seq = cfg.twist_mode == "sequential"
        twist = twist_angle(ctx.target, cfg)
        if seq:
            t0 = self._clock()
            share = cfg.twist_pull_timeout_s / 2
            r = self.arm.rotate_wrist(twist, cfg.twist_speed_deg_s, share)
            ctx.duration_s += r.duration_s
            if not r.reached or self._late(t0, share):
                ctx.fail("timeout", f"twist: {r.reason or 'late'}")
                return self._after_failure(ctx)
            if self._read(ctx, "twist") is None:
                return State.RETREAT
        for k in range(1, n + 1):
            if k > 1 and self._stop():
                ctx.fail("obstacle_stop", f"stop requested during the pull ({k - 1}/{n})")
                return State.GIVE_UP
            T = pull_pose(ctx.T_grasp, twist * (1.0 if seq else k / n), cfg.pull_m * k / n)
            timeout = cfg.twist_pull_timeout_s / (2 * n if seq else n)
            moved = self._move(ctx, T, cfg.pull_speed_m_s, timeout, "pull", "not_detached")
            if moved is None and ctx.cause == "not_detached":
                ctx.cause, ctx.note, ctx.blocked = None, "", True  # judged in CHECK
            elif moved is None:
                return self._after_failure(ctx)
            r = self._read(ctx, "pull")
            if r is None:
                return State.RETREAT
            if ctx.blocked or r.hold_n < cfg.hold_force_n or r.grip_n > cfg.force_cap_n:
                return State.CHECK
        ctx.motion_done = True
        return State.CHECK

    def _cut(self, ctx: _Attempt) -> State:
        t0 = self._clock()
        r = self.gripper.cut(self.config.cut_timeout_s)  # type: ignore[attr-defined]
        ctx.duration_s += r.duration_s
        if r.reason == "timeout" or self._late(t0, self.config.cut_timeout_s):
            ctx.fail("timeout", "cut: no cut within the timeout")
            return State.RETREAT
        ctx.motion_done, ctx.blocked = r.done, not r.done
        return State.CHECK if self._read(ctx, "cut") is not None else State.RETREAT

    def _check(self, ctx: _Attempt) -> State:
        cause = judge_pick(ctx.readings[1:] or ctx.readings, ctx.motion_done, ctx.blocked,
                           self.config)  # fmt: skip
        if cause is None:
            ctx.success = True
        else:
            why = {"slip": "force dropped", "not_detached": "pull blocked or force spike"}
            ctx.fail(cause, f"check: {why[cause]}")
        return State.RETREAT

    def _retreat(self, ctx: _Attempt) -> State:
        cfg = self.config
        opening = min(self._opening(ctx.target), self.gripper.max_width_m)
        ok = True
        if ctx.success:  # holding the fruit: a retreat held back means it is still attached
            back = self.arm.move_linear(ctx.T_pre, cfg.retreat_speed_m_s, cfg.retreat_timeout_s)
            ctx.duration_s += back.duration_s
            if back.reached:
                if cfg.release_after_pick:
                    ctx.duration_s += self.gripper.open(opening, cfg.open_timeout_s).duration_s
                return State.DONE
            if not back.contact:  # stopped or late: the fruit is off, the arm is not back
                ctx.note += f"; retreat not completed ({back.reason}): loop halted"
                self.halted = "retreat_failed"
                return State.DONE
            ctx.success = False
            ctx.fail("not_detached", f"retreat held back while holding ({back.reason})")
        if ctx.closed:
            r = self.gripper.open(opening, cfg.open_timeout_s)
            ctx.duration_s += r.duration_s
            ok = r.done
        if ctx.at_fruit:
            back = self.arm.move_linear(ctx.T_pre, cfg.retreat_speed_m_s, cfg.retreat_timeout_s)
            ctx.duration_s += back.duration_s
            ok = ok and back.reached
        if not ok:
            ctx.note += "; retreat failed: loop halted"
            self.halted = "retreat_failed"
            return State.GIVE_UP
        if (ctx.attempt < cfg.attempts and ctx.cause in cfg.retry_causes
                and ctx.cause not in cfg.halt_causes):  # fmt: skip
            return State.PREGRASP
        return State.GIVE_UP
