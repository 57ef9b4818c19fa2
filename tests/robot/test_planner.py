"""The harvest planner (seed 002 §2.4, §3.4) against the kinematic test doubles."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from pickpoint.errors import CalibrationError, ConfigError
from pickpoint.robot.harvest.fake import (
    BoxWorkspace,
    FakeFruit,
    KinematicArm,
    KinematicCuttingGripper,
    KinematicGripper,
)
from pickpoint.robot.harvest.interfaces import (
    Arm,
    CuttingGripper,
    FingerForces,
    Gripper,
    PickTarget,
)
from pickpoint.robot.harvest.planner import (
    TRANSITIONS,
    PickConfig,
    PickPlanner,
    State,
    choose_target,
    grasp_pose,
    judge_pick,
    pre_grasp_pose,
    pull_pose,
)
from pickpoint.robot.harvest.records import FAILURE_CAUSES

S = State
P0 = (0.5, 0.0, 0.3)
P1 = (0.5, 0.1, 0.35)
HAPPY = [S.PREGRASP, S.OPEN, S.APPROACH, S.GRIP, S.TWIST_PULL, S.CHECK, S.RETREAT, S.DONE]


def target(tid=0, point=P0, d=0.025, kind="fruit", **kw):
    return PickTarget(tid, kind, point, [1.0, 0.0, 0.0], diameter_m=d, **kw)


def rig(*fruits, cutting=False, config=None, arm_kw=None, grip_kw=None, **planner_kw):
    arm = KinematicArm(list(fruits) or [FakeFruit(P0)], **(arm_kw or {}))
    cls = KinematicCuttingGripper if cutting else KinematicGripper
    gripper = cls(arm, **(grip_kw or {}))
    return arm, gripper, PickPlanner(arm, gripper, config, **planner_kw)


def states(planner, attempt=None):
    """The visited states of the (first target's) attempts, as one chain."""
    rows = [r for r in planner.transitions if attempt is None or r[1] == attempt]
    return [rows[0][2]] + [r[3] for r in rows]


def test_fakes_implement_the_protocols():
    arm, gripper, _ = rig()
    assert isinstance(arm, Arm) and isinstance(gripper, Gripper)
    assert not isinstance(gripper, CuttingGripper)
    assert isinstance(KinematicCuttingGripper(arm), CuttingGripper)
    with pytest.raises(ConfigError, match="does not implement"):
        PickPlanner(object(), gripper)


def test_first_attempt_success_visits_every_fruit_state_once():
    fruit = FakeFruit(P0)
    arm, gripper, planner = rig(fruit)
    (rec,) = planner.pick(target())
    assert rec.success and rec.cause is None and rec.attempt == 1
    assert rec.point_base_m == P0 and fruit.picked and not fruit.attached
    assert states(planner) == HAPPY
    assert gripper.commands[0] == ("open", pytest.approx(0.035))  # 25 mm + 1 cm (§2.4)
    assert gripper.commands[1] == ("close", 6.0)
    assert rec.max_force_n == pytest.approx(6.0) and len(rec.forces_n) == 2 + 5
    # simulated s: to pre-grasp (a 120° turn at 90°/s outlasts 0.2 m at 0.25 m/s), open 25 mm,
    # approach 0.1 m, close 11.2 mm, pull 7.5 cm at 0.05 m/s, back (90° at 90°/s), release
    expected = 120 / 90 + 0.025 / 0.05 + 0.1 / 0.05 + 0.0112 / 0.05 + 1.5 + 1.0 + 0.0112 / 0.05
    assert rec.duration_s == pytest.approx(expected, rel=1e-9)
    np.testing.assert_allclose(arm.pose(), pre_grasp_pose(target()), atol=1e-12)


def test_transition_table_is_closed_and_every_logged_transition_is_allowed(caplog):
    assert set(TRANSITIONS) == set(State)
    assert TRANSITIONS[S.DONE] == TRANSITIONS[S.GIVE_UP] == frozenset()
    assert all(nxt in State for targets in TRANSITIONS.values() for nxt in targets)
    caplog.set_level("INFO", logger="pickpoint.robot.harvest.planner")
    _, _, planner = rig(FakeFruit(P0, slip_on_attempts=(1,)))
    planner.pick(target())
    assert all(b in TRANSITIONS[a] for _, _, a, b in planner.transitions)
    assert "target 0 attempt 1: pregrasp -> open" in caplog.text
    assert "twist_pull -> check" in caplog.text and "retreat -> pregrasp (slip)" in caplog.text


def test_second_attempt_success_after_a_slip_same_coordinates():
    fruit = FakeFruit(P0, slip_on_attempts=(1,))
    arm, gripper, planner = rig(fruit)
    recs = planner.pick(target())
    assert [(r.attempt, r.success, r.cause) for r in recs] == [(1, False, "slip"), (2, True, None)]
    assert recs[0].point_base_m == recs[1].point_base_m == P0
    assert (0, 1, S.RETREAT, S.PREGRASP) in planner.transitions
    assert min(recs[0].forces_n) == 0.0  # the drop that told the slip
    assert fruit.grips == 2 and fruit.picked


def test_give_up_after_two_failures():
    _, _, planner = rig(FakeFruit(P0, slip_on_attempts=(1, 2)))
    recs = planner.pick(target())
    assert [(r.attempt, r.cause) for r in recs] == [(1, "slip"), (2, "slip")]
    assert planner.transitions[-1][2:] == (S.RETREAT, S.GIVE_UP)


def test_too_wide_is_refused_before_any_motion():
    arm, gripper, planner = rig()
    before = arm.pose()
    (rec,) = planner.pick(target(d=0.055))  # 0.055 + 0.01 > 0.06 m
    assert rec.cause == "too_wide" and "refused" in rec.note
    assert arm.moves == 0 and gripper.commands == []
    np.testing.assert_array_equal(arm.pose(), before)
    assert states(planner) == [S.PREGRASP, S.GIVE_UP]


def test_unreachable_is_refused_before_any_motion():
    arm, _, planner = rig(arm_kw={"workspace": BoxWorkspace((0.0, -0.5, 0.0), (0.45, 0.5, 1.0))})
    (rec,) = planner.pick(target())  # pre-grasp at x = 0.4 is inside, the grasp at 0.5 is not
    assert rec.cause == "unreachable" and "grasp pose" in rec.note and arm.moves == 0


@pytest.mark.parametrize("kw", [{"exposed": False}, {"occlusion": 0.3}])
def test_occluded_target_is_not_attempted(kw):
    arm, _, planner = rig()
    (rec,) = planner.pick(target(**kw))
    assert rec.cause == "occluded" and arm.moves == 0


def test_collision_on_approach_retreats_and_retries():
    arm, gripper, planner = rig(FakeFruit(P0, blocked_by_leaf=True))
    recs = planner.pick(target())
    assert [r.cause for r in recs] == ["collision", "collision"]
    assert states(planner, 1) == [S.PREGRASP, S.OPEN, S.APPROACH, S.RETREAT, S.PREGRASP]
    assert all(c[0] != "close" for c in gripper.commands)  # never closed on the leaf
    np.testing.assert_allclose(arm.pose(), pre_grasp_pose(target()), atol=1e-12)


def test_force_cap_when_the_grip_closes_on_a_leaf():
    _, gripper, planner = rig(FakeFruit(P0, leaf_in_grip=True))
    recs = planner.pick(target())
    assert [r.cause for r in recs] == ["force_cap", "force_cap"]
    assert "without holding" in recs[0].note and gripper.commands[-1][0] == "open"


def test_not_detached_when_the_pull_is_blocked():
    fruit = FakeFruit(P0, detach_twist_deg=120.0, stall_force_n=5.0)  # stalls at 5 cm
    _, _, planner = rig(fruit)
    recs = planner.pick(target())
    assert [r.cause for r in recs] == ["not_detached"] * 2 and fruit.attached
    assert len(recs[0].forces_n) == 2 + 4  # stopped in the 4th of 5 pull segments


def test_not_detached_on_a_force_spike_and_when_the_retreat_is_held_back():
    spike = FakeFruit(P0, detach_twist_deg=120.0, stall_force_n=5.0, spike_force_n=12.0)
    _, _, planner = rig(spike)
    assert planner.pick(target())[0].cause == "not_detached"
    late = FakeFruit(P0, detach_twist_deg=120.0)  # 8 N stall: beyond the 7.5 cm pull
    _, _, planner = rig(late)
    rec = planner.pick(target())[0]
    assert rec.cause == "not_detached" and "retreat held back" in rec.note and late.attached


def test_force_trace_never_exceeds_the_10_n_cap():
    fruits = [FakeFruit(P0, slip_probability=0.5), FakeFruit(P1, slip_on_attempts=(1,))]
    _, gripper, planner = rig(*fruits)
    recs = planner.harvest([target(0), target(1, point=P1)])
    assert len(recs) >= 2
    trace = [f for r in recs for f in r.forces_n]
    assert max(trace) <= 10.0 and all(r.max_force_n <= 10.0 for r in recs)
    assert all(c[1] <= 10.0 for c in gripper.commands if c[0] == "close")


@pytest.mark.parametrize(("fault", "read"), [("saturate", 4), ("dropout", 1)])
def test_sensor_fault_opens_retreats_and_halts(fault, read):
    fruits = [FakeFruit(P0), FakeFruit(P1)]
    arm, gripper, planner = rig(*fruits, grip_kw={"fault": fault, "fault_from_read": read})
    recs = planner.harvest([target(0), target(1, point=P1)])
    assert [(r.target_id, r.cause) for r in recs] == [(0, "sensor_fault")]
    assert planner.halted == "sensor_fault" and gripper.commands[-1][0] == "open"
    assert arm.held is None and not fruits[1].grips
    np.testing.assert_allclose(arm.pose()[:3, 3], pre_grasp_pose(target())[:3, 3], atol=1e-12)


def test_obstacle_stop_mid_approach_stops_all_motion():
    arm = KinematicArm([FakeFruit(P0), FakeFruit(P1)])
    gripper = KinematicGripper(arm)
    cfg = PickConfig(approach_segments=4)
    planner = PickPlanner(arm, gripper, cfg, stop_requested=lambda: arm.moves >= 3)
    recs = planner.harvest([target(0), target(1, point=P1)])
    assert [(r.target_id, r.cause) for r in recs] == [(0, "obstacle_stop")]
    assert arm.moves == 3 and [c[0] for c in gripper.commands] == ["open"]
    x = arm.pose()[0, 3]
    assert x == pytest.approx(0.4 + 2 * 0.025)  # halfway along the approach, and stays there
    assert planner.transitions[-1][2:] == (S.APPROACH, S.GIVE_UP)


def test_step_timeout_is_recorded_and_the_loop_continues():
    arm, _, planner = rig(FakeFruit(P0), FakeFruit(P1), arm_kw={"stall_on_moves": (1, 2)})
    recs = planner.harvest([target(0), target(1, point=P1)])
    assert [(r.target_id, r.attempt, r.cause) for r in recs] == [
        (0, 1, "timeout"), (0, 2, "timeout"), (1, 1, None)]  # fmt: skip
    assert "pregrasp" in recs[0].note and recs[0].duration_s == pytest.approx(15.0)


def test_planner_times_steps_on_its_own_clock():
    ticks = itertools.count(0.0, 100.0)  # every step "takes" 100 s of wall time
    _, _, planner = rig(clock=lambda: next(ticks), config=PickConfig(attempts=1))
    (rec,) = planner.pick(target())
    assert rec.cause == "timeout"


def test_sequential_twist_mode_turns_the_wrist_first():
    arm, _, planner = rig(config=PickConfig(twist_mode="sequential"))
    (rec,) = planner.pick(target())
    assert rec.success and [c[0] for c in arm.commands].count("rotate_wrist") == 1


def test_on_attempt_hook_sees_each_record():
    seen = []
    _, _, planner = rig(FakeFruit(P0, slip_on_attempts=(1,)), on_attempt=seen.append)
    assert planner.pick(target()) == seen and len(seen) == 2


def test_same_seed_same_run():
    def run(seed):
        fruits = [FakeFruit((0.5, 0.05 * i, 0.3), slip_probability=0.5) for i in range(6)]
        _, _, planner = rig(*fruits, arm_kw={"seed": seed})
        return [(r.target_id, r.cause) for r in planner.harvest(
            [target(i, point=(0.5, 0.05 * i, 0.3)) for i in range(6)])]  # fmt: skip

    assert run(3) == run(3)
    assert {c for _, c in run(3)} <= {None, "slip"}


def test_bunch_pick_holds_and_cuts():
    peduncle = FakeFruit(P0, diameter_m=0.006)
    _, gripper, planner = rig(peduncle, cutting=True)
    (rec,) = planner.pick(target(d=math.nan, kind="bunch"))
    assert rec.success and gripper.cuts == 1 and peduncle.picked
    assert states(planner) == [S.PREGRASP, S.OPEN, S.APPROACH, S.GRIP, S.CUT, S.CHECK,
                               S.RETREAT, S.DONE]  # fmt: skip
    assert gripper.commands[0] == ("open", 0.06)  # unknown diameter: full opening


def test_bunch_with_jammed_blade_is_not_detached_and_plain_gripper_is_refused():
    _, gripper, planner = rig(FakeFruit(P0, diameter_m=0.006), cutting=True,
                              grip_kw={"cut_fails": True})  # fmt: skip
    assert [r.cause for r in planner.pick(target(d=math.nan, kind="bunch"))] == [
        "not_detached", "not_detached"]  # fmt: skip
    arm, _, planner = rig()
    with pytest.raises(ConfigError, match="cut"):
        planner.harvest([target(0), target(1, kind="bunch", d=math.nan)])
    assert arm.moves == 0


def test_every_cause_the_planner_can_give_is_a_record_cause():
    ours = "too_wide unreachable occluded collision force_cap slip not_detached sensor_fault"
    assert {*ours.split(), "timeout", "obstacle_stop"} <= set(FAILURE_CAUSES)


def test_judge_pick_branches():
    cfg = PickConfig()
    hold, empty, spike = FingerForces(6, 6), FingerForces(0, 0), FingerForces(11, 6)
    assert judge_pick([hold, hold], True, False, cfg) is None
    assert judge_pick([hold, empty], True, False, cfg) == "slip"
    assert judge_pick([hold, spike], True, False, cfg) == "not_detached"
    assert judge_pick([hold], False, True, cfg) == "not_detached"
    assert judge_pick([hold], False, False, cfg) == "not_detached"
    assert judge_pick([], True, False, cfg) == "slip"


def test_choose_target_picks_the_closest_fully_exposed():
    ts = [
        target(0, point=(0.30, 0.0, 0.3), exposed=False),
        target(1, point=(0.60, 0.0, 0.3)),
        target(2, point=(0.45, 0.0, 0.3), occlusion=0.2),
        target(3, point=(0.50, 0.0, 0.3), score=0.5),
        target(4, point=(0.50, 0.0, 0.3), score=0.9),
    ]
    assert choose_target(ts).target_id == 4  # 3 and 4 tie on distance: higher score
    cam = np.eye(4)
    cam[:3, 3] = (0.7, 0.0, 0.3)
    assert choose_target(ts, cam).target_id == 1
    assert choose_target(ts, max_occlusion=0.25).target_id == 2
    assert choose_target(ts[:1]) is None and choose_target([]) is None


def test_pre_grasp_pose_geometry():
    T = pre_grasp_pose(target(), PickConfig(standoff_m=0.1))
    np.testing.assert_allclose(T[:3, 3], [0.4, 0.0, 0.3], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [1.0, 0.0, 0.0], atol=1e-12)  # z along the approach
    np.testing.assert_allclose(T[:3, 0], [0.0, 1.0, 0.0], atol=1e-12)  # fingers close across
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
    down = PickTarget(0, "fruit", P0, [0.0, 0.0, -1.0])
    np.testing.assert_allclose(grasp_pose(down)[:3, 2], [0.0, 0.0, -1.0], atol=1e-12)
    assert np.linalg.det(grasp_pose(down)[:3, :3]) == pytest.approx(1.0)
    E = pull_pose(grasp_pose(target()), 90.0, 0.075)
    np.testing.assert_allclose(E[:3, 3], [0.425, 0.0, 0.3], atol=1e-12)
    np.testing.assert_allclose(E[:3, 0], [0.0, 0.0, 1.0], atol=1e-12)  # x turned by 90° about z


def test_config_validation():
    cfg = PickConfig()
    assert (cfg.grip_margin_m, cfg.force_cap_n, cfg.twist_deg, cfg.pull_m, cfg.attempts) == (
        0.01, 10.0, 90.0, 0.075, 2)  # fmt: skip
    for bad in ({"grip_force_n": 12.0}, {"attempts": 3}, {"pull_m": 7.5}, {"twist_mode": "x"},
                {"retry_causes": ("oops",)}, {"approach_speed_m_s": 0.001},
                {"open_timeout_s": -1.0}):  # fmt: skip
        with pytest.raises(ConfigError):
            PickConfig(**bad)
    assert PickConfig.from_dict({"pull_m": 0.05, "retry_causes": ["slip"]}).retry_causes == (
        "slip",)  # fmt: skip
    with pytest.raises(ConfigError, match="unknown PickConfig keys"):
        PickConfig.from_dict({"pul_m": 0.05})


def test_protocol_refusals_are_clear_and_come_before_motion():
    arm, gripper, _ = rig()
    with pytest.raises(ConfigError, match=r"max_width_m.*refused before moving"):
        gripper.open(0.08, 1.0)
    with pytest.raises(CalibrationError):
        arm.move_linear(np.diag([2.0, 1.0, 1.0, 1.0]), 0.1, 1.0)
    with pytest.raises(ConfigError, match="speed_m_s"):
        arm.move_linear(np.eye(4), 0.0, 1.0)
    assert arm.moves == 0 and gripper.commands == []
    far = np.eye(4)
    far[:3, 3] = (2.0, 0.0, 0.3)
    r = arm.move_linear(far, 0.1, 1.0)
    assert not r.reached and r.reason == "outside workspace" and r.duration_s == 0.0


def test_pick_target_validation_and_from_camera():
    with pytest.raises(ConfigError, match="unit"):
        PickTarget(0, "fruit", P0, [2.0, 0.0, 0.0])
    with pytest.raises(ConfigError, match="kind"):
        PickTarget(0, "apple", P0, [1.0, 0.0, 0.0])
    cam = np.eye(4)
    cam[:3, 3] = (0.2, 0.0, 0.3)
    t = PickTarget.from_camera(5, "fruit", P0, cam, diameter_m=0.02)
    np.testing.assert_allclose(t.approach_dir_base, [1.0, 0.0, 0.0])
    assert t.target_id == 5 and t.diameter_m == 0.02 and math.isnan(t.occlusion)
