"""The harvest loop's robot side (seed 002 §2.4, §3.4): arm/gripper protocol, planner, harvest log.

The physics simulation and the ``harvest-sim`` closed loop that drive these are not built yet;
docs/robot.md says what exists.
"""
