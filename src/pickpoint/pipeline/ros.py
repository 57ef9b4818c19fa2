"""HarvestResult <-> ROS 2 messages, and a ROS 2 recording (MCAP) of frames and results.

Everything goes through the pure-Python ``rosbags`` library: no ROS installation is needed to
write or read the messages, and a ROS 2 Humble/Jazzy subscriber, ``ros2 bag play`` or Foxglove
reads what is written here. ``vision_msgs`` 4.x is not in the ``rosbags`` typestores; its
definitions ship in :mod:`pickpoint.pipeline.ros_msgs` and :func:`typestore` registers them
on top of ``Stores.ROS2_HUMBLE`` (the same definitions, and type hashes, as in Jazzy).

Topics of one frame (all with the frame's stamp; the full table with the content of each field
is in ``docs/ros2-messages.md``):

==================================  ===============================  ==============  ===========
topic                               type                             frame           when
==================================  ===============================  ==============  ===========
``/pickpoint/harvest_result``       ``std_msgs/String``              -               always
``/pickpoint/detections_2d``        ``vision_msgs/Detection2DArray`` camera (pixels) always
``/pickpoint/label_info``           ``vision_msgs/LabelInfo``        -               always
``/pickpoint/detections_3d``        ``vision_msgs/Detection3DArray`` camera          3D
``/pickpoint/detections_3d_base``   ``vision_msgs/Detection3DArray`` base            3D
``/pickpoint/points/<point>``       ``geometry_msgs/PoseArray``      base            3D
``/pickpoint/harvest_sequence``     ``geometry_msgs/PoseArray``      base            3D
==================================  ===============================  ==============  ===========

``/pickpoint/harvest_result`` carries the whole ``pickpoint.harvest_result/2`` JSON document,
so that nothing is lost (harvest order, every named point in pixels and 3D, attributes, counts,
clusters, timings); :func:`from_ros2` reads it back exactly. The other topics are the standard
view of the same result for ROS tools that know nothing of pickpoint:

* ``Detection2D``: the box (``bbox.center.position`` + ``size_x/size_y``, ``theta`` 0) in the
  ROS image convention, pixel centres at integer coordinates as in the ``CameraInfo`` K (the
  HarvestResult convention, pixel corner at 0, minus 0.5); ``results[0].hypothesis``: class
  name and confidence; ``id``: the target's index in the HarvestResult.
* ``Detection3D`` (one per target with a finite 3D *primary* point): ``bbox.center.position``
  and ``results[0].pose.pose.position`` = the primary point (metres), orientation identity (no
  approach direction is estimated), ``bbox.size`` zero: the primary point is a point on the
  target (seed 000's cut point lies on the peduncle above the bunch, not at its centre), so a
  box extent around it would misplace the box, and a result carries no intrinsics to size it;
  ``id`` = target index, as in 2D.
* ``points/<point>``: one pose per target where that named point is finite, in target order
  (NaN points are not published: a PoseArray has no "missing" pose, so the arrays of two points
  need not be aligned; ``Detection3D.id`` or the JSON associate points with targets). Point
  names are sanitised into topic tokens by :func:`topic_token`.
* ``harvest_sequence``: the primary points of the ordered targets, first to pick first.
* ``LabelInfo``: class id -> name (``result.names``), ``threshold`` 0 (not recorded).

A result without 3D (no rig: every 3D point NaN) maps to 2D only: the 3D arrays, point arrays
and harvest sequence are not produced (pass ``three_d=True`` to get empty ones instead, as the
writer does when the frames have a rig).

Example:
    >>> from pickpoint.pipeline import HarvestResult
    >>> msgs = to_ros2(HarvestResult.empty(names={0: "pickable"}), stamp_ns=0)
    >>> sorted(msgs)
    ['/pickpoint/detections_2d', '/pickpoint/harvest_result', '/pickpoint/label_info']
    >>> from_ros2(msgs).to_dict() == HarvestResult.empty(names={0: "pickable"}).to_dict()
    True
"""

from __future__ import annotations

import re
import shutil
import tempfile
from collections.abc import Iterator, Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError, FileFormatError, PickpointError, ShapeError
from pickpoint.pipeline.result import SCHEMA, HarvestResult
from pickpoint.rgbd.camera import CameraRig, Intrinsics
from pickpoint.rgbd.frame import RGBDFrame
from pickpoint.rgbd.transforms import check_rigid_transform

__all__ = [
    "DEFAULT_PERIOD_NS",
    "TOPIC_COLOR",
    "TOPIC_COLOR_INFO",
    "TOPIC_DEPTH",
    "TOPIC_DEPTH_INFO",
    "TOPIC_DETECTIONS_2D",
    "TOPIC_DETECTIONS_3D",
    "TOPIC_DETECTIONS_3D_BASE",
    "TOPIC_HARVEST_RESULT",
    "TOPIC_HARVEST_SEQUENCE",
    "TOPIC_LABEL_INFO",
    "TOPIC_POINTS_PREFIX",
    "TOPIC_TF_STATIC",
    "ResultBagWriter",
    "camera_info",
    "frame_to_ros2",
    "from_ros2",
    "point_topics",
    "read_result_bag",
    "to_ros2",
    "topic_token",
    "typestore",
]

