"""The RGB-D PNG marker: written by write_rgbd_png, required (or warned about) on reading."""

import json
import struct
import warnings
import zlib

import cv2
import numpy as np
import pytest
import yaml

import pickpoint.rgbd.encode as encode
from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.rgbd import (
    FAR_MM,
    NEAR_MM,
    UnmarkedRGBDWarning,
    fuse_rgbd,
    is_rgbd_png,
    read_rgbd_png,
    rgbd_png_marker,
    to_network_order,
    write_rgbd_png,
)


def chunks(path):
    data = path.read_bytes()
    pos, out = 8, []
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind, body = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length : pos + 12 + length])
        assert crc == zlib.crc32(kind + body), kind
        out.append((kind, body))
        pos += 12 + length
    return out


@pytest.fixture
def fused(small_frame):
    return fuse_rgbd(small_frame)


def test_marker_is_a_text_chunk_right_after_ihdr(tmp_path, fused):
    path = write_rgbd_png(tmp_path / "x.png", fused)
    kinds = [k for k, _ in chunks(path)]
    assert kinds[:2] == [b"IHDR", b"tEXt"] and kinds[-1] == b"IEND"
    keyword, _, text = chunks(path)[1][1].partition(b"\0")
    assert keyword == b"pickpoint"
    assert (
        json.loads(text)
        == rgbd_png_marker(path)
        == {
            "rgbd": 1,
            "channels": "R,G,B,D",
            "depth_code": "linear 1..255, 0 = none",
            "near_mm": NEAR_MM,
            "far_mm": FAR_MM,
            "encoding": "bgrd",  # pickpoint.rgbd.encodings
        }
    )
    assert is_rgbd_png(path)


def test_marker_records_the_depth_range(tmp_path, fused):
    path = write_rgbd_png(tmp_path / "x.png", fused, near_mm=200, far_mm=1500)
    assert (rgbd_png_marker(path)["near_mm"], rgbd_png_marker(path)["far_mm"]) == (200.0, 1500.0)
    with pytest.raises(ConfigError, match="near < far"):
        write_rgbd_png(tmp_path / "y.png", fused, near_mm=900, far_mm=300)


def test_marked_png_decodes_to_the_same_pixels(tmp_path, fused):
    """The marker changes no pixel: OpenCV and Ultralytics' reader see exactly the same array."""
    from ultralytics.utils.patches import imread

    marked = write_rgbd_png(tmp_path / "marked.png", fused)
    plain = tmp_path / "plain.png"
    cv2.imwrite(str(plain), to_network_order(fused))
    a = cv2.imread(str(marked), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(a, cv2.imread(str(plain), cv2.IMREAD_UNCHANGED))
    np.testing.assert_array_equal(a, to_network_order(fused))
    np.testing.assert_array_equal(imread(str(marked), cv2.IMREAD_UNCHANGED), a)
    np.testing.assert_array_equal(read_rgbd_png(marked), fused)
    assert marked.read_bytes().replace(chunk_of(marked), b"") == plain.read_bytes()


def chunk_of(path):
    (kind, body) = chunks(path)[1]
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def test_training_tensor_is_unchanged_by_the_marker(tmp_path, fused):
    from ultralytics.cfg import get_cfg
    from ultralytics.data import build_yolo_dataset
    from ultralytics.data.utils import check_image

    tensors = []
    for name, write in [
        ("marked", lambda p: write_rgbd_png(p, fused)),
        ("plain", lambda p: cv2.imwrite(str(p), to_network_order(fused))),
    ]:
        root = tmp_path / name
        (root / "images").mkdir(parents=True)
        (root / "labels").mkdir()
        write(root / "images" / "f.png")
        assert check_image(str(root / "images" / "f.png"))[1] == fused.shape[:2]
        (root / "labels" / "f.txt").write_text("0 0.5 0.5 0.2 0.2 0.5 0.45 2\n")
        data = {"path": str(root), "train": "images", "val": "images", "channels": 4,
                "kpt_shape": [1, 3], "flip_idx": [0], "names": {0: "a"}, "nc": 1}  # fmt: skip
        (root / "data.yaml").write_text(yaml.safe_dump(data))
        cfg = get_cfg(overrides={"imgsz": 64, "task": "pose", "cache": False})
        ds = build_yolo_dataset(cfg, str(root / "images"), 1, data, mode="val", rect=True)
        tensors.append(ds[0]["img"])
    assert tensors[0].shape[0] == 4
    assert np.array_equal(tensors[0].numpy(), tensors[1].numpy())


@pytest.mark.parametrize("alpha", [255, 0])
def test_plain_rgba_with_constant_alpha_is_refused(tmp_path, fused, alpha):
    bgra = to_network_order(fused)
    bgra[..., 3] = alpha
    path = tmp_path / "rgba.png"
    cv2.imwrite(str(path), bgra)
    assert not is_rgbd_png(path)
    with pytest.raises(FileFormatError) as info:
        read_rgbd_png(path)
    assert str(info.value).startswith(
        f"{path}: 4-channel PNG without pickpoint's RGB-D marker whose 4th channel is constant "
        f"({alpha}): an ordinary RGBA alpha, not a depth code"
    )


def test_marked_png_with_constant_depth_is_read(tmp_path, fused):
    fused[..., 3] = 0  # e.g. a scene beyond the working range: no depth code anywhere
    path = write_rgbd_png(tmp_path / "x.png", fused)
    assert not read_rgbd_png(path)[..., 3].any()


def test_unmarked_varying_fourth_channel_warns_once(tmp_path, fused, monkeypatch):
    monkeypatch.setattr(encode, "_warned_unmarked", False)
    paths = []
    for i in range(2):
        paths.append(tmp_path / f"old{i}.png")
        cv2.imwrite(str(paths[-1]), to_network_order(fused))
    with pytest.warns(UnmarkedRGBDWarning, match=r"old0.png: 4-channel PNG not marked as pickp"):
        np.testing.assert_array_equal(read_rgbd_png(paths[0]), fused)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(read_rgbd_png(paths[1]), fused)


def test_is_rgbd_png_on_other_files(tmp_path, fused):
    cv2.imwrite(str(tmp_path / "c.jpg"), fused[..., :3])
    cv2.imwrite(str(tmp_path / "rgb.png"), fused[..., :3])
    assert not is_rgbd_png(tmp_path / "c.jpg")
    assert not is_rgbd_png(tmp_path / "rgb.png")
    assert not is_rgbd_png(tmp_path / "missing.png")
    with pytest.raises(FileFormatError, match=r"c.jpg: not a PNG"):
        read_rgbd_png(tmp_path / "c.jpg")


def test_write_into_a_missing_folder_names_the_file(tmp_path, fused):
    with pytest.raises(FileFormatError, match=r"nope/x.png: cannot write"):
        write_rgbd_png(tmp_path / "nope" / "x.png", fused)
