"""The frame-source interface: what every command that takes frames iterates over.

A source yields :class:`SourceItem` s: a frame's identity (``frame_id``, ``origin``, sensor time)
and a lazy :meth:`SourceItem.load` that returns the frame (an :class:`~pickpoint.rgbd.RGBDFrame`,
or a colour-only (H, W, 3) RGB array / (H, W, 4) RGB-D array). Reading a frame's bytes and
decoding them are separate, so that a frame that cannot be decoded is one failure the caller
counts, not the end of the source. The source also carries what it knows about the sensor: the
camera rig (from a rig file, ROS ``CameraInfo`` or the device) and the hand-eye transform
``T_base_camera`` (from ``/tf``), both None when unknown.

:func:`open_source` picks the source for a path or name; docs/robot-io.md has the rules.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

from pickpoint.errors import ConfigError, FileFormatError, PickpointError

if TYPE_CHECKING:
    import numpy as np

    from pickpoint.rgbd.camera import CameraRig
    from pickpoint.rgbd.frame import RGBDFrame

__all__ = ["FrameSource", "SourceItem", "open_source"]


@dataclass(frozen=True)
class SourceItem:
    """One frame of a source, not yet decoded.

    Attributes:
        frame_id: unique within the source and filename-safe (results are written as
            ``<frame_id>.json``): a file stem, or ``f000123_<stamp_ns>`` for a recording.
        origin: where the frame came from, for messages: a path, or
            ``"rec.mcap:/camera/color/image_raw@<stamp_ns>"``.
        stamp_ns: sensor time in nanoseconds (the colour image's ROS header stamp, the
            device's timestamp), None for files.
        loader: returns the frame; called by :meth:`load`.
        no_depth_hint: said in front of a model's "needs depth" refusal for a frame that has
            no depth (e.g. "no depth file for this frame").

    Example:
        >>> import numpy as np
        >>> item = SourceItem("a", "a.png", None, lambda: np.zeros((2, 2, 3), np.uint8))
        >>> item.load().shape
        (2, 2, 3)
    """

    frame_id: str
    origin: str
    stamp_ns: int | None = None
    loader: Callable[[], Any] | None = field(default=None, repr=False, compare=False)
    no_depth_hint: str | None = field(default=None, repr=False, compare=False)

    def load(self) -> RGBDFrame | np.ndarray:
        """Decode the frame.

        Raises:
            PickpointError: a frame that cannot be decoded (the message names it); a caller
                that processes many frames counts it and goes on.
        """
        if self.loader is None:
            raise PickpointError(f"{self.origin}: this item has no loader")
        return self.loader()


@runtime_checkable
class FrameSource(Protocol):
    """An iterable of :class:`SourceItem` with what the source knows about the sensor.

    Attributes:
        rig: camera rig (intrinsics, depth scale) from a rig file, ``CameraInfo`` or the
            device; None when unknown (no 3D then).
        T_base_camera: (4, 4) hand-eye transform from ``/tf``/``/tf_static`` when the
            recording has the chain, validated by
            :func:`~pickpoint.rgbd.transforms.check_rigid_transform`; else None.
        stats: counts, e.g. ``{"frames": n, "paired": n, "unpaired_color": a,
            "unpaired_depth": b}``.

    Sources may also carry ``notes`` (a list of one-line remarks, e.g. "depth assumed
    registered to colour"), which ``pickpoint detect`` prints once.
    """

    rig: CameraRig | None
    T_base_camera: np.ndarray | None
    stats: dict[str, int]

    def __iter__(self) -> Iterator[SourceItem]: ...

    def __len__(self) -> int:
        """Number of frames when known up front; a live source raises ``TypeError``."""
        ...


def _check_tolerance(tolerance_ms: float) -> float:
    try:
        tol = float(tolerance_ms)
    except (TypeError, ValueError):
        raise ConfigError(
            f"tolerance_ms must be a number of milliseconds, got {tolerance_ms!r}"
        ) from None
    if not math.isfinite(tol) or tol < 0:
        raise ConfigError(f"tolerance_ms must be finite and >= 0, got {tolerance_ms!r}")
    return tol


def open_source(
    source: str | Path,
    depth: str | Path | None = None,
    color_topic: str | None = None,
    depth_topic: str | None = None,
    info_topic: str | None = None,
    base_frame: str | None = None,
    camera_frame: str | None = None,
    tolerance_ms: float = 20.0,
    *,
    rig: CameraRig | str | Path | None = None,
) -> FrameSource:
    """The frame source of ``source``.

    Dispatch:
        * ``"realsense"`` or ``"realsense:<serial>"`` (and no such file) ->
          :class:`~pickpoint.rgbd.sources.realsense.RealSenseSource`;
        * a ROS 1 ``.bag``, a ROS 2 bag folder (``metadata.yaml``, sqlite3 or mcap storage),
          a ``.mcap`` or ``.db3`` file -> :class:`~pickpoint.rgbd.sources.rosbag.RosbagSource`;
        * a colour image (with ``depth``), or a folder of frames ->
          :class:`~pickpoint.rgbd.sources.files.FolderSource` (the file rules of
          :func:`~pickpoint.rgbd.sources.files.discover`).

    Args:
        source: path, or ``realsense[:serial]``.
        depth: depth file for a single colour image.
        color_topic, depth_topic, info_topic: recording topics (auto-picked when there is
            exactly one colour / depth candidate; ``CameraInfo`` beside the colour topic).
        base_frame: tf frame of the robot base; with it, ``T_base_camera`` comes from
            ``/tf``/``/tf_static``.
        camera_frame: tf frame of the camera (default: the colour images' ``frame_id``).
        tolerance_ms: colour/depth pairing tolerance on header stamps.
        rig: a rig (or rig file) that replaces the one the source would find (``rig.yaml``
            beside the frames, ``CameraInfo``, the device's intrinsics).

    Raises:
        FileFormatError: source missing or not readable, options that do not fit it (topics
            for a folder, ``depth`` for a recording), topics that are not there.
        ConfigError: a bad ``tolerance_ms``.
    """
    tol = _check_tolerance(tolerance_ms)
    text = str(source)
    path = Path(source)
    bag_options = {
        "--color-topic": color_topic,
        "--depth-topic": depth_topic,
        "--info-topic": info_topic,
        "--base-frame": base_frame,
        "--camera-frame": camera_frame,
    }
    given = [k for k, v in bag_options.items() if v is not None]
    if (text == "realsense" or text.startswith("realsense:")) and not path.exists():
        from pickpoint.rgbd.sources.realsense import RealSenseSource

        if depth is not None or given:
            extra = ["--depth"] if depth is not None else given
            verb = "is" if len(extra) == 1 else "are"
            raise FileFormatError(f"{', '.join(extra)} {verb} not for a RealSense camera")
        serial = text.split(":", 1)[1] if ":" in text else None
        return RealSenseSource(serial=serial or None, rig=rig)

    from pickpoint.rgbd.sources._bagio import is_bag_path

    if is_bag_path(path):
        from pickpoint.rgbd.sources.rosbag import RosbagSource

        if depth is not None:
            raise FileFormatError(
                f"--depth goes with a single colour image; {path} is a recording (pick its "
                "depth with --depth-topic)"
            )
        return RosbagSource(
            path,
            color_topic=color_topic,
            depth_topic=depth_topic,
            info_topic=info_topic,
            base_frame=base_frame,
            camera_frame=camera_frame,
            tolerance_ms=tol,
            rig=rig,
        )
    from pickpoint.rgbd.sources.files import FolderSource

    source_obj = FolderSource(source, depth, rig=rig)  # "source not found" first
    if given:
        verb = "is" if len(given) == 1 else "are"
        raise FileFormatError(
            f"{', '.join(given)} {verb} for ROS recordings (.bag, .mcap, a ROS 2 bag folder); "
            f"{path} is an image file or folder"
        )
    return source_obj
