"""The MuJoCo harvest simulation (pickpoint.robot.sim; docs/robot.md, "The MuJoCo simulation")."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from pickpoint.errors import ConfigError  # noqa: E402
from pickpoint.robot.harvest.interfaces import Arm, Gripper, PickTarget  # noqa: E402
from pickpoint.robot.harvest.planner import PickConfig, PickPlanner  # noqa: E402
from pickpoint.robot.sim import HarvestWorld, MujocoArm, MujocoGripper, SimFruit, SimLeaf  # noqa: E402
from pickpoint.robot.sim.mujoco_world import FORCE_RANGE_N, TWIST_RANGE_DEG  # noqa: E402

CENTRE = (0.55, 0.0, 0.35)


def _world(detach_force_n=None, leaves=(), seed=1) -> HarvestWorld:
    return HarvestWorld([SimFruit(CENTRE, detach_force_n=detach_force_n)], leaves, seed=seed)


def _target(world: HarvestWorld) -> PickTarget:
    c = world.fruit_pose(0)[:3, 3]
    return PickTarget(0, "fruit", c, np.array([1.0, 0.0, 0.0]), diameter_m=0.025)


def _harvest(world: HarvestWorld, config: PickConfig | None = None):
    arm, gripper = MujocoArm(world), MujocoGripper(world)
    return PickPlanner(arm, gripper, config or PickConfig(), clock=lambda: world.time_s).harvest(
        [_target(world)]
    ), arm


def test_mjcf_compiles_with_the_documented_parts():
    w = _world()
    assert isinstance(MujocoArm(w), Arm) and isinstance(MujocoGripper(w), Gripper)
    assert w.model.nmocap == 1 and w.model.nu == 2 and w.model.nsensor == 2
    assert w.model.neq == 2  # hand weld + one pedicel
    assert TWIST_RANGE_DEG[0] <= w.fruits[0].detach_twist_deg <= TWIST_RANGE_DEG[1]
    assert FORCE_RANGE_N[0] <= w.fruits[0].detach_force_n <= FORCE_RANGE_N[1]


def test_fruit_hangs_still_while_attached():
    w = _world()
    p0 = w.fruit_pose(0)[:3, 3].copy()
    assert abs(p0[2] - CENTRE[2]) < 0.002  # sag of m g / ~110 N/m = 1.3 mm
    w.step(int(round(1.0 / w.timestep)))
    assert w.fruit_attached(0)
    assert np.linalg.norm(w.fruit_pose(0)[:3, 3] - p0) < 0.001
    assert w.tension_n[0] == pytest.approx(0.015 * 9.81, rel=0.02)  # it carries its weight


def test_close_on_fruit_stays_under_the_cap():
    w = _world()
    arm, gripper = MujocoArm(w), MujocoGripper(w)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]])
    T[:3, 3] = w.fruit_pose(0)[:3, 3] - [0.1, 0, 0]
    assert arm.move_linear(T, 0.25, 5.0).reached
    assert gripper.open(0.035, 3.0).done
    T[:3, 3] += [0.1, 0, 0]
    assert arm.move_linear(T, 0.05, 5.0).reached
    peak = 0.0
    w.set_finger_force_limit(10.0)
    g = gripper.close(10.0, 3.0)
    for _ in range(200):
        w.step(1)
        peak = max(peak, gripper.forces().grip_n)
    assert g.holding and not g.saturated
    assert g.force_n == pytest.approx(10.0, abs=0.5) and peak <= 10.5
    assert g.width_m == pytest.approx(0.025, abs=0.003)


def test_isolated_fruit_is_picked_on_the_first_attempt():
    recs, arm = _harvest(_world(), PickConfig(release_after_pick=False))
    assert [(r.attempt, r.success, r.cause) for r in recs] == [(1, True, None)]
    w = arm.world
    assert not w.fruit_attached(0)
    left, right = w.pad_contacts()
    assert 0 in left and 0 in right  # still held between the pads
    tcp = arm.pose()[:3, 3]
    assert np.linalg.norm(w.fruit_pose(0)[:3, 3] - tcp) < 0.01  # carried back to the pre-grasp
    assert recs[0].max_force_n == pytest.approx(6.0, abs=0.3)  # PickConfig.grip_force_n
    assert 4.0 < recs[0].duration_s < 10.0  # simulated seconds


def test_strong_pedicel_fails_twice_and_stays_attached():
    recs, arm = _harvest(_world(detach_force_n=50.0))
    assert [(r.attempt, r.success, r.cause) for r in recs] == [
        (1, False, "not_detached"),
        (2, False, "not_detached"),
    ]
    assert arm.world.fruit_attached(0)
    assert np.linalg.norm(arm.world.fruit_pose(0)[:3, 3] - CENTRE) < 0.003


def test_leaf_on_the_approach_line_is_a_collision():
    recs, arm = _harvest(_world(leaves=[SimLeaf((0.49, 0.0, 0.35))]))
    assert [r.cause for r in recs] == ["collision", "collision"]
    assert len(arm.contacts) == 2 and all("leaf0" in c for c in arm.contacts)
    assert arm.world.fruit_attached(0)


def test_same_seed_same_records():
    a, _ = _harvest(_world(seed=7))
    b, _ = _harvest(_world(seed=7))
    assert a == b and a[0].success


def test_finger_guard_stops_a_motion_at_its_force():
    world = _world()
    arm, gripper = MujocoArm(world, finger_guard_n=3.0), MujocoGripper(world)
    target = _target(world)
    planner = PickPlanner(arm, gripper, PickConfig(), clock=lambda: world.time_s)
    recs = planner.harvest([target])  # the 6 N grip is over the 3 N guard: every pull stops
    assert [r.cause for r in recs] == ["not_detached", "not_detached"]
    assert any("at the guard 3.0 N" in c for c in arm.contacts)
    with pytest.raises(ConfigError, match="finger_guard_n must be a finite number > 0"):
        MujocoArm(world, finger_guard_n=0.0)
