"""Frames from a live Intel RealSense camera through ``pyrealsense2`` (optional).

``pyrealsense2`` is not a dependency of pickpoint: it is imported when this source is opened,
and its absence, or no camera attached, is a :class:`~pickpoint.errors.PickpointError` that says
what to do. Depth is aligned to the colour camera by librealsense (``rs.align``), so the rig
is the colour stream's intrinsics with the device's depth scale (registered depth).
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import FileFormatError, PickpointError
from pickpoint.rgbd.camera import CameraRig, Intrinsics
from pickpoint.rgbd.sources.base import SourceItem

__all__ = ["RealSenseError", "RealSenseSource"]

_INSTALL = "pip install pyrealsense2"


class RealSenseError(PickpointError):
    """No ``pyrealsense2``, no camera attached, or the camera failed to start or stream."""


def _import_rs() -> Any:
    try:
        import pyrealsense2 as rs
    except ImportError:
        raise RealSenseError(
            f"the RealSense source needs pyrealsense2, which is not installed: {_INSTALL} "
            "(and attach a camera); recordings of one can be read as .bag/.mcap files"
        ) from None
    return rs


class RealSenseSource:
    """Aligned colour + depth frames from a RealSense camera.

    Args:
        serial: the camera's serial number; None takes the only one attached (several
            attached: an error listing them).
        width, height, fps: stream settings of both streams.
        max_frames: stop after this many frames (None: until the caller stops, e.g. Ctrl-C).
        rig: replaces the device's intrinsics (a :class:`CameraRig` or a rig file).
        timeout_ms: longest wait for one frame.

    Attributes:
        rig: colour intrinsics and depth scale from the device (or the one given).
        T_base_camera: None (a live camera carries no hand-eye; pass ``--hand-eye``).
        stats: ``{"frames": n}``, counting as frames arrive.

    ``len()`` raises ``TypeError`` unless ``max_frames`` is given: a live stream has no length.

    Raises:
        RealSenseError: pyrealsense2 missing, no device, the serial not attached.
    """

    T_base_camera = None

    def __init__(
        self,
        serial: str | None = None,
        width: int = 640,
        height: int = 480,
        fps: int = 30,
        max_frames: int | None = None,
        rig: CameraRig | str | Path | None = None,
        timeout_ms: int = 5000,
    ) -> None:
        self._rs = rs = _import_rs()
        serials = [d.get_info(rs.camera_info.serial_number) for d in rs.context().query_devices()]
        if not serials:
            raise RealSenseError(
                "no RealSense device attached (pyrealsense2 found none); connect one, or read a "
                "recording (.bag/.mcap) instead"
            )
        if serial is not None and serial not in serials:
            raise RealSenseError(
                f"no RealSense camera with serial {serial}; attached: {', '.join(serials)}"
            )
        if serial is None and len(serials) > 1:
            raise RealSenseError(
                f"several RealSense cameras attached ({', '.join(serials)}); pick one with "
                "realsense:<serial>"
            )
        self.serial = serial or serials[0]
        self.size, self.fps, self.max_frames = (int(width), int(height)), int(fps), max_frames
        self.timeout_ms = int(timeout_ms)
        self.notes: list[str] = []
        self.stats = {"frames": 0}
        self._pipeline: Any = None
        self._rig_given = rig if isinstance(rig, CameraRig) or rig is None else CameraRig.load(rig)
        self._rig: CameraRig | None = self._rig_given

    def _start(self) -> None:
        rs = self._rs
        pipeline, config = rs.pipeline(), rs.config()
        config.enable_device(self.serial)
        w, h = self.size
        config.enable_stream(rs.stream.depth, w, h, rs.format.z16, self.fps)
        config.enable_stream(rs.stream.color, w, h, rs.format.rgb8, self.fps)
        try:
            profile = pipeline.start(config)
        except RuntimeError as exc:
            raise RealSenseError(
                f"RealSense {self.serial} did not start {w}x{h} @ {self.fps} Hz ({exc})"
            ) from None
        self._pipeline = pipeline
        self._align = rs.align(rs.stream.color)
        if self._rig_given is None:
            color = profile.get_stream(rs.stream.color).as_video_stream_profile()
            i = color.get_intrinsics()
            intr = Intrinsics.from_realsense(
                {
                    "fx": i.fx,
                    "fy": i.fy,
                    "ppx": i.ppx,
                    "ppy": i.ppy,
                    "width": i.width,
                    "height": i.height,
                    "coeffs": list(i.coeffs),
                }
            )
            scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
            self._rig = CameraRig(intr, depth_scale=scale)

    @property
    def rig(self) -> CameraRig | None:
        if self._rig is None:
            self._start()
        return self._rig

    def __len__(self) -> int:
        if self.max_frames is None:
            raise TypeError("a live RealSense stream has no length (give max_frames)")
        return int(self.max_frames)

    def __iter__(self) -> Iterator[SourceItem]:
        if self._pipeline is None:
            self._start()
        rs = self._rs
        rig = self.rig
        n = 0
        try:
            while self.max_frames is None or n < self.max_frames:
                try:
                    frames = self._pipeline.wait_for_frames(self.timeout_ms)
                except RuntimeError as exc:
                    raise RealSenseError(
                        f"RealSense {self.serial}: no frame within {self.timeout_ms} ms ({exc})"
                    ) from None
                frames = self._align.process(frames)
                color, depth = frames.get_color_frame(), frames.get_depth_frame()
                if not color or not depth:
                    continue
                stamp = int(round(float(frames.get_timestamp()) * 1e6))  # ms -> ns
                c = np.array(color.get_data(), dtype=np.uint8, copy=True)
                d = np.array(depth.get_data(), dtype=np.uint16, copy=True)
                fid = f"f{n:06d}_{stamp}"
                yield SourceItem(
                    fid,
                    f"realsense:{self.serial}@{stamp}",
                    stamp,
                    partial(_frame, c, d, rig, fid, rs),
                )
                n += 1
                self.stats["frames"] = n
        finally:
            self.close()

    def close(self) -> None:
        """Stop the camera's streams (iteration does it when it ends)."""
        if self._pipeline is not None:
            try:
                self._pipeline.stop()
            except RuntimeError:
                pass
            self._pipeline = None


def _frame(color: np.ndarray, raw: np.ndarray, rig: CameraRig | None, fid: str, rs: Any) -> Any:
    from pickpoint.rgbd.frame import RGBDFrame

    scale = rig.depth_scale if rig else 0.001
    depth = raw
    if scale != 0.001:
        mm = raw.astype(np.float64) * (scale / 0.001)
        if mm.max(initial=0) > np.iinfo(np.uint16).max:
            raise FileFormatError(f"{fid}: depth exceeds 65.535 m after scaling by {scale}")
        depth = np.rint(mm).astype(np.uint16)
    return RGBDFrame(color, depth, rig, fid)
