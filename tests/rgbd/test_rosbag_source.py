"""The ROS recording source: ROS 1 bags, ROS 2 bags (sqlite3, mcap) and MCAP files written here
with ``rosbags`` from synthetic frames, read back bit-exact (every colour and depth encoding,
row padding, big-endian), paired by stamp, with the rig from CameraInfo and the hand-eye from
tf; and the bad input a robot's recordings bring (docs/robot-io.md)."""

import shutil

import cv2
import numpy as np
import pytest

from pickpoint.errors import CalibrationError, FileFormatError, PickpointError
from pickpoint.rgbd import CameraRig, Intrinsics
from pickpoint.rgbd.sources import RosbagSource, bag_info, open_source
from pickpoint.rgbd.sources._bagio import BagDamagedError
from pickpoint.rgbd.sources.rosbag import format_bag_info, pair_stamps
from pickpoint.rgbd.toyscene import ToyScene, render_toy_scene
from tests.rgbd import bagwriter as bw

T0 = 1_700_000_000 * 10**9  # a plausible epoch stamp
DT = 33_333_333  # 30 Hz
KINDS = ["ros1", "sqlite3", "mcap"]


@pytest.fixture(scope="module")
def scene():
    intr = Intrinsics(200.0, 200.0, 79.5, 59.5, 160, 120)
    color, depth, _ = render_toy_scene(ToyScene(), intr)
    rng = np.random.default_rng(0)
    colors = [np.clip(color.astype(int) + rng.integers(-20, 20, color.shape), 0, 255)
              .astype(np.uint8) for _ in range(4)]  # fmt: skip
    depths = [np.where(depth > 0, depth + 7 * i, 0).astype(np.uint16) for i in range(4)]
    depths[1][0, :3] = 0  # holes survive
    return intr, colors, depths


def _path(tmp_path, kind, name="rec"):
    return tmp_path / (f"{name}.bag" if kind == "ros1" else name)


def _rec(scene, n=4, **kw):
    intr, colors, depths = scene
    st = [T0 + i * DT for i in range(n)]
    kw.setdefault("info", intr)
    return bw.Recording(colors[:n], st, depths[:n], [s + 2_000_000 for s in st], **kw)


def _frames(src):
    return [(item, item.load()) for item in src]


# ---- read back bit-exact --------------------------------------------------------------------
@pytest.mark.parametrize(
    "kind, compression", [("ros1", ""), ("ros1", "lz4"), ("sqlite3", ""), ("mcap", ""),
                          ("mcap", "zstd")]
)  # fmt: skip
def test_raw_rgb8_16uc1_round_trip_is_bit_exact_with_rig_from_camera_info(
    tmp_path, scene, kind, compression
):
    intr, colors, depths = scene
    path = bw.write(_path(tmp_path, kind), _rec(scene), kind, compression)
    src = open_source(path)
    assert isinstance(src, RosbagSource) and len(src) == 4
    assert src.stats["paired"] == 4 and src.stats["unpaired_color"] == 0
    assert src.rig == CameraRig.from_intrinsics(intr)
    got = _frames(src)
    for i, (item, f) in enumerate(got):
        np.testing.assert_array_equal(f.color, colors[i])
        np.testing.assert_array_equal(f.depth, depths[i])
        assert f.rig == src.rig and f.frame_id == item.frame_id
        assert item.stamp_ns == T0 + i * DT
        assert item.frame_id == f"f{i:06d}_{T0 + i * DT}"
        assert item.origin == f"{path}:{bw.COLOR_TOPIC}@{T0 + i * DT}"
    assert src.T_base_camera is None


def test_an_mcap_file_and_a_folder_without_metadata_are_read(tmp_path, scene):
    _, colors, _ = scene
    bag = bw.write(tmp_path / "rec", _rec(scene), "mcap")
    alone = tmp_path / "alone.mcap"
    shutil.copy(bw.storage_file(bag), alone)
    (bag / "metadata.yaml").unlink()  # a recorder that died before writing it
    for path in (alone, bag):
        got = _frames(open_source(path))
        assert len(got) == 4
        np.testing.assert_array_equal(got[2][1].color, colors[2])


