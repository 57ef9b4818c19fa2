"""The rig and ``T_base_camera`` of a recording, from its ``CameraInfo`` and ``/tf``.

* ``CameraInfo`` beside the colour topic (or ``info_topic``) -> the rig: ``K`` as the
  intrinsics (images assumed rectified), depth registered to colour unless the depth topic has
  its own ``CameraInfo`` with other intrinsics (then both, with ``T_color_depth`` from tf, or
  identity when tf has no chain between the two frames - said in ``RosbagSource.notes``);
* ``/tf`` and ``/tf_static`` -> ``T_base_camera`` when ``base_frame`` is given and connected to
  the colour images' frame (static transforms as they are; a moving one at the stamp nearest the
  first frame, said in the notes), validated by
  :func:`~pickpoint.rgbd.transforms.check_rigid_transform`.

``_BagCalibration`` holds these methods of
:class:`~pickpoint.rgbd.sources.rosbag.RosbagSource` (a mixin: it uses the source's ``path``,
``notes``, ``_bag``, topics and first-pass messages); ``_matrix`` and ``_chain`` are the tf
helpers.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from pickpoint.errors import CalibrationError
from pickpoint.rgbd.camera import CameraRig, Intrinsics
from pickpoint.rgbd.sources.decode import IMAGE
from pickpoint.rgbd.transforms import check_rigid_transform

__all__ = ["CAMERA_INFO", "TF_TYPES"]

CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")


def _matrix(tf: Any) -> np.ndarray:
    """4x4 of a ``geometry_msgs/Transform`` (quaternion x, y, z, w; not renormalised, so that a
    bad quaternion fails the rigidity check instead of being silently fixed)."""
    t, q = tf.translation, tf.rotation
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = [float(t.x), float(t.y), float(t.z)]
    return T


def _chain(edges: dict[tuple[str, str], np.ndarray], to: str, frm: str) -> list | None:
    """Edges ``(parent, child, inverted)`` from ``to`` down to ``frm`` (breadth first), or
    None when the frames are not connected."""
    adj: dict[str, list[tuple[str, tuple[str, str], bool]]] = {}
    for p, c in edges:
        adj.setdefault(p, []).append((c, (p, c), False))
        adj.setdefault(c, []).append((p, (p, c), True))
    prev: dict[str, tuple[str, tuple[str, str], bool] | None] = {to: None}
    queue = deque([to])
    while queue:
        node = queue.popleft()
        if node == frm:
            path = []
            while prev[node] is not None:
                parent, edge, inv = prev[node]  # type: ignore[misc]
                path.append((edge, inv))
                node = parent
            return path[::-1]
        for nxt, edge, inv in adj.get(node, []):
            if nxt not in prev:
                prev[nxt] = (node, edge, inv)
                queue.append(nxt)
    return None


class _BagCalibration:
    """CameraInfo and tf -> rig and ``T_base_camera``: methods of ``RosbagSource``."""

    def _intrinsics(self, topic: str) -> Intrinsics | None:
        msg = self._deserialize(self._info_raw[topic], CAMERA_INFO)
        k = getattr(msg, "k", None)
        k = msg.K if k is None else k
        d = getattr(msg, "d", None)
        d = msg.D if d is None else d
        where = f"{self.path}: {topic}"
        if not np.any(np.asarray(k)):
            self.notes.append(f"{topic}: K is all zero (an uncalibrated camera): not used")
            return None
        bx, by = int(getattr(msg, "binning_x", 0)), int(getattr(msg, "binning_y", 0))
        roi = getattr(msg, "roi", None)
        if bx > 1 or by > 1 or (roi is not None and int(roi.width) and int(roi.height)):
            raise CalibrationError(
                f"{where}: CameraInfo with binning ({bx}, {by}) or a region of interest; "
                "pickpoint takes full-resolution intrinsics (give --rig)"
            )
        try:
            return Intrinsics.from_ros_camera_info(
                {
                    "k": [float(x) for x in k],
                    "d": [float(x) for x in d],
                    "width": int(msg.width),
                    "height": int(msg.height),
                }
            )
        except CalibrationError as exc:
            raise CalibrationError(f"{where}: {exc}") from None

    def _rig_from_bag(self) -> CameraRig | None:
        if self.info_topic is None or self.info_topic not in self._info_raw:
            infos = sorted(t for t, x in self._bag.topics.items() if x.msgtype == CAMERA_INFO)
            self.notes.append(
                f"no CameraInfo beside {self.color_topic}"
                + (
                    f" (CameraInfo topics: {', '.join(infos)}; pick one with --info-topic)"
                    if infos
                    else ""
                )
                + ": no rig from the recording"
            )
            return None
        color = self._intrinsics(self.info_topic)
        if color is None:
            return None
        first = self._first.get(self.color_topic)  # type: ignore[arg-type]
        if first is not None and self._bag.topics[self.color_topic].msgtype == IMAGE:  # type: ignore[index]
            size = (int(first.width), int(first.height))
            if size != color.size:
                raise CalibrationError(
                    f"{self.path}: {self.info_topic} is for {color.width}x{color.height} but "
                    f"{self.color_topic} images are {size[0]}x{size[1]}; give --info-topic or "
                    "--rig"
                )
        if self.depth_topic is None:
            return CameraRig.from_intrinsics(color)
        dinfo = self.depth_info_topic
        depth = self._intrinsics(dinfo) if dinfo and dinfo in self._info_raw else None
        if depth is None or depth == color:
            if depth is None:
                self.notes.append(
                    f"depth ({self.depth_topic}) taken as registered to colour (no CameraInfo "
                    "of its own)"
                )
            return CameraRig.from_intrinsics(color)
        T = np.eye(4)
        dframe = self._depth_frame()
        cframe = self.camera_frame
        chain = None
        if dframe and cframe and dframe != cframe:
            edges, _ = self._tf_edges()
            chain = _chain(edges, cframe, dframe)
            if chain is not None:
                T = self._compose(edges, chain)
        if chain is None:
            self.notes.append(
                f"depth has its own intrinsics ({dinfo}) but no tf from {dframe or '?'} to "
                f"{cframe or '?'}: identity extrinsic assumed"
            )
        return CameraRig(
            color,
            depth,
            check_rigid_transform(T, f"{self.path}: tf {cframe} <- {dframe} (T_color_depth)"),
        )

    def _depth_frame(self) -> str | None:
        return self._depth_msgs[0].frame.lstrip("/") if self._depth_msgs else None

    def _tf_edges(self) -> tuple[dict[tuple[str, str], np.ndarray], list[str]]:
        """``{(parent, child): T_parent_child}``: static transforms, and each moving one at the
        stamp nearest the first frame; plus the moving edges used."""
        at = self._plan[0][0].stamp if self._plan else 0
        static: dict[tuple[str, str], np.ndarray] = {}
        moving: dict[tuple[str, str], tuple[int, np.ndarray]] = {}
        for topic, raw in self._tf_raw:
            msg = self._deserialize(raw, self._bag.topics[topic].msgtype)
            for ts in msg.transforms:
                edge = (str(ts.header.frame_id).lstrip("/"), str(ts.child_frame_id).lstrip("/"))
                T = _matrix(ts.transform)
                if topic.rstrip("/").endswith("tf_static"):
                    static[edge] = T
                else:
                    st = ts.header.stamp
                    dt = abs(int(st.sec) * 1_000_000_000 + int(st.nanosec) - at)
                    if edge not in moving or dt < moving[edge][0]:
                        moving[edge] = (dt, T)
        edges = {**{e: T for e, (_, T) in moving.items()}, **static}
        return edges, [f"{p}->{c}" for p, c in moving if (p, c) not in static]

    @staticmethod
    def _compose(edges: dict[tuple[str, str], np.ndarray], chain: list) -> np.ndarray:
        T = np.eye(4)
        for edge, inv in chain:
            T = T @ (np.linalg.inv(edges[edge]) if inv else edges[edge])
        return T

    def _T_from_tf(self) -> np.ndarray:  # noqa: N802
        base, cam = self.base_frame, self.camera_frame
        if not self.tf_topics:
            raise CalibrationError(
                f"{self.path}: --base-frame {base} given but the recording has no /tf or "
                "/tf_static; give --hand-eye"
            )
        edges, moving = self._tf_edges()
        chain = _chain(edges, base, cam) if cam else None  # type: ignore[arg-type]
        if chain is None:
            frames = sorted({f for e in edges for f in e})
            raise CalibrationError(
                f"{self.path}: no tf chain from {base!r} to the camera frame {cam!r}; frames in "
                f"{', '.join(self.tf_topics)}: {', '.join(frames) or 'none'} (--camera-frame, "
                "--base-frame)"
            )
        used = [f"{p}->{c}" for (p, c), _ in chain if f"{p}->{c}" in moving]
        if used:
            self.notes.append(
                f"T_base_camera from /tf transforms that move ({', '.join(used)}), taken at the "
                "stamp nearest the first frame; later frames use the same transform"
            )
        T = self._compose(edges, chain)
        return check_rigid_transform(T, f"{self.path}: tf {base} <- {cam} (T_base_camera)")
