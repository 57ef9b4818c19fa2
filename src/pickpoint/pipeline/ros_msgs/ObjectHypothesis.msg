# vision_msgs/ObjectHypothesis (vision_msgs 4.x: ROS 2 Humble, Jazzy). Field names and types are those of
# the ROS package; tests/pipeline/test_ros.py checks the RIHS01 type hash against it.

string class_id
float64 score
