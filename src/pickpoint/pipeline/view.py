"""Optional 3D viewer output: frames and results logged into a Rerun recording (``.rrd``).

Needs the optional package ``rerun-sdk`` (``pip install rerun-sdk``; not a pickpoint dependency:
its wheel is about 170 MB, plus pyarrow). Open the file with ``rerun out.rrd`` (the viewer
ships in the same package) or in the web viewer.

What one :meth:`RerunLogger.log` writes, on the timeline ``frame`` (and ``ros_time`` when a
stamp is given), in the camera optical frame (x right, y down, z forward, metres):

==========================  ===================================================================
entity                      content
==========================  ===================================================================
``world/camera``            pinhole camera (colour intrinsics)
``world/camera/color``      the colour image
``world/camera/depth``      the depth image (millimetres, ``meter=1000``)
``world/camera/boxes``      2D boxes, labelled class, confidence and harvest order
``world/camera/points``     2D named points (pixels), labelled with the point name
``world/cloud``             the back-projected depth (registered to colour), coloured,
                            subsampled to at most ``max_points``
``world/points/<point>``    3D named points, one entity per point name, labelled
==========================  ===================================================================

Rerun's image space has the pixel corner at 0 (as :class:`~pickpoint.pipeline.HarvestResult`);
OpenCV intrinsics put pixel centres at integers, so the pinhole's principal point is
``(cx + 0.5, cy + 0.5)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError, PickpointError
from pickpoint.pipeline.result import HarvestResult
from pickpoint.rgbd.camera import CameraRig
from pickpoint.rgbd.frame import RGBDFrame
from pickpoint.rgbd.geometry import point_cloud

__all__ = ["RERUN_INSTALL", "RerunLogger", "ViewerUnavailableError"]

RERUN_INSTALL = "pip install rerun-sdk"


class ViewerUnavailableError(PickpointError, ImportError):
    """The optional package ``rerun-sdk`` is not installed."""


def _rerun() -> Any:
    try:
        import rerun as rr
    except ImportError:
        raise ViewerUnavailableError(
            "the 3D viewer output (--view) needs the optional package rerun-sdk (about 170 MB "
            f"with pyarrow); install it with `{RERUN_INSTALL}` and open the file with "
            "`rerun out.rrd`"
        ) from None
    return rr


class RerunLogger:
    """Log frames and results into a Rerun recording file (see the module docstring).

    Args:
        path: the ``.rrd`` file to write (replaced if it exists).
        max_points: at most this many points of the depth cloud per frame (every k-th valid
            pixel, k the smallest stride that fits).
        rig: rig for frames that carry none (without one there is no camera, cloud or 3D).
        application_id: the recording's application id in the viewer.

    Raises:
        ViewerUnavailableError: ``rerun-sdk`` is not installed (the message says how to).

    Example:
        >>> with RerunLogger("run.rrd") as view:  # doctest: +SKIP
        ...     view.log(frame, perceive(frame))
    """

    def __init__(
        self,
        path: str | Path,
        max_points: int = 100_000,
        rig: CameraRig | None = None,
        application_id: str = "pickpoint",
    ) -> None:
        rr = _rerun()
        if isinstance(max_points, bool) or not isinstance(max_points, int) or max_points < 1:
            raise ConfigError(f"max_points must be a positive integer, got {max_points!r}")
        self.path = Path(path)
        self.max_points = max_points
        self.rig = rig
        self.frames_logged = 0
        self._rr = rr
        self._rec = rr.RecordingStream(application_id)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._rec.save(self.path)
        self._rec.log("world", rr.ViewCoordinates.RDF, static=True)
        self._closed = False

    def __enter__(self) -> RerunLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> Path:
        """Flush and close the file; returns its path. Idempotent."""
        if not self._closed:
            self._closed = True
            self._rec.flush()
            self._rec.disconnect()
        return self.path

    def log(
        self,
        frame: RGBDFrame | np.ndarray | None,
        result: HarvestResult,
        stamp_ns: int | None = None,
    ) -> None:
        """Log one frame (an :class:`RGBDFrame`, an (H, W, >=3) uint8 RGB image, or ``None``)
        and its result; ``stamp_ns`` also places it on the ``ros_time`` timeline."""
        if self._closed:
            raise ConfigError(f"{self.path}: the viewer recording is closed")
        rr, rec = self._rr, self._rec
        rec.set_time("frame", sequence=self.frames_logged)
        if stamp_ns is not None:
            rec.set_time("ros_time", timestamp=np.datetime64(int(stamp_ns), "ns"))
        rig = getattr(frame, "rig", None) or self.rig
        if rig is not None:
            K = rig.color.K.copy()
            K[:2, 2] += 0.5  # OpenCV pixel centres -> Rerun's pixel corners
            rec.log(
                "world/camera",
                rr.Pinhole(image_from_camera=K, resolution=list(rig.color.size)),
            )
        if isinstance(frame, RGBDFrame):
            rec.log("world/camera/color", rr.Image(frame.color))
            rec.log("world/camera/depth", rr.DepthImage(frame.depth, meter=1000.0))
            if rig is not None:
                self._log_cloud(frame, rig)
        elif frame is not None:
            rec.log("world/camera/color", rr.Image(np.asarray(frame)[..., :3]))
        self._log_result(result)
        self.frames_logged += 1

    def _log_cloud(self, frame: RGBDFrame, rig: CameraRig) -> None:
        rr = self._rr
        if frame.rig is None:
            frame = RGBDFrame(frame.color, frame.depth, rig, frame.frame_id)
        reg = frame.registered()
        xyz = point_cloud(reg.depth, reg.rig.color if reg.rig else rig.color).reshape(-1, 3)
        valid = np.flatnonzero(np.isfinite(xyz[:, 2]))
        stride = max(1, -(-valid.size // self.max_points))
        pick = valid[::stride]
        self._rec.log(
            "world/cloud",
            rr.Points3D(xyz[pick], colors=reg.color.reshape(-1, 3)[pick], radii=0.002),
        )

    def _log_result(self, r: HarvestResult) -> None:
        rr, rec = self._rr, self._rec
        names = r.class_names()
        labels = [
            f"{names[i]} {float(r.confidence[i]):.2f}"
            + (f" #{int(r.order[i])}" if r.order[i] >= 0 else "")
            for i in range(len(r))
        ]
        xyxy = r.xyxy.astype(np.float32)
        rec.log(
            "world/camera/boxes",
            rr.Boxes2D(
                array=xyxy, array_format=rr.Box2DFormat.XYXY, labels=labels,
                class_ids=r.class_id.astype(np.int64),
            ),
        )  # fmt: skip
        xy = r.points_xy.reshape(-1, 2)
        ok = np.isfinite(xy).all(axis=1)
        point_labels = np.tile(np.array(r.point_names, dtype=object), len(r))[ok]
        rec.log("world/camera/points", rr.Points2D(xy[ok], labels=list(point_labels), radii=3.0))
        for j, name in enumerate(r.point_names):
            xyz = r.points_xyz_camera[:, j]
            keep = np.isfinite(xyz).all(axis=1)
            rec.log(
                f"world/points/{name}",
                rr.Points3D(xyz[keep], labels=[labels[i] for i in np.flatnonzero(keep)],
                            radii=0.008),
            )  # fmt: skip