TOPIC_HARVEST_RESULT = "/pickpoint/harvest_result"
TOPIC_DETECTIONS_2D = "/pickpoint/detections_2d"
TOPIC_LABEL_INFO = "/pickpoint/label_info"
TOPIC_DETECTIONS_3D = "/pickpoint/detections_3d"
TOPIC_DETECTIONS_3D_BASE = "/pickpoint/detections_3d_base"
TOPIC_HARVEST_SEQUENCE = "/pickpoint/harvest_sequence"
#: ``/pickpoint/points/<topic_token(point name)>``
TOPIC_POINTS_PREFIX = "/pickpoint/points/"
TOPIC_COLOR = "/camera/color/image_raw"
TOPIC_COLOR_INFO = "/camera/color/camera_info"
TOPIC_DEPTH = "/camera/depth/image_raw"
TOPIC_DEPTH_INFO = "/camera/depth/camera_info"
TOPIC_TF_STATIC = "/tf_static"
#: Stamp step of the writer's steady clock when a frame comes without a stamp (10 Hz).
DEFAULT_PERIOD_NS = 100_000_000

_MSG_STRING = "std_msgs/msg/String"
_MSG_DET2 = "vision_msgs/msg/Detection2DArray"
_MSG_DET3 = "vision_msgs/msg/Detection3DArray"
_MSG_POSES = "geometry_msgs/msg/PoseArray"
_MSG_LABELS = "vision_msgs/msg/LabelInfo"
_MAX_STAMP_NS = (2**31) * 10**9  # builtin_interfaces/Time.sec is int32
_UINT16_MAX = 65535  # VisionClass.class_id is uint16


def _rosbags() -> Any:
    try:
        import rosbags.typesys as typesys
    except ImportError as exc:  # pragma: no cover - rosbags is a dependency
        raise PickpointError(
            "ROS 2 messages need the package 'rosbags' (pip install rosbags==0.11.9)"
        ) from exc
    return typesys


@lru_cache(maxsize=1)
def typestore() -> Any:
    """The ``rosbags`` typestore of ROS 2 Humble plus the shipped ``vision_msgs`` 4.x types.

    Example:
        >>> typestore().hash_rihs01("vision_msgs/msg/Detection3DArray")[:20]
        'RIHS01_793f5eab9595a'
    """
    from pickpoint.pipeline.ros_msgs import definitions

    typesys = _rosbags()
    store = typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in definitions().items():
        types.update(typesys.get_types_from_msg(text, name))
    store.register(types)
    return store


# ---- small message builders -------------------------------------------------------------------
def _t(name: str) -> Any:
    return typestore().types[name]


def _check_stamp(stamp_ns: Any) -> int:
    if isinstance(stamp_ns, bool) or not isinstance(stamp_ns, int | np.integer):
        raise ConfigError(f"stamp_ns must be an integer (nanoseconds), got {stamp_ns!r}")
    stamp = int(stamp_ns)
    if not 0 <= stamp < _MAX_STAMP_NS:
        raise ConfigError(
            f"stamp_ns must be in [0, 2**31 s) (builtin_interfaces/Time), got {stamp}"
        )
    return stamp


def _header(stamp_ns: int, frame_id: str) -> Any:
    time = _t("builtin_interfaces/msg/Time")(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    return _t("std_msgs/msg/Header")(stamp=time, frame_id=frame_id)


def _pose(xyz: Any, quat: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)) -> Any:
    point = _t("geometry_msgs/msg/Point")(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))
    q = _t("geometry_msgs/msg/Quaternion")(x=quat[0], y=quat[1], z=quat[2], w=quat[3])
    return _t("geometry_msgs/msg/Pose")(position=point, orientation=q)


def _hypothesis(name: str, score: float, xyz: Any) -> Any:
    hyp = _t("vision_msgs/msg/ObjectHypothesis")(class_id=name, score=float(score))
    cov = _t("geometry_msgs/msg/PoseWithCovariance")(
        pose=_pose(xyz), covariance=np.zeros(36, np.float64)
    )
    return _t("vision_msgs/msg/ObjectHypothesisWithPose")(hypothesis=hyp, pose=cov)


_TOKEN_BAD = re.compile(r"[^A-Za-z0-9_]")


def topic_token(name: str) -> str:
    """``name`` as one ROS topic-name token: characters other than ASCII letters, digits and
    ``_`` become ``_``, repeated ``_`` collapse (ROS forbids ``__``), leading/trailing ``_`` go,
    and a token that would start with a digit (or be empty) gets a ``p_`` prefix.

    Example:
        >>> topic_token("grasp__1"), topic_token("Stiel-Ö 2"), topic_token("3d")
        ('grasp_1', 'Stiel_2', 'p_3d')
    """
    token = re.sub(r"_+", "_", _TOKEN_BAD.sub("_", str(name))).strip("_")
    return token if token[:1].isalpha() else f"p_{token}".rstrip("_")


def point_topics(point_names: tuple[str, ...] | list[str]) -> dict[str, str]:
    """Point name -> its PoseArray topic ``/pickpoint/points/<token>``; tokens made unique by
    ``_2``, ``_3``, ... in ``point_names`` order where two names sanitise alike.

    Example:
        >>> point_topics(("cut", "grasp_1", "grasp__1"))["grasp__1"]
        '/pickpoint/points/grasp_1_2'
    """
    out: dict[str, str] = {}
    used: set[str] = set()
    for name in point_names:
        base = token = topic_token(name)
        k = 2
        while token in used:
            token, k = f"{base}_{k}", k + 1
        used.add(token)
        out[name] = TOPIC_POINTS_PREFIX + token
    return out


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
    :func:`typestore`; ``msg.__msgtype__`` names the type). See the module docstring for the
    topics and the mapping of each field.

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


# ---- frames -> messages -----------------------------------------------------------------------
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
