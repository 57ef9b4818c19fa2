"""HarvestResult <-> ROS 2 messages, and the ROS 2 (MCAP) recording of frames and results."""

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pickpoint.errors import CalibrationError, ConfigError, FileFormatError, ShapeError
from pickpoint.pipeline import HarvestResult, ros
from pickpoint.rgbd import CameraRig, Intrinsics, RGBDFrame

from ._result_samples import multi_point_result, single_point_result

AnyReader = pytest.importorskip("rosbags.highlevel").AnyReader

nan = np.nan

# RIHS01 type hashes that ROS 2's rosidl generates for vision_msgs 4.1 (the ``*__description.c``
# files of a Humble/Jazzy build): equal hashes mean equal field names, types and order.
ROS_HASHES = {
    "vision_msgs/msg/Point2D": "eab0e83f44ab4de92ceaf76dd7d0e7638f2bdd1d16ffbe16c7a136c48e407247",
    "vision_msgs/msg/Pose2D": "b0b5d1d7b4c20dd4fcde3ed1d4b289a919290572007d67a97043814db25d3648",
    "vision_msgs/msg/BoundingBox2D": (
        "008eacbb0cf8f26e83795547bed013eec3675485ef386ec056d80eaaf1c1ce2f"
    ),
    "vision_msgs/msg/BoundingBox3D": (
        "bbb73a65c163d7f9bb29009c7bde9f7faa576bd2d23299c4511d19230dab4698"
    ),
    "vision_msgs/msg/ObjectHypothesis": (
        "51da43cec11c01957a64d1e05a24acd18aae7745ec30b74348ad5f6d634f7f90"
    ),
    "vision_msgs/msg/ObjectHypothesisWithPose": (
        "41c12344c0396c48b81df12467c192d99b2a0eb1463c5c37194e4223251c80bc"
    ),
    "vision_msgs/msg/Detection2D": (
        "0d12b69df5c593b3455b7346fac8205437a7d4bcb09b9e0e0b2dde787ded38ea"
    ),
    "vision_msgs/msg/Detection2DArray": (
        "214274120007f4a683866481336b70310268cfa107aebe9d594a6acf75bda968"
    ),
    "vision_msgs/msg/Detection3D": (
        "ddd703be132ab0b69d33121f1bb034132bfbb3b0ac5f9fb1516005ba1c8a265b"
    ),
    "vision_msgs/msg/Detection3DArray": (
        "793f5eab9595ac1c0da07873cc859db42eae51f0ee76056db8562515d830e018"
    ),
    "vision_msgs/msg/VisionClass": (
        "1e4a11f0fed50b5623cb8ff26ca0e37952a48a9c074d16f804b44e9164c2037a"
    ),
    "vision_msgs/msg/LabelInfo": "3d37df4015cdf660cc851c51897f2acd957e1ca6205ba0a99aebffb9406b0783",
    "geometry_msgs/msg/Pose": "d501954e9476cea2996984e812054b68026ae0bfae789d9a10b23daf35cc90fa",
    "std_msgs/msg/Header": "f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01",
}
# ROS 2 topic names (design article "Topic and Service name mapping"): tokens of letters,
# digits and single underscores, not starting with a digit, separated by single slashes.
ROS_TOPIC = re.compile(r"(/[A-Za-z][A-Za-z0-9]*(_[A-Za-z0-9]+)*)+")


def through_cdr(msgs: dict) -> dict:
    """Serialise and deserialise each message, as a subscriber receives it."""
    store = ros.typestore()
    return {
        t: store.deserialize_cdr(store.serialize_cdr(m, m.__msgtype__), m.__msgtype__)
        for t, m in msgs.items()
    }


def no_3d(r: HarvestResult) -> HarvestResult:
    """``r`` as a run without a rig gives it: pixels only, every 3D value NaN, no order."""
    d = r.to_dict()
    for t in d["targets"]:
        t["order"], t["distance_m"] = -1, None
        for p in t["points"].values():
            p["depth_m"] = p["xyz_camera"] = p["xyz_base"] = None
    d["clusters"] = [{"id": c["id"], "members": c["members"]} for c in d["clusters"]]
    return HarvestResult.from_dict(d)


