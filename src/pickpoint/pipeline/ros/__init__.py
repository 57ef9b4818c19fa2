"""HarvestResult <-> ROS 2 messages, and a ROS 2 recording (MCAP) of frames and results.

Everything goes through the pure-Python ``rosbags`` library: no ROS installation is needed to
write or read the messages, and a ROS 2 Humble/Jazzy subscriber, ``ros2 bag play`` or Foxglove
reads what is written here. ``vision_msgs`` 4.x is not in the ``rosbags`` typestores; its
definitions ship in :mod:`pickpoint.pipeline.ros_msgs` and :func:`typestore` registers them
on top of ``Stores.ROS2_HUMBLE`` (the same definitions, and type hashes, as in Jazzy).

Modules: :mod:`~pickpoint.pipeline.ros.types` (typestore, topic names, message builders),
:mod:`~pickpoint.pipeline.ros.mapping` (:func:`to_ros2`, :func:`from_ros2`),
:mod:`~pickpoint.pipeline.ros.frames` (camera images, ``CameraInfo``, tf) and
:mod:`~pickpoint.pipeline.ros.bag` (:class:`ResultBagWriter`, :func:`read_result_bag`).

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

from pickpoint.pipeline.ros.bag import ResultBagWriter, read_result_bag
from pickpoint.pipeline.ros.frames import camera_info, frame_to_ros2
from pickpoint.pipeline.ros.mapping import from_ros2, to_ros2
from pickpoint.pipeline.ros.types import (
    DEFAULT_PERIOD_NS,
    TOPIC_COLOR,
    TOPIC_COLOR_INFO,
    TOPIC_DEPTH,
    TOPIC_DEPTH_INFO,
    TOPIC_DETECTIONS_2D,
    TOPIC_DETECTIONS_3D,
    TOPIC_DETECTIONS_3D_BASE,
    TOPIC_HARVEST_RESULT,
    TOPIC_HARVEST_SEQUENCE,
    TOPIC_LABEL_INFO,
    TOPIC_POINTS_PREFIX,
    TOPIC_TF_STATIC,
    point_topics,
    topic_token,
    typestore,
)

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
