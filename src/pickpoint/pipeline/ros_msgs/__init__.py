"""ROS 2 message definitions that the ``rosbags`` typestores lack, shipped as package data.

``vision_msgs`` 4.x (the release in ROS 2 Humble and Jazzy) is not among the message packages
``rosbags`` knows, so its definitions travel here as ``.msg`` text, one file per type, with the
field names and types of the ROS package (their RIHS01 type hashes are checked against the
ones ROS generates, in ``tests/pipeline/test_ros.py``). :func:`pickpoint.pipeline.ros.typestore`
registers them on top of ``rosbags.typesys.Stores.ROS2_HUMBLE``.
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources

__all__ = ["VISION_MSGS", "definitions"]

#: The vision_msgs types shipped here (ROS 2 names ``vision_msgs/msg/<Name>``).
VISION_MSGS = (
    "Point2D",
    "Pose2D",
    "BoundingBox2D",
    "BoundingBox3D",
    "ObjectHypothesis",
    "ObjectHypothesisWithPose",
    "Detection2D",
    "Detection2DArray",
    "Detection3D",
    "Detection3DArray",
    "VisionClass",
    "LabelInfo",
)


@lru_cache(maxsize=1)
def definitions() -> dict[str, str]:
    """``{"vision_msgs/msg/<Name>": ".msg text"}`` for every type in :data:`VISION_MSGS`."""
    root = resources.files(__name__)
    return {
        f"vision_msgs/msg/{name}": root.joinpath(f"{name}.msg").read_text(encoding="utf-8")
        for name in VISION_MSGS
    }