@pytest.fixture
def rig():
    return CameraRig.from_intrinsics(
        Intrinsics(500.0, 510.0, 319.5, 239.25, 640, 480, (0.1, -0.02, 0.001, 0.0, 0.003))
    )


@pytest.fixture
def frames(rig):
    rng = np.random.default_rng(0)
    out = []
    for k in range(3):
        color = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
        depth = rng.integers(0, 65536, (480, 640), dtype=np.uint16)
        out.append(RGBDFrame(color, depth, rig, f"f{k}"))
    return out


def read_bag(path: Path) -> dict[int, dict]:
    """stamp -> {topic: message} of every message in a recording."""
    out: dict[int, dict] = {}
    with AnyReader([Path(path)]) as reader:
        for conn, stamp, raw in reader.messages():
            out.setdefault(stamp, {})[conn.topic] = reader.deserialize(raw, conn.msgtype)
    return out


def image_array(msg) -> np.ndarray:
    dtype = {"rgb8": np.uint8, "16UC1": np.dtype("<u2")}[msg.encoding]
    data = np.asarray(msg.data, np.uint8).view(dtype)
    if msg.encoding == "16UC1":
        return data.reshape(msg.height, msg.width)
    return data.reshape(msg.height, msg.width, 3)


def intrinsics_of(info) -> Intrinsics:
    return Intrinsics.from_ros_camera_info(
        {"k": list(info.k), "d": list(info.d), "width": info.width, "height": info.height}
    )


# ---- the message definitions ------------------------------------------------------------------
@pytest.mark.parametrize("msgtype", sorted(ROS_HASHES))
def test_definitions_hash_as_ros_generates(msgtype):
    assert ros.typestore().hash_rihs01(msgtype) == f"RIHS01_{ROS_HASHES[msgtype]}"


# ---- HarvestResult -> messages -> HarvestResult -----------------------------------------------
@pytest.mark.parametrize(
    "make", [single_point_result, multi_point_result, lambda: multi_point_result("grasp_2")]
)
def test_round_trip_through_the_json_string_is_exact(make):
    r = make()
    msgs = through_cdr(ros.to_ros2(r, 1_700_000_000_123_456_789))
    assert ros.from_ros2(msgs).to_dict() == r.to_dict()


def test_empty_result_round_trips():
    r = HarvestResult.empty(("cut", "grasp_1"), names={0: "pickable", 1: "non-pickable"})
    msgs = ros.to_ros2(r, 0, three_d=True)
    assert msgs[ros.TOPIC_DETECTIONS_3D].detections == []
    assert msgs[ros.TOPIC_HARVEST_SEQUENCE].poses == []
    assert ros.from_ros2(through_cdr(msgs)).to_dict() == r.to_dict()


def test_topics_frames_and_stamp():
    r = multi_point_result()
    msgs = ros.to_ros2(r, 12 * 10**9 + 34, camera_frame="cam_opt", base_frame="world")
    assert sorted(msgs) == sorted(
        [
            "/pickpoint/harvest_result", "/pickpoint/detections_2d", "/pickpoint/label_info",
            "/pickpoint/detections_3d", "/pickpoint/detections_3d_base",
            "/pickpoint/harvest_sequence", "/pickpoint/points/cut", "/pickpoint/points/grasp_1",
            "/pickpoint/points/grasp_2", "/pickpoint/points/grasp_3",
        ]
    )  # fmt: skip
    assert all(ROS_TOPIC.fullmatch(t) for t in msgs)
    frames = {t: m.header.frame_id for t, m in msgs.items() if hasattr(m, "header")}
    assert frames.pop(ros.TOPIC_DETECTIONS_2D) == frames.pop(ros.TOPIC_DETECTIONS_3D) == "cam_opt"
    assert frames.pop(ros.TOPIC_LABEL_INFO) == "cam_opt"
    assert set(frames.values()) == {"world"}  # base-frame 3D, point arrays, sequence
    for m in msgs.values():
        if hasattr(m, "header"):
            assert (m.header.stamp.sec, m.header.stamp.nanosec) == (12, 34)
    assert msgs[ros.TOPIC_DETECTIONS_2D].__msgtype__ == "vision_msgs/msg/Detection2DArray"
    assert msgs[ros.TOPIC_DETECTIONS_3D].__msgtype__ == "vision_msgs/msg/Detection3DArray"
    assert msgs["/pickpoint/points/cut"].__msgtype__ == "geometry_msgs/msg/PoseArray"


