import cv2
import numpy as np
import pytest

from pickpoint.errors import ConfigError, DTypeError, FileFormatError, ShapeError
from pickpoint.rgbd import (
    decode_depth,
    encode_depth,
    fuse_rgbd,
    read_rgbd_png,
    to_network_order,
    write_rgbd_png,
)


def test_encode_depth_linear_map_and_invalid_codes():
    d = np.array([[0, 299, 300, 650, 1000, 1001, 65535]], np.uint16)
    assert encode_depth(d).tolist() == [[0, 0, 1, 128, 255, 0, 0]]
    custom = encode_depth(np.array([[500, 600, 700]], np.uint16), near_mm=500, far_mm=754)
    assert custom.tolist() == [[1, 101, 201]]  # 1 mm per level


def test_decode_inverts_encode_within_half_a_level():
    d = np.arange(300, 1001, dtype=np.uint16)[None]
    back = decode_depth(encode_depth(d))
    assert np.abs(back - d).max() <= 0.5 * 700 / 254 + 1e-3
    assert np.isnan(decode_depth(np.zeros((1, 1), np.uint8))).all()


def test_encode_errors():
    with pytest.raises(DTypeError, match="uint16"):
        encode_depth(np.ones((2, 2), np.float32))
    with pytest.raises(ShapeError):
        encode_depth(np.ones((2, 2, 1), np.uint16))
    with pytest.raises(ConfigError, match="near < far"):
        encode_depth(np.ones((2, 2), np.uint16), near_mm=900, far_mm=300)


def test_fused_channels_hold_documented_data(small_frame):
    fused = fuse_rgbd(small_frame)
    assert fused.shape == (48, 64, 4) and fused.dtype == np.uint8
    np.testing.assert_array_equal(fused[..., :3], small_frame.color)  # R, G, B
    np.testing.assert_array_equal(fused[..., 3], encode_depth(small_frame.depth))  # D


def test_png_is_standard_rgba_and_round_trips(tmp_path, small_frame):
    fused = fuse_rgbd(small_frame)
    path = write_rgbd_png(tmp_path / "x.png", fused)
    np.testing.assert_array_equal(read_rgbd_png(path), fused)
    bgra = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    # A viewer sees R in the red channel: cv2 hands back B, G, R, A.
    np.testing.assert_array_equal(bgra[..., 2], small_frame.color[..., 0])
    np.testing.assert_array_equal(bgra[..., 3], fused[..., 3])


def test_ultralytics_loader_sees_network_order(tmp_path, small_frame):
    """Ultralytics reads >3-channel images unchanged (IMREAD_UNCHANGED) and does not flip them."""
    from ultralytics.data.base import BaseDataset
    from ultralytics.utils.patches import imread

    fused = fuse_rgbd(small_frame)
    path = write_rgbd_png(tmp_path / "x.png", fused)
    flag = {1: cv2.IMREAD_GRAYSCALE, 3: cv2.IMREAD_COLOR}.get(4, cv2.IMREAD_UNCHANGED)
    assert "IMREAD_UNCHANGED" in open(BaseDataset.__init__.__code__.co_filename).read()
    np.testing.assert_array_equal(imread(str(path), flags=flag), to_network_order(fused))
    assert to_network_order(fused)[..., 0].tolist() == small_frame.color[..., 2].tolist()


def test_png_errors(tmp_path, small_frame):
    fused = fuse_rgbd(small_frame)
    with pytest.raises(FileFormatError, match="lossless"):
        write_rgbd_png(tmp_path / "x.jpg", fused)
    with pytest.raises(ShapeError, match=r"\(H, W, 4\)"):
        write_rgbd_png(tmp_path / "x.png", fused[..., :3])
    cv2.imwrite(str(tmp_path / "rgb.png"), fused[..., :3])
    with pytest.raises(ShapeError, match="rgb.png"):
        read_rgbd_png(tmp_path / "rgb.png")
    with pytest.raises(FileFormatError, match="missing.png"):
        read_rgbd_png(tmp_path / "missing.png")