@pytest.mark.parametrize("enc", ["rgb8", "bgr8", "rgba8", "bgra8", "mono8", "png"])
def test_every_lossless_colour_encoding_reads_back_exactly(tmp_path, scene, enc):
    _, colors, _ = scene
    path = bw.write(tmp_path / "rec", _rec(scene, 2, color_encoding=enc), "mcap")
    got = _frames(open_source(path))
    want = colors[1]
    if enc == "mono8":
        g = cv2.cvtColor(want, cv2.COLOR_RGB2GRAY)
        want = np.dstack([g, g, g])
    np.testing.assert_array_equal(got[1][1].color, want)


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_jpeg_colour_equals_opencvs_own_decode(tmp_path, scene, kind):
    _, colors, _ = scene
    path = bw.write(_path(tmp_path, kind), _rec(scene, 2, color_encoding="jpeg"), kind)
    got = _frames(open_source(path))
    ok, buf = cv2.imencode(".jpg", colors[0][..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 90])
    want = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)[..., ::-1]
    np.testing.assert_array_equal(got[0][1].color, want)


@pytest.mark.parametrize("enc", ["16UC1", "mono16", "cd16", "png16"])
def test_16bit_depth_encodings_read_back_exactly(tmp_path, scene, enc):
    _, _, depths = scene
    path = bw.write(tmp_path / "rec", _rec(scene, 2, depth_encoding=enc), "sqlite3")
    got = _frames(open_source(path))
    np.testing.assert_array_equal(got[1][1].depth, depths[1])


def test_32fc1_metres_with_nan_holes_become_millimetres(tmp_path, scene):
    _, _, depths = scene
    metres = [np.where(d > 0, d / 1000.0, np.nan).astype(np.float32) for d in depths]
    rec = _rec(scene, 2, depth_encoding="32FC1")
    rec.depths = metres[:2]
    got = _frames(open_source(bw.write(tmp_path / "rec", rec, "mcap")))
    np.testing.assert_array_equal(got[1][1].depth, depths[1])  # NaN -> 0, metres -> mm


def test_32fc1_compressed_depth_decodes_the_inverse_depth_quantisation(tmp_path, scene):
    _, _, depths = scene
    metres = np.where(depths[0] > 0, depths[0] / 1000.0, np.nan).astype(np.float32)
    rec = _rec(scene, 1, depth_encoding="cd32")
    rec.depths = [metres]
    got = _frames(open_source(bw.write(tmp_path / "rec", rec, "mcap")))
    want = bw.cd32_expected(metres)
    mm = np.rint(np.where(np.isfinite(want), want, 0) * 1000).astype(np.uint16)
    np.testing.assert_array_equal(got[0][1].depth, mm)
    assert np.abs(got[0][1].depth.astype(int) - depths[0]).max() <= 10  # quantisation at ~0.8 m


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_row_padding_and_big_endian_depth(tmp_path, scene, kind):
    _, colors, depths = scene
    rec = _rec(scene, 2, pad=6, bigendian=True, color_encoding="bgr8")
    got = _frames(open_source(bw.write(_path(tmp_path, kind), rec, kind)))
    np.testing.assert_array_equal(got[1][1].color, colors[1])
    np.testing.assert_array_equal(got[1][1].depth, depths[1])


def test_depth_scale_of_a_given_rig_scales_raw_units(tmp_path, scene):
    intr, _, depths = scene
    path = bw.write(tmp_path / "rec", _rec(scene, 1), "mcap")
    rig = CameraRig(intr, depth_scale=0.0005)  # raw units of 0.5 mm
    f = _frames(open_source(path, rig=rig))[0][1]
    np.testing.assert_array_equal(f.depth, np.rint(depths[0] * 0.5).astype(np.uint16))
    assert f.rig is rig


# ---- pairing ----------------------------------------------------------------------------------
def test_pair_stamps_nearest_first_each_used_once():
    assert pair_stamps([0, 100, 200], [5, 190], 20) == {0: 0, 2: 1}
    # one depth between two colours goes to the closer colour only
    assert pair_stamps([0, 30], [18], 20) == {1: 0}
    assert pair_stamps([0, 10], [4, 6], 20) == {0: 0, 1: 1}  # 0-4 (4), 10-6 (4) beat 0-6
    assert pair_stamps([], [1], 5) == {} and pair_stamps([1], [], 5) == {}
    assert pair_stamps([0], [21], 20) == {}


