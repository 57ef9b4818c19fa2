# vision_msgs/Detection3D (vision_msgs 4.x: ROS 2 Humble, Jazzy). Field names and types are those of
# the ROS package; tests/pipeline/test_ros.py checks the RIHS01 type hash against it.

std_msgs/Header header
ObjectHypothesisWithPose[] results
BoundingBox3D bbox
string id
