"""Camera messages of one frame: colour and depth ``sensor_msgs/Image``, ``CameraInfo``, tf.

:func:`frame_to_ros2` gives what :class:`~pickpoint.pipeline.ros.ResultBagWriter` records beside
each result (``/camera/color/image_raw`` ``rgb8``, ``/camera/depth/image_raw`` ``16UC1``
millimetres, and their ``camera_info`` when a rig is known); :func:`camera_info` the
``sensor_msgs/CameraInfo`` of an :class:`~pickpoint.rgbd.camera.Intrinsics`; ``_transform`` the
``geometry_msgs/TransformStamped`` of a 4x4 transform for ``/tf_static``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pickpoint.errors import ShapeError
from pickpoint.pipeline.ros.types import (
    TOPIC_COLOR,
    TOPIC_COLOR_INFO,
    TOPIC_DEPTH,
    TOPIC_DEPTH_INFO,
    _check_stamp,
    _header,
    _t,
)
from pickpoint.rgbd.camera import CameraRig, Intrinsics
from pickpoint.rgbd.frame import RGBDFrame

__all__ = ["camera_info", "frame_to_ros2"]


def camera_info(intrinsics: Intrinsics, stamp_ns: int, frame_id: str) -> Any:
    """``sensor_msgs/CameraInfo`` of ``intrinsics``: K, P = [K | 0], R = I, D = the
    distortion coefficients as given (``plumb_bob`` for up to 5, ``rational_polynomial`` for
    more), no binning or ROI. :meth:`Intrinsics.from_ros_camera_info` reads it back unchanged.
    """
    k = intrinsics.K
    p = np.zeros((3, 4))
    p[:, :3] = k
    d = np.asarray(intrinsics.distortion, np.float64)
    roi = _t("sensor_msgs/msg/RegionOfInterest")(
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    return _t("sensor_msgs/msg/CameraInfo")(
        header=_header(_check_stamp(stamp_ns), frame_id),
        height=intrinsics.height,
        width=intrinsics.width,
        distortion_model="plumb_bob" if d.size <= 5 else "rational_polynomial",
        d=d,
        k=k.ravel(),
        r=np.eye(3).ravel(),
        p=p.ravel(),
        binning_x=0,
        binning_y=0,
        roi=roi,
    )


def _image(header: Any, pixels: np.ndarray, encoding: str) -> Any:
    h, w = pixels.shape[:2]
    data = np.ascontiguousarray(pixels).view(np.uint8).reshape(-1)
    return _t("sensor_msgs/msg/Image")(
        header=header,
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=data.size // h,
        data=data,
    )


def _default_depth_frame(camera_frame: str) -> str:
    if "color" in camera_frame:
        return camera_frame.replace("color", "depth")
    return f"{camera_frame}_depth"


def frame_to_ros2(
    frame: RGBDFrame | np.ndarray,
    stamp_ns: int,
    camera_frame: str = "camera_color_optical_frame",
    depth_frame: str | None = None,
    rig: CameraRig | None = None,
) -> dict[str, Any]:
    """The camera messages of one frame: colour ``sensor_msgs/Image`` ``rgb8``, depth
    ``16UC1`` (millimetres, 0 = no reading; little-endian) and a ``CameraInfo`` for each when
    a rig is known (``frame.rig``, else ``rig``). Depth registered to colour has the colour
    frame and intrinsics; otherwise its own frame (``depth_frame``, default the camera frame
    with ``color`` -> ``depth``) and the rig's depth intrinsics. ``frame`` may also be a colour
    array (H, W, >=3) uint8 (colour only; a 4-channel R, G, B, D image's fourth channel is an
    8-bit depth code, not metric, and is not written)."""
    stamp = _check_stamp(stamp_ns)
    depth_frame = depth_frame or _default_depth_frame(camera_frame)
    cam = _header(stamp, camera_frame)
    if not isinstance(frame, RGBDFrame):
        color = np.asarray(frame)
        if color.ndim != 3 or color.shape[2] < 3 or color.dtype != np.uint8:
            raise ShapeError(
                f"frame must be an RGBDFrame or an (H, W, 3) uint8 RGB image, got "
                f"{getattr(color, 'shape', None)} {getattr(color, 'dtype', None)}"
            )
        msgs = {TOPIC_COLOR: _image(cam, color[..., :3], "rgb8")}
        if rig is not None:
            rig.color.check_image(color.shape, "colour image")
            msgs[TOPIC_COLOR_INFO] = camera_info(rig.color, stamp, camera_frame)
        return msgs
    rig = frame.rig or rig
    registered = rig is None or rig.is_registered
    dep = cam if registered else _header(stamp, depth_frame)
    msgs = {
        TOPIC_COLOR: _image(cam, frame.color, "rgb8"),
        TOPIC_DEPTH: _image(dep, frame.depth.astype("<u2", copy=False), "16UC1"),
    }
    if rig is not None:
        rig.color.check_image(frame.color.shape, "colour image")
        rig.depth_intrinsics.check_image(frame.depth.shape, "depth image")
        msgs[TOPIC_COLOR_INFO] = camera_info(rig.color, stamp, camera_frame)
        msgs[TOPIC_DEPTH_INFO] = camera_info(
            rig.color if registered else rig.depth_intrinsics,
            stamp,
            camera_frame if registered else depth_frame,
        )
    return msgs


def _transform(T: np.ndarray, parent: str, child: str, stamp_ns: int) -> Any:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    t = T[:3, 3]
    tf = _t("geometry_msgs/msg/Transform")(
        translation=_t("geometry_msgs/msg/Vector3")(x=float(t[0]), y=float(t[1]), z=float(t[2])),
        rotation=_t("geometry_msgs/msg/Quaternion")(x=float(x), y=float(y), z=float(z), w=float(w)),
    )
    return _t("geometry_msgs/msg/TransformStamped")(
        header=_header(stamp_ns, parent), child_frame_id=child, transform=tf
    )
