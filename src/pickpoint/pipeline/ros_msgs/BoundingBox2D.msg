# vision_msgs/BoundingBox2D (vision_msgs 4.x: ROS 2 Humble, Jazzy). Field names and types are those of
# the ROS package; tests/pipeline/test_ros.py checks the RIHS01 type hash against it.

# Pixels; center.theta is the rotation about the centre (0: axis-aligned).
vision_msgs/Pose2D center
float64 size_x
float64 size_y
