"""The robot room: calibration, obstacle monitoring and (later) the arm, planner and simulation.

``pickpoint.robot.calibration`` (seed 002 §2.3) and ``pickpoint.robot.obstacles`` (seed 002
§2.2.1) depend on ``pickpoint.rgbd`` geometry only and never on models (DESIGN.md, Rooms).
"""
