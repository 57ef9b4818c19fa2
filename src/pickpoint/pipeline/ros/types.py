"""ROS 2 message types of pickpoint's topics: the typestore, topic names, message builders.

:func:`typestore` is ``rosbags``' ``Stores.ROS2_HUMBLE`` plus the ``vision_msgs`` 4.x
definitions shipped in :mod:`pickpoint.pipeline.ros_msgs` (the same definitions, and type hashes,
as in Jazzy; no ROS installation needed). Also here: the topic names of the table in
:mod:`pickpoint.pipeline.ros` (and ``docs/ros2-messages.md``), the small builders of stamps,
headers, poses and hypotheses that the other modules share, and :func:`topic_token` /
:func:`point_topics` for ``/pickpoint/points/<point>``.
"""

from __future__ import annotations

import re
from functools import lru_cache
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError, PickpointError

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
    "point_topics",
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
