"""HarvestResult <-> the ROS 2 messages of one frame: :func:`to_ros2` and :func:`from_ros2`.

The topics, and the mapping of each field to ``vision_msgs`` / ``geometry_msgs``, are in the
docstring of :mod:`pickpoint.pipeline.ros` and in ``docs/ros2-messages.md``;
``/pickpoint/harvest_result`` carries the whole ``pickpoint.harvest_result/2`` JSON document, so
that :func:`from_ros2` reads a result back exactly.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError, FileFormatError, ShapeError
from pickpoint.pipeline.result import SCHEMA, HarvestResult
from pickpoint.pipeline.ros.types import (
    _MSG_DET2,
    _MSG_DET3,
    _MSG_LABELS,
    _MSG_POSES,
    _MSG_STRING,
    _UINT16_MAX,
    TOPIC_COLOR,
    TOPIC_COLOR_INFO,
    TOPIC_DETECTIONS_2D,
    TOPIC_DETECTIONS_3D,
    TOPIC_DETECTIONS_3D_BASE,
    TOPIC_HARVEST_RESULT,
    TOPIC_HARVEST_SEQUENCE,
    TOPIC_LABEL_INFO,
    _check_stamp,
    _header,
    _hypothesis,
    _pose,
    _t,
    point_topics,
)

__all__ = ["from_ros2", "to_ros2"]


# ---- HarvestResult -> messages ----------------------------------------------------------------
def _has_3d(result: HarvestResult) -> bool:
    return bool(
        np.isfinite(result.points_xyz_camera).any() or np.isfinite(result.points_xyz_base).any()
    )


def _detections_3d(result: HarvestResult, header: Any, xyz: np.ndarray, names: list[str]) -> Any:
    dets = []
    for i in np.flatnonzero(np.isfinite(xyz).all(axis=1)):
        bbox = _t("vision_msgs/msg/BoundingBox3D")(
            center=_pose(xyz[i]), size=_t("geometry_msgs/msg/Vector3")(x=0.0, y=0.0, z=0.0)
        )
        dets.append(
            _t("vision_msgs/msg/Detection3D")(
                header=header,
                results=[_hypothesis(names[i], result.confidence[i], xyz[i])],
                bbox=bbox,
                id=str(int(i)),
            )
        )
    return _t(_MSG_DET3)(header=header, detections=dets)


def _pose_array(header: Any, xyz: np.ndarray) -> Any:
    keep = np.isfinite(xyz).all(axis=1)
    return _t(_MSG_POSES)(header=header, poses=[_pose(p) for p in xyz[keep]])


def to_ros2(
    result: HarvestResult,
    stamp_ns: int,
    camera_frame: str = "camera_color_optical_frame",
    base_frame: str = "base_link",
    three_d: bool | None = None,
) -> dict[str, Any]:
    """The ROS 2 messages of one result: ``{topic: message}`` (``rosbags`` message objects of
    :func:`~pickpoint.pipeline.ros.typestore`; ``msg.__msgtype__`` names the type). See the
    docstring of :mod:`pickpoint.pipeline.ros` for the topics and the mapping of each field.

    Args:
        result: the frame's result.
        stamp_ns: header stamp, nanoseconds (e.g. the colour image's stamp); 0 <= stamp < 2**31 s.
        camera_frame: TF frame of the colour camera's optical frame (2D and camera-frame 3D).
        base_frame: TF frame of ``points_xyz_base``. Without a hand-eye transform perception
            sets base = camera (identity), and so are these messages.
        three_d: produce the 3D topics; ``None`` (default): when any 3D point is finite, so a
            result without 3D (no rig) maps to 2D only. ``True`` also gives empty 3D messages
            for a frame without targets; ``False`` never gives them.

    Raises:
        ConfigError: a bad stamp or an empty frame name.
        ShapeError: a class id above 65535 (``VisionClass.class_id`` is uint16).

    Example:
        >>> from pickpoint.pipeline import HarvestResult
        >>> r = HarvestResult.from_single_point([0], [0.9], [[10, 20, 30, 60]], [[20, 22]],
        ...     [0.8], [0.5], [[0.1, 0.0, 0.5]], [[0.4, 0.2, 0.9]], [0.51], [0],
        ...     names={0: "pickable"})
        >>> msgs = to_ros2(r, stamp_ns=1_500_000_000)
        >>> d3 = msgs["/pickpoint/detections_3d_base"].detections[0]
        >>> d3.results[0].hypothesis.class_id, d3.bbox.center.position.z, d3.header.stamp.sec
        ('pickable', 0.9, 1)
        >>> msgs["/pickpoint/detections_2d"].detections[0].bbox.center.position.x
        19.5
    """
    if not isinstance(result, HarvestResult):
        raise TypeError(f"result must be a HarvestResult, got {type(result).__name__}")
    stamp = _check_stamp(stamp_ns)
    for label, frame in (("camera_frame", camera_frame), ("base_frame", base_frame)):
        if not isinstance(frame, str) or not frame:
            raise ConfigError(f"{label} must be a non-empty TF frame name, got {frame!r}")
    names = result.class_names()
    cam_header, base_header = _header(stamp, camera_frame), _header(stamp, base_frame)
    msgs: dict[str, Any] = {
        TOPIC_HARVEST_RESULT: _t(_MSG_STRING)(data=result.to_json(indent=None)),
    }
    dets2 = []
    origin = (0.0, 0.0, 0.0)
    for i in range(len(result)):
        x0, y0, x1, y1 = (float(v) for v in result.xyxy[i])
        center = _t("vision_msgs/msg/Pose2D")(
            position=_t("vision_msgs/msg/Point2D")(x=(x0 + x1) / 2 - 0.5, y=(y0 + y1) / 2 - 0.5),
            theta=0.0,
        )
        bbox = _t("vision_msgs/msg/BoundingBox2D")(center=center, size_x=x1 - x0, size_y=y1 - y0)
        dets2.append(
            _t("vision_msgs/msg/Detection2D")(
                header=cam_header,
                results=[_hypothesis(names[i], result.confidence[i], origin)],
                bbox=bbox,
                id=str(i),
            )
        )
    msgs[TOPIC_DETECTIONS_2D] = _t(_MSG_DET2)(header=cam_header, detections=dets2)
    classes = []
    for cid, name in sorted(result.names.items()):
        if cid > _UINT16_MAX:
            raise ShapeError(
                f"HarvestResult.names has class id {cid}; vision_msgs/VisionClass.class_id is "
                f"uint16 (0..{_UINT16_MAX})"
            )
        classes.append(_t("vision_msgs/msg/VisionClass")(class_id=cid, class_name=name))
    msgs[TOPIC_LABEL_INFO] = _t(_MSG_LABELS)(header=cam_header, class_map=classes, threshold=0.0)
    if not (_has_3d(result) if three_d is None else three_d):
        return msgs
    k = result.primary_index
    msgs[TOPIC_DETECTIONS_3D] = _detections_3d(
        result, cam_header, result.points_xyz_camera[:, k], names
    )
    msgs[TOPIC_DETECTIONS_3D_BASE] = _detections_3d(
        result, base_header, result.points_xyz_base[:, k], names
    )
    for j, topic in enumerate(point_topics(result.point_names).values()):
        msgs[topic] = _pose_array(base_header, result.points_xyz_base[:, j])
    msgs[TOPIC_HARVEST_SEQUENCE] = _pose_array(
        base_header, result.points_xyz_base[result.harvest_sequence, k]
    )
    return msgs


# ---- messages -> HarvestResult ----------------------------------------------------------------
def _get(messages: Mapping[str, Any], topic: str, msgtype: str) -> Any:
    msg = messages.get(topic)
    if msg is None:
        return None
    got = getattr(msg, "__msgtype__", type(msg).__name__)
    if got != msgtype:
        raise FileFormatError(f"topic {topic} carries {got}, expected {msgtype}")
    return msg


def _class_ids(dets: list[Any], labels: Any) -> tuple[list[int], dict[int, str]]:
    """Class ids and ``names`` from the hypotheses' class names (LabelInfo maps them back)."""
    names: dict[int, str] = {}
    by_name: dict[str, int] = {}
    if labels is not None:
        for c in labels.class_map:
            names[int(c.class_id)] = str(c.class_name)
            by_name.setdefault(str(c.class_name), int(c.class_id))
    ids = []
    for k, d in enumerate(dets):
        text = str(d.results[0].hypothesis.class_id)
        if text in by_name:
            ids.append(by_name[text])
        elif text.isdigit() and (labels is None or int(text) in names):
            ids.append(int(text))
        elif labels is None:  # no LabelInfo: number the class names by first appearance
            cid = by_name.setdefault(text, len(by_name))
            names[cid] = text
            ids.append(cid)
        else:
            raise FileFormatError(
                f"{TOPIC_DETECTIONS_2D}: detections[{k}] has class {text!r}, which "
                f"{TOPIC_LABEL_INFO} does not list ({sorted(by_name)})"
            )
    return ids, names


def _target_index(d: Any, k: int, n: int, topic: str) -> int:
    text = str(d.id)
    if not text.isdigit() or int(text) >= n:
        raise FileFormatError(
            f"{topic}: detections[{k}].id is {text!r}, expected a target index 0..{n - 1}"
        )
    return int(text)


def _from_detections(
    messages: Mapping[str, Any], point_name: str, image_size: tuple[int, int]
) -> HarvestResult:
    det2 = _get(messages, TOPIC_DETECTIONS_2D, _MSG_DET2)
    if det2 is None:
        raise FileFormatError(
            f"no harvest result in these messages: neither {TOPIC_HARVEST_RESULT} "
            f"(std_msgs/String) nor {TOPIC_DETECTIONS_2D} ({_MSG_DET2}); topics given: "
            f"{sorted(messages)}"
        )
    n = len(det2.detections)
    dets: list[Any] = [None] * n
    for k, d in enumerate(det2.detections):
        i = _target_index(d, k, n, TOPIC_DETECTIONS_2D)
        if dets[i] is not None:
            raise FileFormatError(f"{TOPIC_DETECTIONS_2D}: target index {i} appears twice")
        if not d.results:
            raise FileFormatError(f"{TOPIC_DETECTIONS_2D}: detections[{k}] has no results")
        dets[i] = d
    class_id, names = _class_ids(dets, _get(messages, TOPIC_LABEL_INFO, _MSG_LABELS))
    xyxy = np.full((n, 4), np.nan)
    for i, d in enumerate(dets):
        cx, cy = d.bbox.center.position.x + 0.5, d.bbox.center.position.y + 0.5
        xyxy[i] = (
            cx - d.bbox.size_x / 2,
            cy - d.bbox.size_y / 2,
            cx + d.bbox.size_x / 2,
            cy + d.bbox.size_y / 2,
        )
    xyz = {}
    for topic in (TOPIC_DETECTIONS_3D, TOPIC_DETECTIONS_3D_BASE):
        arr = np.full((n, 3), np.nan)
        msg = _get(messages, topic, _MSG_DET3)
        for k, d in enumerate(msg.detections if msg is not None else []):
            p = d.bbox.center.position
            arr[_target_index(d, k, n, topic)] = (p.x, p.y, p.z)
        xyz[topic] = arr
    cam, base = xyz[TOPIC_DETECTIONS_3D], xyz[TOPIC_DETECTIONS_3D_BASE]
    order = np.full(n, -1, np.int64)
    seq = _get(messages, TOPIC_HARVEST_SEQUENCE, _MSG_POSES)
    rank = 0
    for pose in seq.poses if seq is not None else []:
        p = pose.position
        match = np.flatnonzero((base == (p.x, p.y, p.z)).all(axis=1) & (order < 0))
        if match.size:  # the sequence lists base-frame primary points; match them exactly
            order[match[0]] = rank
            rank += 1
    conf = np.array([d.results[0].hypothesis.score for d in dets], np.float64)
    return HarvestResult(
        class_id=np.array(class_id, np.int64),
        confidence=conf,
        xyxy=xyxy,
        points_xy=np.full((n, 1, 2), np.nan),
        points_conf=np.full((n, 1), np.nan),
        points_depth_m=cam[:, 2:3],
        points_xyz_camera=cam[:, None],
        points_xyz_base=base[:, None],
        distance_m=np.linalg.norm(cam, axis=1).astype(np.float32),
        order=order,
        point_names=(point_name,),
        primary_point=point_name,
        names=names,
        image_size=image_size,
    )


def from_ros2(messages: Mapping[str, Any], point_name: str = "cut") -> HarvestResult:
    """The HarvestResult of one frame's messages (``{topic: message}``, as :func:`to_ros2`
    gives them or a bag reader deserialises them; other topics are ignored).

    With ``/pickpoint/harvest_result`` the JSON document is read: exactly the result that was
    written (``to_dict()`` equal). Without it, the result is rebuilt from the vision_msgs
    topics (``/pickpoint/detections_2d`` is then required), keeping what they carry: class
    (ids through ``/pickpoint/label_info``; without it numbered by first appearance), confidence,
    box, the primary point in the camera and base frames (``points_depth_m`` = its camera z,
    ``distance_m`` = its norm) named ``point_name``, and the harvest order (the
    ``/pickpoint/harvest_sequence`` poses matched to the base-frame detections). Lost: every
    point in pixels and its confidence, the non-primary named points (their PoseArrays do not
    say which target a pose belongs to), the primary point's name and the box depth of targets
    without a 3D point, attributes, counts, clusters, ``ripeness_names``, ``pickable_ids`` (the
    default ``(0,)``), ``frame_id``, ``model``, ``method``, ``dropped_out_of_range`` and
    timings; ``image_size`` comes from ``/camera/color/camera_info`` or the colour image when
    given, else ``(0, 0)``.

    Raises:
        FileFormatError: a topic with an unexpected type, a JSON document that
            :meth:`HarvestResult.from_json` refuses, detections whose ``id`` is not a target
            index, or neither of the two result topics.
    """
    if not isinstance(messages, Mapping):
        raise TypeError(f"messages must be a mapping of topic to message, got {messages!r}")
    doc = _get(messages, TOPIC_HARVEST_RESULT, _MSG_STRING)
    if doc is not None:
        text = str(doc.data)
        if text.lstrip()[:1] != "{":  # from_json would take other text for a file path
            raise FileFormatError(
                f"{TOPIC_HARVEST_RESULT}: expected a JSON object (a {SCHEMA} document), got "
                f"{text[:40]!r}"
            )
        try:
            return HarvestResult.from_json(text)
        except FileFormatError as exc:
            raise FileFormatError(f"{TOPIC_HARVEST_RESULT}: {exc}") from None
    size = (0, 0)
    for topic in (TOPIC_COLOR_INFO, TOPIC_COLOR):
        msg = messages.get(topic)
        if msg is not None and hasattr(msg, "width"):
            size = (int(msg.width), int(msg.height))
            break
    return _from_detections(messages, point_name, size)
