"""The frame-source interface: ``open_source`` dispatch, the folder source (today's file rules,
unchanged) and the RealSense source (optional ``pyrealsense2``: missing, no device, and a fake
device that stands in for one)."""

import sys
import types

import numpy as np
import pytest

from pickpoint.errors import ConfigError, FileFormatError, PickpointError
from pickpoint.rgbd import CameraRig, Intrinsics, RGBDFrame, fuse_rgbd, write_rgbd_png
from pickpoint.rgbd.sources import (
    FolderSource,
    FrameSource,
    RosbagSource,
    SourceItem,
    discover,
    open_source,
)
from tests.rgbd import bagwriter as bw


@pytest.fixture
def folder(tmp_path, small_frame):
    d = tmp_path / "frames"
    d.mkdir()
    for stem in ("b", "a"):
        small_frame.save(d / f"{stem}_color.png", d / f"{stem}_depth.png")
    small_frame.save(d / "c_color.png", d / "unused.png")  # colour without its depth
    small_frame.rig.save(d / "rig.yaml")
    return d


def test_folder_source_follows_discover_and_loads_lazily(folder, small_frame):
    src = open_source(folder)
    assert isinstance(src, FolderSource) and isinstance(src, FrameSource)
    specs, rig_path = discover(folder)
    items = list(src)
    assert [i.frame_id for i in items] == [s.frame_id for s in specs] == ["a", "b", "c"]
    assert [i.origin for i in items] == [str(s.color) for s in specs]
    assert len(src) == 3 and src.stats == {"frames": 3, "without_depth": 1}
    assert src.rig == small_frame.rig and src.rig_path == rig_path
    assert src.T_base_camera is None and all(i.stamp_ns is None for i in items)
    frame = items[0].load()
    np.testing.assert_array_equal(frame.color, small_frame.color)
    np.testing.assert_array_equal(frame.depth, small_frame.depth)
    assert items[2].no_depth_hint == "no depth file for this frame"
    assert items[2].load().shape == (48, 64, 3)  # colour only


def test_a_rig_given_replaces_rig_yaml_and_a_broken_one_is_not_read(folder, small_frame):
    (folder / "rig.yaml").write_text("not: [a, rig")
    rig = CameraRig.from_intrinsics(Intrinsics(61.0, 61.0, 31.5, 23.5, 64, 48))
    src = open_source(folder, rig=rig)
    assert src.rig is rig and list(src)[0].load().rig is rig
    with pytest.raises(FileFormatError, match="rig.yaml"):
        _ = open_source(folder).rig


def test_single_files_and_rgbd_pngs(tmp_path, small_frame):
    small_frame.save(tmp_path / "x.png", tmp_path / "x_d.png")
    src = open_source(tmp_path / "x.png", tmp_path / "x_d.png")
    assert [i.frame_id for i in src] == ["x"]
    png = write_rgbd_png(tmp_path / "y.png", fuse_rgbd(RGBDFrame(small_frame.color,
                                                                 small_frame.depth)))  # fmt: skip
    assert open_source(png).__iter__().__next__().load().shape == (48, 64, 4)


def test_source_errors_are_clear(tmp_path, folder):
    with pytest.raises(FileFormatError, match="source not found"):
        open_source(tmp_path / "missing")
    with pytest.raises(FileFormatError, match="--color-topic, --base-frame are for ROS rec"):
        open_source(folder, color_topic="/c", base_frame="base")
    for bad in (-1, float("nan"), "x"):
        with pytest.raises(ConfigError, match="tolerance_ms"):
            open_source(folder, tolerance_ms=bad)


def test_recordings_dispatch_to_the_rosbag_source(tmp_path, small_frame):
    rec = bw.Recording([small_frame.color] * 2, [10, 20], [small_frame.depth] * 2, [10, 20],
                       info=small_frame.rig.color)  # fmt: skip
    bag1 = bw.write(tmp_path / "a.bag", rec, "ros1")
    bag2 = bw.write(tmp_path / "b", rec, "sqlite3")
    for path in (bag1, bag2, bw.storage_file(bag2)):
        src = open_source(path)
        assert isinstance(src, RosbagSource) and isinstance(src, FrameSource)
        assert len(src) == 2 and src.rig == small_frame.rig
    with pytest.raises(FileFormatError, match="--depth goes with a single colour image"):
        open_source(bag1, depth=tmp_path / "d.png")


def test_source_item_is_a_frozen_value_with_a_lazy_loader():
    calls = []
    item = SourceItem("f", "o", 5, lambda: calls.append(1) or "frame")
    assert calls == [] and item.load() == "frame" and calls == [1]
    assert item == SourceItem("f", "o", 5, lambda: None)  # the loader is not compared
    with pytest.raises(AttributeError):
        item.frame_id = "g"  # type: ignore[misc]
    with pytest.raises(PickpointError, match="no loader"):
        SourceItem("f", "o").load()


