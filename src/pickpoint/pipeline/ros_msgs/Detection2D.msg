# vision_msgs/Detection2D (vision_msgs 4.x: ROS 2 Humble, Jazzy). Field names and types are those of
# the ROS package; tests/pipeline/test_ros.py checks the RIHS01 type hash against it.

std_msgs/Header header
ObjectHypothesisWithPose[] results
BoundingBox2D bbox
string id