def test_detection_2d_values():
    r = multi_point_result()
    dets = ros.to_ros2(r, 0)[ros.TOPIC_DETECTIONS_2D].detections
    assert [d.id for d in dets] == ["0", "1", "2"]
    d = dets[1]  # box [100, 20, 160, 90]: centre (130, 55) in corner pixels
    assert (d.bbox.center.position.x, d.bbox.center.position.y) == (129.5, 54.5)
    assert (d.bbox.size_x, d.bbox.size_y, d.bbox.center.theta) == (60.0, 70.0, 0.0)
    assert d.results[0].hypothesis.class_id == "non-pickable"
    assert d.results[0].hypothesis.score == pytest.approx(0.8)
    labels = ros.to_ros2(r, 0)[ros.TOPIC_LABEL_INFO].class_map
    assert [(c.class_id, c.class_name) for c in labels] == [(0, "pickable"), (1, "non-pickable")]


def test_detection_3d_is_the_primary_point_in_each_frame():
    r = multi_point_result()
    msgs = ros.to_ros2(r, 0)
    for topic, xyz in (
        (ros.TOPIC_DETECTIONS_3D, r.xyz_camera),
        (ros.TOPIC_DETECTIONS_3D_BASE, r.xyz_base),
    ):  # noqa: E501
        dets = msgs[topic].detections
        assert [d.id for d in dets] == ["0", "2"]  # target 1 has no cut point
        for d in dets:
            i = int(d.id)
            c, p = d.bbox.center.position, d.results[0].pose.pose.position
            assert (c.x, c.y, c.z) == (p.x, p.y, p.z) == tuple(xyz[i])
            assert (d.bbox.size.x, d.bbox.size.y, d.bbox.size.z) == (0.0, 0.0, 0.0)
            q = d.bbox.center.orientation
            assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 1.0)
            assert d.results[0].hypothesis.class_id == "pickable"
            assert d.results[0].hypothesis.score == float(r.confidence[i])


def test_named_point_arrays_skip_nan_and_the_sequence_is_the_harvest_order():
    r = multi_point_result()  # order [1, -1, 0]; grasp_3 missing on target 0, target 1 empty
    msgs = ros.to_ros2(r, 0)
    for j, name in enumerate(r.point_names):
        poses = msgs[f"/pickpoint/points/{name}"].poses
        want = [tuple(p) for p in r.points_xyz_base[:, j] if np.isfinite(p).all()]
        assert [(p.position.x, p.position.y, p.position.z) for p in poses] == want
    assert len(msgs["/pickpoint/points/grasp_3"].poses) == 1
    seq = [
        (p.position.x, p.position.y, p.position.z) for p in msgs[ros.TOPIC_HARVEST_SEQUENCE].poses
    ]  # noqa: E501
    assert seq == [tuple(r.xyz_base[2]), tuple(r.xyz_base[0])]
    for m in msgs.values():  # no NaN anywhere in the 3D messages
        for p in getattr(m, "poses", []):
            assert np.isfinite([p.position.x, p.position.y, p.position.z]).all()


def test_result_without_3d_maps_to_2d_only():
    r = no_3d(multi_point_result())
    msgs = ros.to_ros2(r, 0)
    assert sorted(msgs) == [ros.TOPIC_DETECTIONS_2D, ros.TOPIC_HARVEST_RESULT, ros.TOPIC_LABEL_INFO]
    assert len(msgs[ros.TOPIC_DETECTIONS_2D].detections) == 3
    assert ros.from_ros2(through_cdr(msgs)).to_dict() == r.to_dict()
    forced = ros.to_ros2(r, 0, three_d=True)  # a frame with a rig: empty 3D arrays
    assert forced[ros.TOPIC_DETECTIONS_3D_BASE].detections == []
    assert forced["/pickpoint/points/cut"].poses == []
    assert ros.TOPIC_DETECTIONS_3D not in ros.to_ros2(multi_point_result(), 0, three_d=False)