# ---- RealSense ----------------------------------------------------------------------------
def test_realsense_without_pyrealsense2_says_how_to_get_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)  # import fails
    with pytest.raises(PickpointError, match="pip install pyrealsense2"):
        open_source("realsense")
    with pytest.raises(FileFormatError, match="--color-topic is not for a RealSense camera"):
        open_source("realsense:123", color_topic="/x")


def _fake_rs(serials, depth_scale=0.001, n_frames=3):
    """A stand-in for pyrealsense2 with just what RealSenseSource calls."""
    rs = types.ModuleType("pyrealsense2")
    rs.camera_info = types.SimpleNamespace(serial_number="serial")
    rs.stream = types.SimpleNamespace(color="color", depth="depth")
    rs.format = types.SimpleNamespace(z16="z16", rgb8="rgb8")
    h, w = 48, 64
    rng = np.random.default_rng(1)
    color = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    raw = rng.integers(400, 4000, (h, w)).astype(np.uint16)

    class Device:
        def __init__(self, s):
            self.s = s

        def get_info(self, what):
            return self.s

        def first_depth_sensor(self):
            return types.SimpleNamespace(get_depth_scale=lambda: depth_scale)

    class Frames:
        def __init__(self, i):
            self.i = i

        def get_color_frame(self):
            return types.SimpleNamespace(get_data=lambda: color)

        def get_depth_frame(self):
            return types.SimpleNamespace(get_data=lambda: raw)

        def get_timestamp(self):
            return 1000.0 + 33.3 * self.i  # ms

    class Pipeline:
        def __init__(self):
            self.i, self.stopped = 0, False

        def start(self, config):
            intr = types.SimpleNamespace(fx=60.0, fy=61.0, ppx=31.5, ppy=23.5, width=w,
                                         height=h, coeffs=[0.0] * 5)  # fmt: skip
            vsp = types.SimpleNamespace(get_intrinsics=lambda: intr)
            stream = types.SimpleNamespace(as_video_stream_profile=lambda: vsp)
            return types.SimpleNamespace(get_stream=lambda s: stream,
                                         get_device=lambda: Device("x"))  # fmt: skip

        def wait_for_frames(self, timeout):
            if self.i >= n_frames:
                raise RuntimeError("Frame didn't arrive within 5000")
            self.i += 1
            return Frames(self.i - 1)

        def stop(self):
            self.stopped = True

    class Config:
        def enable_device(self, s):
            self.serial = s

        def enable_stream(self, *a):
            pass

    rs.context = lambda: types.SimpleNamespace(query_devices=lambda: [Device(s) for s in serials])
    rs.pipeline = Pipeline
    rs.config = Config
    rs.align = lambda to: types.SimpleNamespace(process=lambda f: f)
    return rs, color, raw


def test_realsense_no_device_wrong_serial_and_several_cameras(monkeypatch):
    for serials, text, match in (
        ([], "realsense", "no RealSense device attached"),
        (["111"], "realsense:222", "no RealSense camera with serial 222; attached: 111"),
        (["111", "333"], "realsense", "several RealSense cameras attached .111, 333."),
    ):
        monkeypatch.setitem(sys.modules, "pyrealsense2", _fake_rs(serials)[0])
        with pytest.raises(PickpointError, match=match):
            open_source(text)


def test_realsense_frames_are_aligned_scaled_and_carry_the_device_rig(monkeypatch):
    rs, color, raw = _fake_rs(["111"], depth_scale=0.00025)
    monkeypatch.setitem(sys.modules, "pyrealsense2", rs)
    src = open_source("realsense:111")
    with pytest.raises(TypeError, match="no length"):
        len(src)
    assert src.rig.color == Intrinsics(60.0, 61.0, 31.5, 23.5, 64, 48, (0.0,) * 5)
    assert src.rig.depth_scale == 0.00025 and src.rig.is_registered
    with pytest.raises(PickpointError, match="no frame within 5000 ms"):
        items = []
        for item in src:
            items.append((item, item.load()))
    assert len(items) == 3 and src.stats["frames"] == 3
    item, frame = items[1]
    assert item.stamp_ns == 1_033_300_000 and item.frame_id == "f000001_1033300000"
    assert item.origin == "realsense:111@1033300000"
    np.testing.assert_array_equal(frame.color, color)
    np.testing.assert_array_equal(frame.depth, np.rint(raw * 0.25).astype(np.uint16))
    assert frame.rig is src.rig
