"""Frame sources: files and folders, ROS 1/2 recordings (bag, sqlite3, MCAP), RealSense.

One interface (:class:`FrameSource`, an iterable of :class:`SourceItem`) behind every command
that takes frames; :func:`open_source` picks the source for a path or ``realsense[:serial]``.
docs/robot-io.md describes reading recordings: topics, pairing, rig and hand-eye from a bag.

Example:
    >>> from pickpoint.rgbd.sources import open_source
    >>> src = open_source("recording.mcap", base_frame="base_link")  # doctest: +SKIP
    >>> for item in src:  # doctest: +SKIP
    ...     frame = item.load()  # an RGBDFrame with the rig from CameraInfo
"""

from pickpoint.rgbd.sources.base import FrameSource, SourceItem, open_source
from pickpoint.rgbd.sources.files import FolderSource, FrameSpec, discover

__all__ = [
    "FolderSource",
    "FrameSource",
    "FrameSpec",
    "RealSenseSource",
    "RosbagSource",
    "SourceItem",
    "bag_info",
    "discover",
    "open_source",
]


def __getattr__(name: str):
    """The recording and camera sources load rosbags / pyrealsense2 only when used."""
    if name in ("RosbagSource", "bag_info"):
        from pickpoint.rgbd.sources import rosbag

        return getattr(rosbag, name)
    if name == "RealSenseSource":
        from pickpoint.rgbd.sources.realsense import RealSenseSource

        return RealSenseSource
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