def test_point_names_are_sanitised_into_unique_topic_names():
    assert ros.topic_token("grasp__1") == "grasp_1"
    assert ros.topic_token("Stiel-Ö 2/x") == "Stiel_2_x"
    assert ros.topic_token("9th") == "p_9th"
    assert ros.topic_token("_") == "p"
    topics = ros.point_topics(("grasp_1", "grasp__1", "grasp___1"))
    assert list(topics.values()) == [
        "/pickpoint/points/grasp_1", "/pickpoint/points/grasp_1_2", "/pickpoint/points/grasp_1_3"
    ]  # fmt: skip
    # a result whose point names are valid for pickpoint but not as ROS tokens
    r = HarvestResult.from_single_point(
        [0], [0.9], [[0, 0, 9, 9]], [[4, 1]], [0.8], [0.5], [[0, 0, 0.5]], [[0, 0, 0.5]],
        [0.5], [0], point_name="stem__cut_",
    )  # fmt: skip
    msgs = ros.to_ros2(r, 0)
    assert "/pickpoint/points/stem_cut" in msgs
    assert all(ROS_TOPIC.fullmatch(t) for t in msgs)


# ---- rebuilt without the JSON string ---------------------------------------------------------
def test_rebuilt_from_vision_msgs_alone_keeps_what_they_carry():
    r = multi_point_result()
    msgs = through_cdr(ros.to_ros2(r, 0))
    del msgs[ros.TOPIC_HARVEST_RESULT]
    got = ros.from_ros2(msgs)
    assert got.point_names == ("cut",) and got.primary_point == "cut"
    assert got.names == r.names
    np.testing.assert_array_equal(got.class_id, r.class_id)
    np.testing.assert_array_equal(got.confidence, r.confidence)
    np.testing.assert_array_equal(got.xyxy, r.xyxy)  # exact: the pixel shift is undone
    np.testing.assert_array_equal(got.xyz_camera, r.xyz_camera)
    np.testing.assert_array_equal(got.xyz_base, r.xyz_base)
    np.testing.assert_array_equal(got.order, r.order)
    np.testing.assert_array_equal(got.depth_m, np.float32(r.xyz_camera[:, 2]))
    np.testing.assert_array_equal(
        got.distance_m, np.linalg.norm(r.xyz_camera, axis=1).astype(np.float32)
    )
    # lost: pixels of the points, the other named points, attributes and frame data
    assert np.isnan(got.points_xy).all() and np.isnan(got.points_conf).all()
    assert got.attributes == {} and got.counts == {} and got.clusters == []
    assert got.method == "starbl" and got.frame_id == "" and got.image_size == (0, 0)


# pixel coordinates: 0, or 1/1024 px .. 8192 px (every sum and difference is exact in float64;
# below 1/1024 px beside an 8192 px coordinate the float64 rounding shows, some 1e-12 px)
coord = st.one_of(st.just(0.0), st.floats(2**-10, 2**13, width=32))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(coord, coord, coord, coord), max_size=5))
def test_boxes_survive_the_pixel_convention_shift_exactly(boxes):
    xyxy = [[min(a, c), min(b, d), max(a, c), max(b, d)] for a, b, c, d in boxes]
    n = len(xyxy)
    r = HarvestResult.from_single_point(
        [0] * n, [0.5] * n, np.reshape(xyxy, (n, 4)), np.full((n, 2), nan), [nan] * n,
        [nan] * n, np.full((n, 3), nan), np.full((n, 3), nan), [nan] * n, [-1] * n,
        names={0: "pickable"},
    )  # fmt: skip
    msgs = through_cdr(ros.to_ros2(r, 0))
    del msgs[ros.TOPIC_HARVEST_RESULT]
    np.testing.assert_array_equal(ros.from_ros2(msgs).xyxy, r.xyxy)


