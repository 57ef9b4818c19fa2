# vision_msgs/ObjectHypothesisWithPose (vision_msgs 4.x: ROS 2 Humble, Jazzy). Field names and types are those of
# the ROS package; tests/pipeline/test_ros.py checks the RIHS01 type hash against it.

ObjectHypothesis hypothesis
geometry_msgs/PoseWithCovariance pose