@pytest.mark.parametrize("kind", KINDS)
def test_jittered_stamps_and_dropped_messages_pair_correctly(tmp_path, scene, kind):
    intr, colors, depths = scene
    n = 12
    rng = np.random.default_rng(3)
    cst = [T0 + i * DT for i in range(n)]
    dst = [s + int(rng.integers(-8, 9)) * 1_000_000 for s in cst]
    cs = [colors[i % 4] for i in range(n)]
    ds = [np.where(depths[0] > 0, depths[0] + i, 0).astype(np.uint16) for i in range(n)]
    cs[3] = None  # colour 3 dropped: depth 3 unpaired
    ds[7] = ds[8] = None  # depth 7, 8 dropped: colours 7, 8 unpaired
    dst[10] = cst[10] + 25_000_000  # out of tolerance: colour 10 and depth 10 unpaired
    rec = bw.Recording(cs, cst, ds, dst, info=intr)
    src = open_source(bw.write(_path(tmp_path, kind), rec, kind), tolerance_ms=20)
    # colour 3: its depth is 33 +- 8 ms from colours 2 and 4; colours 7, 8 and 10 likewise
    assert src.stats == {
        "color": 11, "depth": 10, "frames": 8, "paired": 8, "unpaired_color": 3,
        "unpaired_depth": 2, "stamps_backwards": 0, "unreadable": 0, "damaged": 0,
    }  # fmt: skip
    got = _frames(src)
    idx = [round((item.stamp_ns - T0) / DT) for item, _ in got]
    assert idx == [0, 1, 2, 4, 5, 6, 9, 11]
    for (_, f), i in zip(got, idx, strict=True):
        assert int(f.depth.max()) == int(depths[0].max()) + i  # its own depth message
        np.testing.assert_array_equal(f.color, colors[i % 4])
    assert any("unpaired: 3 colour, 2 depth" in n for n in src.notes)


def test_stamps_going_backwards_are_sorted_paired_and_reported(tmp_path, scene):
    intr, colors, depths = scene
    # a camera clock reset: frames 0-2 have stamps 10 s later than frames 3-5, which were
    # received 5 s after them; sorted by stamp, 3-5 come first (a second stream reads 0-2)
    cst = [T0 + 10 * 10**9 + i * DT for i in range(3)] + [T0 + i * DT for i in range(3)]
    log = [T0 + i * DT for i in range(3)] + [T0 + 5 * 10**9 + i * DT for i in range(3)]
    ds = [np.where(depths[0] > 0, depths[0] + i, 0).astype(np.uint16) for i in range(6)]
    rec = bw.Recording([colors[i % 4] for i in range(6)], cst, ds, [s + 1_000_000 for s in cst],
                       info=intr, log_times=log, depth_log_times=[t + 1 for t in log])  # fmt: skip
    src = open_source(bw.write(tmp_path / "rec", rec, "mcap"))
    assert src.stats["stamps_backwards"] == 2  # colour and depth each jump once
    assert any("go backwards 2 time(s)" in n for n in src.notes)
    assert len(src._runs()) == 2  # noqa: SLF001 - two forward streams serve it
    got = _frames(src)
    assert [item.stamp_ns for item, _ in got] == sorted(cst)
    for (_, f), i in zip(got, [3, 4, 5, 0, 1, 2], strict=True):
        assert int(f.depth.max()) == int(depths[0].max()) + i  # paired with its own depth
        np.testing.assert_array_equal(f.color, colors[i % 4])
    assert len({item.frame_id for item, _ in got}) == 6


def test_zero_header_stamps_fall_back_to_receive_time(tmp_path, scene):
    intr, colors, depths = scene
    log = [T0 + i * DT for i in range(3)]
    rec = bw.Recording(colors[:3], [0, 0, 0], depths[:3], [0, 0, 0], info=intr, log_times=log,
                       depth_log_times=[t + 1_000_000 for t in log])  # fmt: skip
    src = open_source(bw.write(tmp_path / "rec", rec, "mcap"))
    assert sum("no header stamps" in n for n in src.notes) == 2
    got = _frames(src)
    assert [item.stamp_ns for item, _ in got] == log
    np.testing.assert_array_equal(got[2][1].depth, depths[2])


# ---- rig and hand-eye -------------------------------------------------------------------------
def _rot(axis_angle):
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(axis_angle).as_matrix()