def test_rebuilt_without_label_info_numbers_classes_by_first_appearance():
    r = single_point_result()  # classes 0, 1, 0
    r.names = {0: "ripe", 1: "unripe"}
    r.class_id[:] = [1, 0, 1]  # the first target is now "unripe"
    msgs = ros.to_ros2(r, 0)
    for t in (ros.TOPIC_HARVEST_RESULT, ros.TOPIC_LABEL_INFO):
        del msgs[t]
    got = ros.from_ros2(msgs)
    assert got.names == {0: "unripe", 1: "ripe"}
    assert got.class_names() == ["unripe", "ripe", "unripe"]


def test_rebuilt_2d_only_and_image_size_from_camera_info(rig):
    r = no_3d(single_point_result())
    msgs = ros.to_ros2(r, 0)
    del msgs[ros.TOPIC_HARVEST_RESULT]
    msgs[ros.TOPIC_COLOR_INFO] = ros.camera_info(rig.color, 0, "cam")
    got = ros.from_ros2(through_cdr(msgs))
    assert got.image_size == (640, 480) and len(got) == 3
    assert np.isnan(got.xyz_base).all() and (got.order == -1).all()


def test_from_ros2_refuses_bad_messages():
    msgs = ros.to_ros2(multi_point_result(), 0)
    with pytest.raises(FileFormatError, match="/pickpoint/harvest_result carries"):
        ros.from_ros2({ros.TOPIC_HARVEST_RESULT: msgs[ros.TOPIC_DETECTIONS_2D]})
    with pytest.raises(FileFormatError, match="neither /pickpoint/harvest_result"):
        ros.from_ros2({ros.TOPIC_LABEL_INFO: msgs[ros.TOPIC_LABEL_INFO]})
    bad = ros.typestore().types["std_msgs/msg/String"](data='{"schema": "other/1"}')
    with pytest.raises(FileFormatError, match="/pickpoint/harvest_result: .*not a pickpoint"):
        ros.from_ros2({ros.TOPIC_HARVEST_RESULT: bad})
    path = ros.typestore().types["std_msgs/msg/String"](data="/etc/hostname")
    with pytest.raises(FileFormatError, match="expected a JSON object"):
        ros.from_ros2({ros.TOPIC_HARVEST_RESULT: path})  # text is never taken for a file path
    del msgs[ros.TOPIC_HARVEST_RESULT]
    msgs[ros.TOPIC_DETECTIONS_2D].detections[0].id = "7"
    with pytest.raises(FileFormatError, match=r"detections\[0\]\.id is '7'"):
        ros.from_ros2(msgs)


def test_to_ros2_refuses_bad_stamps_and_frames():
    r = single_point_result()
    for stamp in (-1, 2**31 * 10**9, 1.5, True):
        with pytest.raises(ConfigError, match="stamp_ns"):
            ros.to_ros2(r, stamp)
    with pytest.raises(ConfigError, match="camera_frame"):
        ros.to_ros2(r, 0, camera_frame="")
    r.names = {70000: "x"}
    r.class_id[:] = 70000
    with pytest.raises(ShapeError, match="uint16"):
        ros.to_ros2(r, 0)


