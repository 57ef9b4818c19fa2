"""The approach-clearance planner (pickpoint.robot.harvest.clearance; docs/robot.md, "Approach
clearance"): known points give known distances and known choices."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pickpoint.errors import ConfigError
from pickpoint.robot.harvest.clearance import (
    clearance,
    obstacle_points,
    plan_approach,
    swept_poses,
)
from pickpoint.robot.harvest.geometry import DEFAULT_GRIPPER, GripperGeometry
from pickpoint.robot.harvest.interfaces import PickTarget
from pickpoint.robot.harvest.picking import PickConfig, grasp_pose

#: A 20 mm fruit 0.5 m ahead of the base, approached along base +x: the fingers close along
#: base +y (grasp_pose: x = up x approach), the pads' centres at +-(10 + 5 + 4) mm when open.
T0 = PickTarget(0, "fruit", [0.5, 0.0, 0.3], [1.0, 0.0, 0.0], diameter_m=0.02)
SIDE = np.array([[0.5, 0.019, 0.3]])  # on the open left pad's centre plane, at the equator


def test_swept_poses_follow_the_planner_motion():
    cfg = PickConfig()
    poses = swept_poses(T0, cfg)
    (T_first, w_first), (T_last, w_last) = poses[0], poses[-1]
    assert T_first[:3, 3] == pytest.approx([0.4, 0.0, 0.3])  # pre-grasp: 10 cm stand-off
    assert w_first == pytest.approx(0.03)  # diameter + 1 cm (seed 002 §2.4)
    grasp = [T for T, w in poses if np.allclose(T[:3, 3], [0.5, 0, 0.3]) and w == 0.02]
    assert len(grasp) == 1  # closed on the diameter at the grasp
    assert T_last[:3, 3] == pytest.approx([0.5 - 0.075, 0.0, 0.3])  # 7.5 cm pull
    # turned by +90° about the approach axis: the closing axis is now base -z... or +z
    assert abs(T_last[:3, 0] @ np.array([0.0, 0.0, 1.0])) == pytest.approx(1.0)
    assert w_last == pytest.approx(0.02)
    far = swept_poses(T0, cfg, start_back_m=0.4)
    assert far[0][0][:3, 3] == pytest.approx([0.1, 0.0, 0.3])


def test_a_point_inside_the_open_pad_is_four_millimetres_deep():
    assert clearance(SIDE, T0) == pytest.approx(-0.004, abs=1e-6)
    assert clearance(np.empty((0, 3)), T0) == math.inf


def test_rolling_the_fingers_clears_a_point_beside_the_fruit():
    plan = plan_approach(T0, SIDE, rigid_margin_m=0.002)
    assert plan.target.roll_deg != 0.0
    assert plan.rigid_clearance_m > 0.002 and plan.margin_m == pytest.approx(
        plan.rigid_clearance_m - 0.002)  # fmt: skip
    straight = [m for r, s, o, m in plan.tried if (r, s, o) == (0.0, 1, 0.0)]
    assert straight == [pytest.approx(-0.004 - 0.002, abs=1e-6)]


def test_a_point_on_a_neighbouring_fruit_may_be_pushed_by_push_m():
    neighbour = ((np.array([0.5, 0.030, 0.3]), 0.011),)  # SIDE lies on its surface
    plan = plan_approach(T0, SIDE, neighbours=neighbour, push_m=0.006)
    straight = [m for r, s, o, m in plan.tried if (r, s, o) == (0.0, 1, 0.0)]
    assert straight == [pytest.approx(-0.004 + 0.006, abs=1e-6)]
    assert plan.fruit_clearance_m >= -0.004 - 1e-9 and plan.rigid_clearance_m == math.inf


def test_nothing_seen_keeps_the_seed_approach():
    plan = plan_approach(T0, np.empty((0, 3)))
    t = plan.target
    assert (t.roll_deg, t.twist_sign, t.grasp_offset_m, plan.margin_m) == (0.0, 1, 0.0, math.inf)


def test_obstacle_points_drop_the_target_surface_and_far_points():
    on_fruit = np.array([[0.5 - 0.01, 0.0, 0.3], [0.5, 0.0, 0.31]])
    near = np.array([[0.5, 0.03, 0.3]])
    far = np.array([[0.5, 0.5, 0.3], [1.2, 0.0, 0.3]])
    kept = obstacle_points(np.vstack([on_fruit, near, far]), T0)
    assert kept.tolist() == near.tolist()


def test_grasp_pose_applies_roll_and_offset():
    t = PickTarget(0, "fruit", [0.5, 0.0, 0.3], [1.0, 0.0, 0.0], roll_deg=90.0,
                   grasp_offset_m=0.005)  # fmt: skip
    T = grasp_pose(t)
    assert T[:3, 0] == pytest.approx([0.0, 0.0, 1.0], abs=1e-12)  # fingers close vertically
    assert T[:3, 3] == pytest.approx([0.5, 0.0, 0.3] + 0.005 * T[:3, 1])


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("roll_deg", 200.0, r"roll_deg must be in \[-180, 180\]"),
        ("twist_sign", 0, "twist_sign must be"),
        ("grasp_offset_m", 0.05, r"grasp_offset_m must be in \[-0.02, 0.02\]"),
    ],
)
def test_bad_grasp_choices_are_refused(field, value, message):
    with pytest.raises(ConfigError, match=message):
        PickTarget(0, "fruit", [0.5, 0.0, 0.3], [1.0, 0.0, 0.0], **{field: value})


def test_bad_points_and_settings_are_refused():
    with pytest.raises(ConfigError, match=r"\(N, 3\) metres"):
        plan_approach(T0, np.zeros((4, 2)))
    with pytest.raises(ConfigError, match="rolls_deg is empty"):
        plan_approach(T0, SIDE, rolls_deg=())
    with pytest.raises(ConfigError, match="push_m and rigid_margin_m must be >= 0"):
        plan_approach(T0, SIDE, push_m=-0.001)
    with pytest.raises(ConfigError, match="pad_half_m must be 3 half sizes"):
        GripperGeometry(pad_half_m=(0.004, 0.0, 0.03))


def test_the_simulated_gripper_is_built_from_the_shared_geometry():
    pytest.importorskip("mujoco")
    from pickpoint.robot.sim import HarvestWorld

    w = HarvestWorld([], settle_s=0.0)
    pad = w.model.geom_size[w.pad_geom[0]]
    assert pad.tolist() == pytest.approx(list(DEFAULT_GRIPPER.pad_half_m))


def test_a_leaf_across_the_approach_line_blocks_every_roll():
    # a 6 x 6 cm leaf 4 cm in front of the fruit, facing the camera: no roll gets the hand past
    ys, zs = np.meshgrid(np.linspace(-0.03, 0.03, 31), np.linspace(0.27, 0.33, 31))
    leaf = np.column_stack([np.full(ys.size, 0.46), ys.ravel(), zs.ravel()])
    plan = plan_approach(T0, leaf, start_back_m=0.4)
    assert plan.margin_m < -0.002 and plan.alternative is None
    assert all(m < 0 for *_, m in plan.tried)


def test_the_alternative_is_another_passing_way_in():
    plan = plan_approach(T0, SIDE)
    alt = plan.alternative
    assert alt is not None and alt.target_id == T0.target_id
    turn = abs((alt.roll_deg - plan.target.roll_deg + 90.0) % 180.0 - 90.0)
    assert turn >= 30.0 or abs(alt.grasp_offset_m - plan.target.grasp_offset_m) >= 0.004
    margins = {(r, s, o): m for r, s, o, m in plan.tried}
    assert margins[(alt.roll_deg, alt.twist_sign, alt.grasp_offset_m)] >= 0.0