@pytest.mark.parametrize("kind", KINDS)
def test_T_base_camera_from_a_static_tf_chain(tmp_path, scene, kind):
    A = np.eye(4)
    A[:3, :3], A[:3, 3] = _rot([0.1, -0.2, 0.3]), [0.4, 0.0, 0.9]
    B = np.eye(4)
    B[:3, :3], B[:3, 3] = _rot([-np.pi / 2, 0, -np.pi / 2]), [0.0, 0.015, 0.0]
    tfs = [bw.Tf("base_link", "camera_link", A), bw.Tf("camera_link", bw.COLOR_FRAME, B),
           bw.Tf("base_link", "odom_unrelated", np.eye(4))]  # fmt: skip
    path = bw.write(_path(tmp_path, kind), _rec(scene, 2, tfs=tfs), kind)
    src = open_source(path, base_frame="base_link")
    np.testing.assert_allclose(src.T_base_camera, A @ B, atol=1e-12)
    # the inverse direction composes too (camera above base in the tree)
    src2 = open_source(path, base_frame=bw.COLOR_FRAME, camera_frame="base_link")
    np.testing.assert_allclose(src2.T_base_camera, np.linalg.inv(A @ B), atol=1e-12)


def test_moving_tf_uses_the_transform_nearest_the_first_frame_and_says_so(tmp_path, scene):
    tfs = []
    for k, dt in enumerate([-5 * DT, 1_000_000, 9 * DT]):
        T = np.eye(4)
        T[0, 3] = 0.1 * (k + 1)
        tfs.append(bw.Tf("base_link", bw.COLOR_FRAME, T, static=False, stamp_ns=T0 + dt))
    src = open_source(bw.write(tmp_path / "rec", _rec(scene, 2, tfs=tfs), "mcap"),
                      base_frame="base_link")  # fmt: skip
    assert src.T_base_camera[0, 3] == pytest.approx(0.2)
    assert any("move" in n and "nearest the first frame" in n for n in src.notes)


def test_tf_problems_are_calibration_errors_when_the_hand_eye_is_asked_for(tmp_path, scene):
    bad = np.eye(4)
    bad[:3, 3] = [500.0, 0, 0]  # millimetres
    path = bw.write(tmp_path / "rec", _rec(scene, 2, tfs=[bw.Tf("base_link", bw.COLOR_FRAME,
                                                                 bad)]), "mcap")  # fmt: skip
    src = open_source(path, base_frame="base_link")
    with pytest.raises(CalibrationError, match="millimetres given where metres are expected"):
        _ = src.T_base_camera
    assert len(_frames(src)) == 2  # frames are still readable
    with pytest.raises(CalibrationError, match="no tf chain from 'world'.*frames in /tf_static"):
        _ = open_source(path, base_frame="world").T_base_camera
    nothing = bw.write(tmp_path / "none", _rec(scene, 1), "mcap")
    with pytest.raises(CalibrationError, match="has no /tf or /tf_static"):
        _ = open_source(nothing, base_frame="base_link").T_base_camera


def test_depth_with_its_own_intrinsics_gives_an_unregistered_rig_with_tf_extrinsic(tmp_path, scene):
    intr, colors, depths = scene
    dintr = Intrinsics(190.0, 190.0, 80.0, 60.0, 160, 120)
    E = np.eye(4)
    E[0, 3] = 0.015
    rec = _rec(scene, 1, depth_info=dintr, depth_frame_id="camera_depth_optical_frame",
               tfs=[bw.Tf(bw.COLOR_FRAME, "camera_depth_optical_frame", E)])  # fmt: skip
    src = open_source(bw.write(tmp_path / "rec", rec, "mcap"))
    assert src.rig.color == intr and src.rig.depth == dintr
    np.testing.assert_allclose(src.rig.T_color_depth, E, atol=1e-12)
    assert not src.rig.is_registered
    rec.tfs = []
    src = open_source(bw.write(tmp_path / "rec2", rec, "mcap"))
    np.testing.assert_array_equal(src.rig.T_color_depth, np.eye(4))
    assert any("identity extrinsic assumed" in n for n in src.notes)


def test_depth_without_camera_info_gives_no_rig_and_says_so(tmp_path, scene):
    path = bw.write(tmp_path / "rec", _rec(scene, 2, info=None), "mcap")
    src = open_source(path)
    assert src.rig is None
    assert any("no CameraInfo beside /camera/color/image_raw" in n for n in src.notes)
    f = _frames(src)[0][1]
    assert f.rig is None and f.depth.any()