# ---- the recording ----------------------------------------------------------------------------
def test_bag_round_trip_images_camera_info_and_results(tmp_path, frames, rig):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [90, 0, 30], degrees=True).as_matrix()
    T[:3, 3] = [0.1, -0.2, 0.8]
    results = [multi_point_result(), no_3d(single_point_result()), multi_point_result("grasp_1")]
    stamps = [5_000_000_000, 5_033_000_000, 5_066_000_001]
    path = tmp_path / "run.mcap"
    with ros.ResultBagWriter(path, T_base_camera=T) as bag:
        for f, r, s in zip(frames, results, stamps, strict=True):
            assert bag.write(f, r, s) == s
    assert path.is_file() and [p.name for p in tmp_path.iterdir()] == ["run.mcap"]
    got = read_bag(path)
    assert sorted(got) == stamps
    for f, r, s in zip(frames, results, stamps, strict=True):
        m = got[s]
        np.testing.assert_array_equal(image_array(m[ros.TOPIC_COLOR]), f.color)
        np.testing.assert_array_equal(image_array(m[ros.TOPIC_DEPTH]), f.depth)
        assert m[ros.TOPIC_COLOR].header.frame_id == m[ros.TOPIC_DEPTH].header.frame_id
        assert intrinsics_of(m[ros.TOPIC_COLOR_INFO]) == rig.color
        assert intrinsics_of(m[ros.TOPIC_DEPTH_INFO]) == rig.color  # registered depth
        assert m[ros.TOPIC_COLOR_INFO].distortion_model == "plumb_bob"
        assert ros.from_ros2(m).to_dict() == r.to_dict()
        assert all(
            (x.header.stamp.sec * 10**9 + x.header.stamp.nanosec) == s
            for x in m.values()
            if hasattr(x, "header")
        )
    assert ros.TOPIC_DETECTIONS_3D in got[stamps[1]]  # a rig: 3D topics, empty, every frame
    assert got[stamps[1]][ros.TOPIC_DETECTIONS_3D].detections == []
    (tf,) = got[stamps[0]][ros.TOPIC_TF_STATIC].transforms
    assert (tf.header.frame_id, tf.child_frame_id) == ("base_link", "camera_color_optical_frame")
    q = tf.transform.rotation
    np.testing.assert_allclose(Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix(), T[:3, :3],
                               atol=1e-12)  # fmt: skip
    t = tf.transform.translation
    assert (t.x, t.y, t.z) == (0.1, -0.2, 0.8)
    assert all(ros.TOPIC_TF_STATIC not in got[s] for s in stamps[1:])
    back = list(ros.read_result_bag(path))
    assert [s for s, _ in back] == stamps
    assert [x.to_dict() for _, x in back] == [r.to_dict() for r in results]


