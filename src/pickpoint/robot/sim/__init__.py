"""MuJoCo simulation of the harvest loop (seed 002 §2.4): a physics world with hanging fruits,
leaves and a two-finger gripper (:mod:`.mujoco_world`), and the protocol's ``Arm`` and
``Gripper`` on top of it (:mod:`.mujoco_robot`). docs/robot.md, "The MuJoCo simulation"."""

from pickpoint.robot.sim.mujoco_robot import MujocoArm, MujocoGripper
from pickpoint.robot.sim.mujoco_world import HarvestWorld, SimFruit, SimLeaf, SimStem

__all__ = ["HarvestWorld", "MujocoArm", "MujocoGripper", "SimFruit", "SimLeaf", "SimStem"]