def test_info_topic_given_and_uncalibrated_camera_info(tmp_path, scene):
    intr, _, _ = scene
    rec = _rec(scene, 1, info_topic="/elsewhere/info")
    path = bw.write(tmp_path / "rec", rec, "mcap")
    assert open_source(path).rig is None  # not beside the colour topic
    assert open_source(path, info_topic="/elsewhere/info").rig.color == intr
    with pytest.raises(FileFormatError, match="CameraInfo topics there are: /elsewhere/info"):
        open_source(path, info_topic="/nope")


def test_camera_info_of_another_size_is_refused_clearly(tmp_path, scene):
    rec = _rec(scene, 1, info=Intrinsics(400.0, 400.0, 159.5, 119.5, 320, 240))
    src = open_source(bw.write(tmp_path / "rec", rec, "mcap"))
    with pytest.raises(CalibrationError, match="is for 320x240 but /camera/color/image_raw"):
        _ = src.rig


# ---- topics -----------------------------------------------------------------------------------
def test_a_topic_that_does_not_exist_lists_the_image_topics(tmp_path, scene):
    path = bw.write(tmp_path / "rec", _rec(scene, 1), "mcap")
    with pytest.raises(FileFormatError) as info:
        open_source(path, color_topic="/camera/rgb/image")
    msg = str(info.value)
    assert "--color-topic /camera/rgb/image is not in the recording" in msg
    assert "/camera/color/image_raw (sensor_msgs/Image, rgb8)" in msg
    assert "/camera/aligned_depth_to_color/image_raw (sensor_msgs/Image, 16UC1)" in msg
    with pytest.raises(FileFormatError, match="is a sensor_msgs/CameraInfo, not an image"):
        open_source(path, depth_topic=bw.INFO_TOPIC)
    with pytest.raises(FileFormatError, match="carries a depth image"):
        open_source(path, color_topic=bw.DEPTH_TOPIC)


def test_several_candidates_need_a_topic_and_raw_beats_its_compressed_transport(tmp_path, scene):
    rec = _rec(scene, 2, extra_images={"/camera/infra1/image_rect_raw": "mono8"})
    path = bw.write(tmp_path / "rec", rec, "mcap")
    with pytest.raises(FileFormatError, match="several colour topics .* pick one with --color"):
        open_source(path)
    assert len(open_source(path, color_topic=bw.COLOR_TOPIC)) == 2
    rec = _rec(scene, 2, extra_images={bw.COLOR_TOPIC + "/compressed": "jpeg"})
    src = open_source(bw.write(tmp_path / "both", rec, "mcap"))
    assert src.color_topic == bw.COLOR_TOPIC
    assert any("not its transport /camera/color/image_raw/compressed" in n for n in src.notes)
    jpeg = open_source(tmp_path / "both", color_topic=bw.COLOR_TOPIC + "/compressed")
    assert jpeg.info_topic == bw.INFO_TOPIC  # camera_info beside the transport's base topic


def test_no_image_topics_and_colour_only_recordings(tmp_path, scene):
    rec = _rec(scene, 2)
    rec.colors, rec.depths = [None, None], [None, None]
    rec.info = None
    rec.tfs = [bw.Tf("a", "b", np.eye(4))]
    with pytest.raises(FileFormatError, match="no image topics .*topics there are: /tf_static"):
        open_source(bw.write(tmp_path / "empty", rec, "mcap"))
    rec = _rec(scene, 2)
    rec.depths, rec.depth_stamps = [], []
    src = open_source(bw.write(tmp_path / "rgb", rec, "mcap"))
    assert src.depth_topic is None and len(src) == 2
    assert any("colour only" in n for n in src.notes)
    frame = _frames(src)[0][1]
    assert isinstance(frame, np.ndarray) and frame.shape == (120, 160, 3)


def test_unsupported_encodings_are_refused_up_front_naming_the_supported_ones(tmp_path, scene):
    path = bw.write(tmp_path / "rec", _rec(scene, 1, color_encoding="bayer_rggb8"), "mcap")
    with pytest.raises(FileFormatError, match="no supported colour image topic") as info:
        open_source(path)
    assert "bayer_rggb8" in str(info.value) and "rgb8, bgr8, rgba8, bgra8, mono8" in str(info.value)
    with pytest.raises(FileFormatError, match="carries an unsupported image .'bayer_rggb8'."):
        open_source(path, color_topic=bw.COLOR_TOPIC)


