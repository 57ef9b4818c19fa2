"""Frame discovery of files and folders; moved to :mod:`pickpoint.rgbd.sources.files` (kept
here for callers of the earlier location). New code uses :func:`pickpoint.rgbd.sources.open_source`.
"""

from pickpoint.rgbd.sources.files import FrameSpec, discover

__all__ = ["FrameSpec", "discover"]
