"""The harvest loop's robot side (seed 002 §2.4, §3.4): arm/gripper protocol, planner, approach
clearance, harvest log. The MuJoCo simulation and the ``harvest-sim`` closed loop that drive
them live in :mod:`pickpoint.robot.sim`; docs/robot.md says what exists.
"""