def test_an_encoding_that_changes_mid_recording_fails_that_frame_only(tmp_path, scene):
    rec = _rec(scene, 3, color_encodings=["rgb8", "bayer_rggb8", "rgb8"])
    src = open_source(bw.write(tmp_path / "rec", rec, "mcap"))
    items = list(src)
    assert items[0].load().shape == (120, 160)
    with pytest.raises(FileFormatError, match="colour image: unsupported encoding 'bayer_rggb8'"):
        items[1].load()
    assert items[2].load().shape == (120, 160)


def test_a_huge_declared_image_is_refused_before_decoding(scene):
    from types import SimpleNamespace

    from pickpoint.rgbd.sources.rosbag import decode_color, decode_depth

    msg = SimpleNamespace(height=100_000, width=100_000, step=300_000, encoding="rgb8",
                          is_bigendian=0, data=np.zeros(10, np.uint8))  # fmt: skip
    with pytest.raises(FileFormatError, match="more than the limit"):
        decode_color(msg)
    short = SimpleNamespace(height=4, width=4, step=12, encoding="rgb8", is_bigendian=0,
                            data=np.zeros(40, np.uint8))  # fmt: skip
    with pytest.raises(FileFormatError, match="40 bytes of pixel data, expected .* = 48"):
        decode_color(short)
    narrow = SimpleNamespace(height=4, width=4, step=6, encoding="16UC1", is_bigendian=0,
                             data=np.zeros(40, np.uint8))  # fmt: skip
    with pytest.raises(FileFormatError, match="step 6 is less than"):
        decode_depth(narrow)
    rvl = SimpleNamespace(format="16UC1; compressedDepth rvl", data=np.zeros(40, np.uint8))
    with pytest.raises(FileFormatError, match="not rvl"):
        decode_depth(rvl, "sensor_msgs/msg/CompressedImage")


# ---- damaged recordings -----------------------------------------------------------------------
@pytest.mark.parametrize(
    "kind, compression",
    [("ros1", ""), ("ros1", "lz4"), ("ros1", "bz2"), ("sqlite3", ""), ("mcap", ""),
     ("mcap", "zstd"), ("mcapfile", "")],
)  # fmt: skip
def test_truncated_recording_gives_the_frames_before_the_damage_then_a_clear_error(
    tmp_path, scene, kind, compression
):
    intr, colors, depths = scene
    n = 30 if compression == "zstd" else 10  # rosbags' mcap chunks hold 1 MiB
    rec = _rec(scene, 4)
    rec.colors = [colors[i % 4] for i in range(n)]
    rec.depths = [depths[i % 4] for i in range(n)]
    rec.color_stamps = [T0 + i * DT for i in range(n)]
    rec.depth_stamps = [s + 2_000_000 for s in rec.color_stamps]
    writer_kind = kind.replace("file", "")
    path = bw.write(_path(tmp_path, writer_kind), rec, writer_kind, compression)
    if kind == "mcapfile":
        single = tmp_path / "cut.mcap"
        shutil.copy(bw.storage_file(path), single)
        path = single
    target = path if path.is_file() else bw.storage_file(path)
    bw.truncate(target, 0.6)
    src = open_source(path)
    assert src.stats["damaged"] == 1 and 1 <= len(src) < n
    assert any("read by scanning its records" in note for note in src.notes)
    got = []
    with pytest.raises(BagDamagedError) as info:
        for item in src:
            got.append(item.load())
    assert len(got) == len(src)
    for i, f in enumerate(got):  # the frames before the damage are the right ones
        np.testing.assert_array_equal(f.color, colors[i % 4])
        np.testing.assert_array_equal(f.depth, depths[i % 4])
    msg = str(info.value)
    assert msg.startswith(f"{path}: the ") and "cannot be read on" in msg
    assert "messages before the damage were used" in msg
    assert isinstance(info.value, FileFormatError)


def test_garbage_is_not_a_recording(tmp_path):
    for name in ("junk.bag", "junk.mcap", "junk.db3"):
        (tmp_path / name).write_bytes(b"not a recording at all" * 10)
        with pytest.raises(FileFormatError, match=f"{name}: not a readable"):
            open_source(tmp_path / name)
    with pytest.raises(FileFormatError, match="recording not found|source not found"):
        open_source(tmp_path / "missing.mcap")


