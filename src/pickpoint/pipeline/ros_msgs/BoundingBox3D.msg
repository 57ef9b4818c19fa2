# vision_msgs/BoundingBox3D (vision_msgs 4.x: ROS 2 Humble, Jazzy). Field names and types are those of
# the ROS package; tests/pipeline/test_ros.py checks the RIHS01 type hash against it.

geometry_msgs/Pose center
geometry_msgs/Vector3 size
