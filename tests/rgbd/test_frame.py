import numpy as np
import pytest

from pickpoint.errors import CalibrationError, DepthError, DTypeError, FileFormatError, ShapeError
from pickpoint.rgbd import CameraRig, Intrinsics, RGBDFrame, read_depth, write_depth


def test_float_metres_convert_to_millimetres():
    depth = np.array([[0.5, np.nan], [1.2345, 0.0]], dtype=np.float32)
    f = RGBDFrame(np.zeros((2, 2, 3), np.uint8), depth)
    assert f.depth.dtype == np.uint16
    assert f.depth.tolist() == [[500, 0], [1234, 0]] or f.depth.tolist() == [[500, 0], [1235, 0]]
    assert np.isnan(f.depth_m[0, 1]) and f.depth_m[0, 0] == pytest.approx(0.5)


@pytest.mark.parametrize("suffix", [".png", ".tiff", ".npy"])
def test_save_load_is_lossless(tmp_path, small_frame, suffix):
    small_frame.save(tmp_path / "c.png", tmp_path / f"d{suffix}")
    back = RGBDFrame.load(tmp_path / "c.png", tmp_path / f"d{suffix}", small_frame.rig)
    np.testing.assert_array_equal(back.color, small_frame.color)
    np.testing.assert_array_equal(back.depth, small_frame.depth)
    assert back.frame_id == "c"


def test_raw_depth_units_scaled_by_rig(tmp_path, small_frame):
    raw = (small_frame.depth.astype(np.uint32) * 4).clip(0, 65535).astype(np.uint16)
    write_depth(tmp_path / "raw.png", raw)
    got = read_depth(tmp_path / "raw.png", depth_scale=0.00025)
    np.testing.assert_array_equal(got, np.rint(raw * 0.25).astype(np.uint16))


def test_shape_and_dtype_errors():
    with pytest.raises(ShapeError, match=r"\(H, W, 3\)"):
        RGBDFrame(np.zeros((4, 4), np.uint8), np.ones((4, 4), np.uint16))
    with pytest.raises(DTypeError, match="uint8"):
        RGBDFrame(np.zeros((4, 4, 3), np.float32), np.ones((4, 4), np.uint16))
    with pytest.raises(DTypeError, match="int32"):
        RGBDFrame(np.zeros((4, 4, 3), np.uint8), np.ones((4, 4), np.int32))
    with pytest.raises(ShapeError, match="6x4 but color is 4x4"):
        RGBDFrame(np.zeros((4, 4, 3), np.uint8), np.ones((4, 6), np.uint16))


def test_empty_or_nan_depth_is_rejected():
    color = np.zeros((4, 4, 3), np.uint8)
    with pytest.raises(DepthError, match="all zero"):
        RGBDFrame(color, np.zeros((4, 4), np.uint16))
    with pytest.raises(DepthError, match="NaN"):
        RGBDFrame(color, np.full((4, 4), np.nan, np.float32))
    with pytest.raises(DepthError, match="negative"):
        RGBDFrame(color, np.full((4, 4), -1.0, np.float32))
    with pytest.raises(DepthError, match="65.535"):
        RGBDFrame(color, np.full((4, 4), 70.0, np.float32))


def test_intrinsics_must_match_image_size():
    rig = CameraRig.from_intrinsics(Intrinsics(60, 60, 31.5, 23.5, 64, 48))
    with pytest.raises(CalibrationError, match="32x24.*64x48"):
        RGBDFrame(np.zeros((24, 32, 3), np.uint8), np.ones((24, 32), np.uint16), rig)


def test_file_errors_name_the_file(tmp_path, small_frame):
    with pytest.raises(FileFormatError, match="nope.png"):
        RGBDFrame.load(tmp_path / "nope.png", tmp_path / "d.png")
    small_frame.save(tmp_path / "c.png", tmp_path / "d.png")
    (tmp_path / "junk.png").write_bytes(b"not an image")
    with pytest.raises(FileFormatError, match="junk.png"):
        RGBDFrame.load(tmp_path / "junk.png", tmp_path / "d.png")
    with pytest.raises(FileFormatError, match="junk.png"):
        read_depth(tmp_path / "junk.png")
    with pytest.raises(DTypeError, match="16-bit"):
        read_depth(tmp_path / "c.png")  # an 8-bit colour PNG is not depth
    (tmp_path / "bad.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(FileFormatError, match="bad.npy"):
        read_depth(tmp_path / "bad.npy")
    with pytest.raises(FileFormatError, match=".jpg"):
        write_depth(tmp_path / "d.jpg", small_frame.depth)