def test_a_reader_error_in_the_middle_stops_there(tmp_path, scene, monkeypatch):
    # damage that the index does not show (a chunk that fails to decompress, say): rosbags
    # raises mid-stream; simulated here after 9 messages
    from rosbags.highlevel import AnyReader

    _, colors, _ = scene
    rec = _rec(scene, 4)
    rec.colors = [colors[i % 4] for i in range(8)]
    rec.depths = [scene[2][i % 4] for i in range(8)]
    rec.color_stamps = [T0 + i * DT for i in range(8)]
    rec.depth_stamps = [s + 1 for s in rec.color_stamps]
    path = bw.write(tmp_path / "rec", rec, "mcap")
    real = AnyReader.messages

    def failing(self, *args, **kwargs):
        for k, msg in enumerate(real(self, *args, **kwargs)):
            if k == 9:
                raise ValueError("Chunk checksum mismatch.")
            yield msg

    monkeypatch.setattr(AnyReader, "messages", failing)
    src = open_source(path)
    assert src.stats["damaged"] == 1 and 1 <= len(src) < 8
    got = []
    with pytest.raises(BagDamagedError, match="Chunk checksum mismatch") as info:
        for item in src:
            got.append(item.load())
    assert len(got) == len(src)
    assert "cannot be read on after 9 message(s)" in str(info.value)


# ---- topic discovery --------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_bag_info_lists_topics_types_counts_rates_and_encodings(tmp_path, scene, kind):
    rec = _rec(scene, 4, color_encoding="jpeg", depth_encoding="cd16",
               tfs=[bw.Tf("base_link", bw.COLOR_FRAME, np.eye(4))])  # fmt: skip
    path = bw.write(_path(tmp_path, kind), rec, kind)
    rows = {r["topic"]: r for r in bag_info(path)}
    c = rows[bw.COLOR_TOPIC]
    assert c["msgtype"] == "sensor_msgs/msg/CompressedImage" and c["count"] == 4
    assert c["role"] == "color" and c["encoding"] == "rgb8; jpeg compressed bgr8"
    assert c["rate_hz"] == pytest.approx(30.0, rel=1e-3)
    d = rows[bw.DEPTH_TOPIC]
    assert d["role"] == "depth" and d["encoding"] == "16UC1; compressedDepth png"
    assert rows[bw.INFO_TOPIC]["role"] is None and rows["/tf_static"]["count"] == 1
    assert rows["/tf_static"]["rate_hz"] is None
    text = format_bag_info(path)
    assert "colour topics: /camera/color/image_raw" in text
    assert f"--color-topic {bw.COLOR_TOPIC} --depth-topic {bw.DEPTH_TOPIC}" in text


# ---- fuzz: damaged bytes give frames or a PickpointError, never another exception ------------
@pytest.fixture(scope="module")
def small_bags(tmp_path_factory, scene):
    d = tmp_path_factory.mktemp("fuzzbags")
    intr, colors, depths = scene
    small = [c[:24, :32].copy() for c in colors[:3]]
    sdep = [x[:24, :32].copy() for x in depths[:3]]
    st_ = [T0 + i * DT for i in range(3)]
    rec = bw.Recording(small, st_, sdep, st_, info=Intrinsics(40.0, 40.0, 15.5, 11.5, 32, 24),
                       tfs=[bw.Tf("base_link", bw.COLOR_FRAME, np.eye(4))])  # fmt: skip
    return {
        ".bag": bw.write(d / "a.bag", rec, "ros1").read_bytes(),
        ".mcap": bw.storage_file(bw.write(d / "m", rec, "mcap")).read_bytes(),
        ".db3": bw.storage_file(bw.write(d / "s", rec, "sqlite3")).read_bytes(),
    }


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_damaged_bytes_never_raise_anything_but_pickpoint_errors(tmp_path, small_bags):
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    @settings(max_examples=80, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip
    @given(
        suffix=st.sampled_from(sorted(small_bags)),
        cut=st.floats(0.0, 1.0),
        flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)), max_size=6),
    )
    def check(suffix, cut, flips):
        data = bytearray(small_bags[suffix])
        for where, value in flips:
            data[int(where * (len(data) - 1))] = value
        data = data[: max(1, int(len(data) * cut))] if cut < 0.999 else data
        path = tmp_path / f"x{suffix}"
        path.write_bytes(bytes(data))
        try:
            src = open_source(path, base_frame="base_link")
            for what in ("rig", "T_base_camera"):
                try:
                    getattr(src, what)
                except PickpointError:
                    pass
            for item in src:
                try:
                    item.load()
                except PickpointError:
                    pass
        except PickpointError:
            pass

    check()