def test_bag_folder_steady_clock_and_topics(tmp_path, frames):
    path = tmp_path / "bag"
    with ros.ResultBagWriter(path, compress=False) as bag:
        for f in frames:
            bag.write(f, multi_point_result())
        bag.write(None, multi_point_result())  # the result only
    assert sorted(p.name for p in path.iterdir()) == ["bag.mcap", "metadata.yaml"]
    assert "storage_identifier: mcap" in (path / "metadata.yaml").read_text()
    got = read_bag(path)
    assert sorted(got) == [0, 100_000_000, 200_000_000, 300_000_000]
    assert ros.TOPIC_COLOR not in got[300_000_000]
    with AnyReader([path]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert types[ros.TOPIC_COLOR] == "sensor_msgs/msg/Image"
    assert types[ros.TOPIC_COLOR_INFO] == "sensor_msgs/msg/CameraInfo"
    assert types[ros.TOPIC_DETECTIONS_3D_BASE] == "vision_msgs/msg/Detection3DArray"
    assert types[ros.TOPIC_HARVEST_RESULT] == "std_msgs/msg/String"
    assert ros.TOPIC_TF_STATIC not in types  # no hand-eye and registered depth: no TF
    assert all(q == [] for q in qos.values())


def test_bag_with_unregistered_depth(tmp_path):
    color_k = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    depth_k = Intrinsics(250.0, 250.0, 159.5, 119.5, 320, 240)
    T = np.eye(4)
    T[0, 3] = 0.015
    rig = CameraRig(color_k, depth_k, T)
    rng = np.random.default_rng(1)
    f = RGBDFrame(
        rng.integers(0, 256, (480, 640, 3), dtype=np.uint8),
        rng.integers(1, 5000, (240, 320), dtype=np.uint16),
        rig,
    )
    path = tmp_path / "d.mcap"
    with ros.ResultBagWriter(path) as bag:
        bag.write(f, no_3d(single_point_result()))
    (m,) = read_bag(path).values()
    np.testing.assert_array_equal(image_array(m[ros.TOPIC_DEPTH]), f.depth)
    assert m[ros.TOPIC_DEPTH].header.frame_id == "camera_depth_optical_frame"
    assert m[ros.TOPIC_DEPTH_INFO].header.frame_id == "camera_depth_optical_frame"
    assert intrinsics_of(m[ros.TOPIC_DEPTH_INFO]) == depth_k
    (tf,) = m[ros.TOPIC_TF_STATIC].transforms
    assert (tf.header.frame_id, tf.child_frame_id) == (
        "camera_color_optical_frame", "camera_depth_optical_frame"
    )  # fmt: skip
    assert tf.transform.translation.x == 0.015


def test_colour_only_frame_and_writer_rig(tmp_path, rig):
    color = np.full((480, 640, 4), 7, np.uint8)  # an R, G, B, D image: colour only
    path = tmp_path / "c.mcap"
    with ros.ResultBagWriter(path, rig=rig) as bag:
        bag.write(color, single_point_result())
    (m,) = read_bag(path).values()
    np.testing.assert_array_equal(image_array(m[ros.TOPIC_COLOR]), color[..., :3])
    assert ros.TOPIC_DEPTH not in m and intrinsics_of(m[ros.TOPIC_COLOR_INFO]) == rig.color


def test_bag_is_valid_after_an_exception(tmp_path, frames):
    path = tmp_path / "x.mcap"
    with pytest.raises(RuntimeError, match="boom"):
        with ros.ResultBagWriter(path) as bag:
            bag.write(frames[0], multi_point_result())
            raise RuntimeError("boom")
    assert [s for s, _ in ros.read_result_bag(path)] == [0]
    assert [p.name for p in tmp_path.iterdir()] == ["x.mcap"]  # no temporary folder left


def test_writer_refuses_bad_input(tmp_path, frames):
    path = tmp_path / "r.mcap"
    with ros.ResultBagWriter(path) as bag:
        bag.write(frames[0], multi_point_result(), 10)
        with pytest.raises(ConfigError, match="stamp_ns 10 was already written"):
            bag.write(frames[1], multi_point_result(), 10)
        r = single_point_result()
        r.image_size = (320, 240)
        with pytest.raises(ShapeError, match=r"image_size \(320, 240\)"):
            bag.write(frames[1], r, 20)
    with pytest.raises(ConfigError, match="closed"):
        bag.write(frames[1], multi_point_result())
    with pytest.raises(FileFormatError, match="exists; pass overwrite=True"):
        ros.ResultBagWriter(path)
    with ros.ResultBagWriter(path, overwrite=True) as bag:
        bag.write(frames[2], multi_point_result(), 99)
    assert [s for s, _ in ros.read_result_bag(path)] == [99]
    (tmp_path / "folder").mkdir()
    with pytest.raises(FileFormatError, match="refusing to replace it"):
        ros.ResultBagWriter(tmp_path / "folder", overwrite=True)
    with pytest.raises(CalibrationError, match="T_base_camera"):
        ros.ResultBagWriter(tmp_path / "s.mcap", T_base_camera=np.eye(4) * 2)
    assert not (tmp_path / "s.mcap").exists()


def test_read_result_bag_refuses_other_files(tmp_path):
    (tmp_path / "no.mcap").write_bytes(b"not a bag")
    with pytest.raises(FileFormatError, match="not a readable ROS bag"):
        list(ros.read_result_bag(tmp_path / "no.mcap"))


def test_bag_reads_back_through_pickpoint_frame_source(tmp_path, frames, rig):
    sources = pytest.importorskip("pickpoint.rgbd.sources")
    if not hasattr(sources, "open_source"):
        pytest.skip("pickpoint.rgbd.sources has no open_source")
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", 45, degrees=True).as_matrix()
    T[:3, 3] = [0.3, 0.0, 1.1]
    path = tmp_path / "loop.mcap"
    with ros.ResultBagWriter(path, T_base_camera=T) as bag:
        for f in frames:
            bag.write(f, multi_point_result())
    src = sources.open_source(path, base_frame="base_link")
    items = list(src)
    assert [i.stamp_ns for i in items] == [0, 100_000_000, 200_000_000]
    assert src.rig == rig
    np.testing.assert_allclose(src.T_base_camera, T, atol=1e-12)
    for item, f in zip(items, frames, strict=True):
        got = item.load()
        np.testing.assert_array_equal(got.color, f.color)
        np.testing.assert_array_equal(got.depth, f.depth)
