"""A ROS 2 recording (MCAP) of frames and results: :class:`ResultBagWriter` writes it,
:func:`read_result_bag` reads the results back.

Both go through the pure-Python ``rosbags`` library and :func:`~pickpoint.pipeline.ros.typestore`;
``ros2 bag play`` and Foxglove read what is written here. The topics are those of
:func:`~pickpoint.pipeline.ros.to_ros2` and :func:`~pickpoint.pipeline.ros.frame_to_ros2`
(``docs/ros2-messages.md``).
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError, FileFormatError, ShapeError
from pickpoint.pipeline.result import HarvestResult
from pickpoint.pipeline.ros.frames import _default_depth_frame, _transform, frame_to_ros2
from pickpoint.pipeline.ros.mapping import from_ros2, to_ros2
from pickpoint.pipeline.ros.types import (
    DEFAULT_PERIOD_NS,
    TOPIC_TF_STATIC,
    _check_stamp,
    _t,
    typestore,
)
from pickpoint.rgbd.camera import CameraRig
from pickpoint.rgbd.frame import RGBDFrame
from pickpoint.rgbd.transforms import check_rigid_transform

__all__ = ["ResultBagWriter", "read_result_bag"]


# ---- the recording ----------------------------------------------------------------------------
class ResultBagWriter:
    """A ROS 2 recording (MCAP storage) of frames and their results, written with ``rosbags``.

    Per :meth:`write`: the colour image, the depth image and their ``CameraInfo`` (when a rig
    is known) as :func:`frame_to_ros2` makes them, and the result messages of :func:`to_ros2`,
    all stamped with the frame's stamp (header and log time). Once, with the first frame:
    ``/tf_static`` (``tf2_msgs/TFMessage``, offered transient-local as ROS latches it) with
    ``base_frame -> camera_frame`` = ``T_base_camera`` when given, and ``camera_frame ->
    depth frame`` = ``T_color_depth`` for a rig whose depth is not registered.

    Where it goes:
        * ``path`` ending in ``.mcap``: one MCAP file at that path (written beside it in a
          hidden ``.<name>.*`` folder, moved into place on :meth:`close`). Foxglove opens it;
          ``ros2 bag play out.mcap`` plays it (Humble: ``ros2 bag play -s mcap out.mcap``);
          ``rosbags`` / pickpoint read it as it is.
        * any other ``path``: a rosbag2 folder (``path/metadata.yaml`` + ``path/<name>.mcap``),
          the layout ``ros2 bag record`` makes: ``ros2 bag play path``; Foxglove opens the
          ``.mcap`` inside.

    The bag is rosbag2 metadata version 8 (read by Humble and Jazzy); chunks are zstd
    compressed unless ``compress=False``. Leaving the ``with`` block, also through an
    exception or Ctrl-C, closes the bag properly: the frames written so far are a valid
    recording.

    Args:
        path: ``out.mcap`` or a bag folder; it must not exist unless ``overwrite``.
        camera_frame, base_frame: TF frames (see :func:`to_ros2`).
        T_base_camera: (4, 4) hand-eye transform for ``/tf_static`` (checked as rigid, metres).
        rig: camera rig for ``CameraInfo`` of frames that carry none.
        depth_frame: TF frame of unregistered depth (default: camera frame, color -> depth).
        compress: zstd chunk compression (lossless).
        overwrite: replace an existing ``.mcap`` file or bag folder (one with metadata.yaml).
        period_ns: stamp step when :meth:`write` gets no stamp (10 Hz, from 0).

    Example:
        >>> with ResultBagWriter(tmp / "run.mcap") as bag:  # doctest: +SKIP
        ...     for frame in frames:
        ...         bag.write(frame, perceive(frame))
    """

    def __init__(
        self,
        path: str | Path,
        camera_frame: str = "camera_color_optical_frame",
        base_frame: str = "base_link",
        *,
        T_base_camera: np.ndarray | None = None,
        rig: CameraRig | None = None,
        depth_frame: str | None = None,
        compress: bool = True,
        overwrite: bool = False,
        period_ns: int = DEFAULT_PERIOD_NS,
    ) -> None:
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

        self.path = Path(path)
        self.camera_frame, self.base_frame = camera_frame, base_frame
        for label, frame in (("camera_frame", camera_frame), ("base_frame", base_frame)):
            if not isinstance(frame, str) or not frame:
                raise ConfigError(f"{label} must be a non-empty TF frame name, got {frame!r}")
        self.depth_frame = depth_frame or _default_depth_frame(camera_frame)
        self.T_base_camera = (
            None if T_base_camera is None else check_rigid_transform(T_base_camera, "T_base_camera")
        )
        self.rig = rig
        if isinstance(period_ns, bool) or not isinstance(period_ns, int) or period_ns <= 0:
            raise ConfigError(f"period_ns must be a positive integer, got {period_ns!r}")
        self.period_ns = period_ns
        self.frames_written = 0
        self._single_file = self.path.suffix.lower() == ".mcap"
        self._prepare(overwrite)
        self._tmp: Path | None = None
        try:
            if self._single_file:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._tmp = Path(
                    tempfile.mkdtemp(prefix=f".{self.path.name}.", dir=self.path.parent)
                )
                bag_dir = self._tmp / "bag"
            else:
                bag_dir = self.path
            self._bag_dir = bag_dir
            self._writer = Writer(bag_dir, version=8, storage_plugin=StoragePlugin.MCAP)
            if compress:
                self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            self._writer.set_custom_data("pickpoint", "harvest results: docs/ros2-messages.md")
            self._writer.open()
        except Exception as exc:
            self._cleanup_tmp()
            raise FileFormatError(f"{self.path}: cannot write a ROS 2 bag there ({exc})") from None
        self._connections: dict[str, Any] = {}
        self._stamps: set[int] = set()
        self._last: int | None = None
        self._closed = False

    def _prepare(self, overwrite: bool) -> None:
        p = self.path
        if not p.exists():
            return
        if not overwrite:
            raise FileFormatError(f"{p} exists; pass overwrite=True (or remove it) to replace it")
        if self._single_file and p.is_file():
            p.unlink()
        elif not self._single_file and p.is_dir() and (p / "metadata.yaml").is_file():
            shutil.rmtree(p)
        else:
            what = "a folder" if p.is_dir() else "not a bag folder"
            raise FileFormatError(f"{p} exists and is {what}; refusing to replace it")

    def _cleanup_tmp(self) -> None:
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def __enter__(self) -> ResultBagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _stamp(self, stamp_ns: int | None) -> int:
        if stamp_ns is None:
            stamp = 0 if self._last is None else self._last + self.period_ns
        else:
            stamp = _check_stamp(stamp_ns)
        if stamp in self._stamps:
            raise ConfigError(
                f"stamp_ns {stamp} was already written to {self.path}; each frame needs its "
                "own stamp (messages of one frame share it)"
            )
        return stamp

    def _write(self, topic: str, msg: Any, stamp: int) -> None:
        from rosbags.interfaces import (
            Qos,
            QosDurability,
            QosHistory,
            QosLiveliness,
            QosReliability,
            QosTime,
        )

        store = typestore()
        msgtype = msg.__msgtype__
        conn = self._connections.get(topic)
        if conn is None:
            qos = ()
            if topic == TOPIC_TF_STATIC:
                zero = QosTime(0, 0)
                qos = (
                    Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE,
                        QosDurability.TRANSIENT_LOCAL, zero, zero, QosLiveliness.AUTOMATIC,
                        zero, False),
                )  # fmt: skip
            conn = self._writer.add_connection(
                topic, msgtype, typestore=store, offered_qos_profiles=qos
            )
            self._connections[topic] = conn
        self._writer.write(conn, stamp, store.serialize_cdr(msg, msgtype))

    def write(
        self,
        frame: RGBDFrame | np.ndarray | None,
        result: HarvestResult,
        stamp_ns: int | None = None,
    ) -> int:
        """Write one frame (``None``: the result only) and its result; returns the stamp used.

        Args:
            frame: the input frame (:func:`frame_to_ros2`), or ``None``.
            result: the frame's result; its ``image_size`` must be the frame's when both are
                known.
            stamp_ns: the frame's stamp (e.g. from the recording it came from); ``None``: the
                previous stamp + ``period_ns`` (0 for the first frame).

        Raises:
            ConfigError: a bad or repeated stamp, or a closed writer.
            ShapeError: a result whose image size is not the frame's.
        """
        if self._closed:
            raise ConfigError(f"{self.path}: the bag is closed")
        if not isinstance(result, HarvestResult):
            raise TypeError(f"result must be a HarvestResult, got {type(result).__name__}")
        stamp = self._stamp(stamp_ns)
        msgs: dict[str, Any] = {}
        rig = self.rig
        if frame is not None:
            shape = frame.color.shape if isinstance(frame, RGBDFrame) else np.shape(frame)
            size = (int(shape[1]), int(shape[0])) if len(shape) >= 2 else None
            if result.image_size != (0, 0) and size is not None and result.image_size != size:
                raise ShapeError(
                    f"result image_size {result.image_size} is not the frame's (width, "
                    f"height) {size}"
                )
            msgs.update(frame_to_ros2(frame, stamp, self.camera_frame, self.depth_frame, rig))
            rig = getattr(frame, "rig", None) or rig
        if self.frames_written == 0:
            tfs = []
            if self.T_base_camera is not None:
                tfs.append(
                    _transform(self.T_base_camera, self.base_frame, self.camera_frame, stamp)
                )
            if rig is not None and not rig.is_registered:
                tfs.append(
                    _transform(rig.T_color_depth, self.camera_frame, self.depth_frame, stamp)
                )
            if tfs:
                msgs[TOPIC_TF_STATIC] = _t("tf2_msgs/msg/TFMessage")(transforms=tfs)
        three_d = True if rig is not None else None
        msgs.update(to_ros2(result, stamp, self.camera_frame, self.base_frame, three_d))
        for topic, msg in msgs.items():
            self._write(topic, msg, stamp)
        self._stamps.add(stamp)
        self._last = stamp
        self.frames_written += 1
        return stamp

    def close(self) -> Path:
        """Finish the bag (index, metadata); returns the path written. Idempotent."""
        if self._closed:
            return self.path
        self._closed = True
        try:
            self._writer.close()
            if self._single_file:
                (self._bag_dir / f"{self._bag_dir.name}.mcap").replace(self.path)
        except OSError as exc:
            raise FileFormatError(f"{self.path}: cannot finish the ROS 2 bag ({exc})") from None
        finally:
            self._cleanup_tmp()
        return self.path


# ---- reading results back ---------------------------------------------------------------------
def _is_result_topic(topic: str) -> bool:
    return topic.startswith("/pickpoint/")


def read_result_bag(
    path: str | Path, point_name: str = "cut"
) -> Iterator[tuple[int, HarvestResult]]:
    """``(stamp_ns, HarvestResult)`` for each frame of a recording with pickpoint's result
    topics (an ``.mcap`` file, a rosbag2 folder, or anything ``rosbags.highlevel.AnyReader``
    opens), in stamp order, through :func:`from_ros2` (messages grouped by stamp).

    Raises:
        FileFormatError: not a readable bag, or no ``/pickpoint/`` topics in it.
    """
    from rosbags.highlevel import AnyReader

    path = Path(path)
    try:
        reader = AnyReader([path], default_typestore=typestore())
        reader.open()
    except Exception as exc:
        raise FileFormatError(f"{path}: not a readable ROS bag ({exc})") from None
    try:
        conns = [c for c in reader.connections if _is_result_topic(c.topic)]
        if not conns:
            topics = sorted({c.topic for c in reader.connections})
            raise FileFormatError(
                f"{path}: no pickpoint result topics (/pickpoint/...); it has {topics}"
            )
        group: dict[str, Any] = {}
        current: int | None = None
        for conn, stamp, raw in reader.messages(connections=conns):
            if current is not None and stamp != current:
                yield current, from_ros2(group, point_name)
                group = {}
            current = stamp
            group[conn.topic] = reader.deserialize(raw, conn.msgtype)
        if current is not None:
            yield current, from_ros2(group, point_name)
    finally:
        reader.close()
