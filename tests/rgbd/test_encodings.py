"""The input-encoding registry: values, purity, files, and what models and checkpoints declare."""

from __future__ import annotations

import json
import struct
import zlib

import cv2
import numpy as np
import pytest

from pickpoint.errors import CalibrationError, ConfigError, FileFormatError, ShapeError
from pickpoint.rgbd import (
    FAR_MM,
    NEAR_MM,
    CameraRig,
    RGBDFrame,
    ctd_input,
    encode_depth,
    fuse_rgbd,
    read_rgbd_png,
    rgbd_png_marker,
    to_network_order,
    write_rgbd_png,
)
from pickpoint.rgbd.encodings import (
    Encoding,
    encoding_names,
    encoding_of_cfg,
    encoding_of_model,
    get_encoding,
    image_encoding,
    read_encoded_image,
    register_encoding,
    write_encoded_image,
)
from pickpoint.rgbd.toyscene import ToyScene, render_toy_scene


@pytest.fixture
def toy(intr) -> RGBDFrame:
    color, depth, _ = render_toy_scene(ToyScene(), intr)
    return RGBDFrame(color, depth, CameraRig.from_intrinsics(intr), "toy")


# ---- registry ---------------------------------------------------------------------------------


def test_registry_holds_the_three_seed_encodings_with_their_orders():
    assert encoding_names()[:3] == ["rgb", "bgrd", "ctd"]
    table = {
        n: (get_encoding(n).channels, get_encoding(n).order_text) for n in ("rgb", "bgrd", "ctd")
    }
    assert table == {"rgb": (3, "B,G,R"), "bgrd": (4, "B,G,R,D"), "ctd": (4, "L,a,b,N")}
    assert [get_encoding(n).needs_intrinsics for n in ("rgb", "bgrd", "ctd")] == [
        False,
        False,
        True,
    ]
    assert get_encoding(" BGRD ") is get_encoding("bgrd")
    assert get_encoding(get_encoding("ctd")) is get_encoding("ctd")
    assert get_encoding("bgrd").file_channels == "R,G,B,D"
    assert get_encoding("ctd").file_channels == "b,a,L,N"
    assert get_encoding("ctd").input_order == "LabN"


def test_unknown_encoding_lists_the_known_names():
    with pytest.raises(
        ConfigError, match=r"unknown input encoding 'rgbd'; known encodings: rgb, bgrd, ctd"
    ):
        get_encoding("rgbd")


def test_register_encoding_refuses_a_taken_name_and_bad_fields():
    def enc(frame, near_mm, far_mm):
        return np.ascontiguousarray(frame.color[..., ::-1])

    with pytest.raises(ConfigError, match="already registered"):
        register_encoding(Encoding("bgrd", 3, ("B", "G", "R"), "x", enc))
    with pytest.raises(ConfigError, match="channels must be 3 or 4"):
        Encoding("five", 5, ("a", "b", "c", "d", "e"), "x", enc)
    with pytest.raises(ConfigError, match="order must name its 3 channels"):
        Encoding("short", 3, ("B", "G"), "x", enc)
    with pytest.raises(ConfigError, match="lower-case"):
        Encoding("Bad Name", 3, ("B", "G", "R"), "x", enc)


def test_an_encoding_registered_from_outside_works_end_to_end(tmp_path, toy, monkeypatch):
    """A 4-channel encoding defined in a test module: registry, config, file round trip."""
    import pickpoint.rgbd.encodings as encodings

    monkeypatch.setattr(encodings, "_REGISTRY", dict(encodings._REGISTRY))

    def encode_bgrm(frame, near_mm, far_mm):  # colour + "has depth" mask
        x = cv2.cvtColor(frame.color, cv2.COLOR_RGB2BGRA)
        x[..., 3] = np.where(encode_depth(frame.registered().depth, near_mm, far_mm) > 0, 255, 0)
        return x

    enc = register_encoding(Encoding("bgrm", 4, ("B", "G", "R", "M"), "mask", encode_bgrm))
    assert register_encoding(enc) is enc  # the same object again: a no-op
    assert "bgrm" in encoding_names() and get_encoding("bgrm") is enc
    assert encoding_of_cfg({"input_encoding": "bgrm"}) is enc
    assert encoding_of_cfg({"input_order": "BGRM"}) is enc
    x = enc.encode(toy, NEAR_MM, FAR_MM)
    path = write_encoded_image(tmp_path / "m.png", x, "bgrm")
    assert rgbd_png_marker(path)["channels"] == "R,G,B,M"
    np.testing.assert_array_equal(read_encoded_image(path, enc), x)
    with pytest.raises(FileFormatError, match="marked as encoding 'bgrm' but 'bgrd'"):
        read_encoded_image(path, "bgrd")


# ---- values -----------------------------------------------------------------------------------


def test_rgb_is_bgr(toy):
    x = get_encoding("rgb").encode(toy, NEAR_MM, FAR_MM)
    assert x.shape == (480, 640, 3) and x.dtype == np.uint8
    np.testing.assert_array_equal(x, toy.color[..., ::-1])


def test_bgrd_channel_0_is_blue_and_channel_3_the_depth_code(toy):
    x = get_encoding("bgrd").encode(toy, 250.0, 1200.0)
    assert x.shape == (480, 640, 4) and x.dtype == np.uint8
    np.testing.assert_array_equal(x[..., 0], toy.color[..., 2])
    np.testing.assert_array_equal(x[..., 2], toy.color[..., 0])
    np.testing.assert_array_equal(x[..., 3], encode_depth(toy.depth, 250.0, 1200.0))
    # byte-identical to seed 000's fusion and to what the pipeline built before the registry
    np.testing.assert_array_equal(x, to_network_order(fuse_rgbd(toy, 250.0, 1200.0)))
    old = cv2.cvtColor(toy.color, cv2.COLOR_RGB2BGRA)
    old[..., 3] = encode_depth(toy.depth, 250.0, 1200.0)
    assert x.tobytes() == old.tobytes()


def test_ctd_channel_0_is_L_and_near_far_reach_the_roi(toy):
    enc = get_encoding("ctd")
    x = enc.encode(toy, NEAR_MM, FAR_MM)
    assert x.shape == (480, 640, 4) and x.dtype == np.uint8
    lab = cv2.cvtColor(toy.color, cv2.COLOR_RGB2Lab)
    np.testing.assert_array_equal(x[..., 0], lab[..., 0])
    np.testing.assert_array_equal(x[..., :3], lab)
    np.testing.assert_array_equal(x, ctd_input(toy))
    assert x[..., 3].any()  # the spheres are inside the ROI and have normals
    narrow = enc.encode(toy, 300.0, 400.0)  # a depth window in front of the toy scene
    np.testing.assert_array_equal(narrow, ctd_input(toy, near_mm=300.0, far_mm=400.0))
    assert not narrow[..., 3].any() and np.array_equal(narrow[..., :3], lab)


def test_ctd_without_intrinsics_is_a_calibration_error(toy):
    bare = RGBDFrame(toy.color, toy.depth, frame_id="bare")
    with pytest.raises(CalibrationError, match=r"encoding 'ctd'.*frame bare has no CameraRig"):
        get_encoding("ctd").encode(bare, NEAR_MM, FAR_MM)
    # the others do not need a rig
    get_encoding("bgrd").encode(bare, NEAR_MM, FAR_MM)
    get_encoding("rgb").encode(bare, NEAR_MM, FAR_MM)


@pytest.mark.parametrize("name", ["rgb", "bgrd", "ctd"])
def test_encodings_are_pure(toy, name):
    color, depth = toy.color.copy(), toy.depth.copy()
    enc = get_encoding(name)
    a, b = enc.encode(toy, NEAR_MM, FAR_MM), enc.encode(toy, NEAR_MM, FAR_MM)
    assert a.tobytes() == b.tobytes() and a.flags.c_contiguous
    assert np.array_equal(toy.color, color) and np.array_equal(toy.depth, depth)
    assert a.shape == (*toy.shape, enc.channels) and a.dtype == np.uint8


@pytest.mark.parametrize("name", ["rgb", "bgrd", "ctd"])
def test_color_only_arrays_have_zero_depth_channels(toy, name):
    enc = get_encoding(name)
    x = enc.encode_color_only(toy.color)
    full = enc.encode(toy, NEAR_MM, FAR_MM)
    np.testing.assert_array_equal(x[..., :3], full[..., :3])
    if enc.channels == 4:
        assert not x[..., 3].any()


# ---- files ------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["rgb", "bgrd", "ctd"])
def test_written_file_reads_back_as_ultralytics_reads_it(tmp_path, toy, name):
    from ultralytics.utils.patches import imread

    enc = get_encoding(name)
    x = enc.encode(toy, NEAR_MM, FAR_MM)
    path = write_encoded_image(tmp_path / f"{name}.png", x, enc, NEAR_MM, FAR_MM)
    np.testing.assert_array_equal(read_encoded_image(path, name), x)
    flag = cv2.IMREAD_COLOR if enc.channels == 3 else cv2.IMREAD_UNCHANGED  # the dataloader's
    np.testing.assert_array_equal(imread(str(path), flags=flag), x)
    assert image_encoding(path) == (None if enc.channels == 3 else name)


def test_bgrd_file_is_write_rgbd_png_and_the_marker_names_the_encoding(tmp_path, toy):
    x = get_encoding("bgrd").encode(toy, NEAR_MM, FAR_MM)
    a = write_encoded_image(tmp_path / "a.png", x, "bgrd")
    b = write_rgbd_png(tmp_path / "b.png", fuse_rgbd(toy))
    assert a.read_bytes() == b.read_bytes()
    assert rgbd_png_marker(a)["encoding"] == "bgrd"
    np.testing.assert_array_equal(read_rgbd_png(a), fuse_rgbd(toy))


def test_ctd_marker_describes_the_file(tmp_path, toy):
    x = get_encoding("ctd").encode(toy, 250.0, 900.0)
    path = write_encoded_image(tmp_path / "c.png", x, "ctd", 250.0, 900.0)
    m = rgbd_png_marker(path)
    assert (m["encoding"], m["channels"], m["near_mm"], m["far_mm"]) == (
        "ctd",
        "b,a,L,N",
        250.0,
        900.0,
    )
    assert "normal angle" in m["depth_code"]


def test_a_file_of_another_encoding_is_refused_naming_both(tmp_path, toy):
    ctd = write_encoded_image(tmp_path / "c.png", get_encoding("ctd").encode(toy, 300, 1000), "ctd")
    bgrd = write_encoded_image(
        tmp_path / "b.png", get_encoding("bgrd").encode(toy, 300, 1000), "bgrd"
    )
    with pytest.raises(
        FileFormatError, match=r"c.png: the image is marked as encoding 'ctd' but 'bgrd'"
    ):
        read_encoded_image(ctd, "bgrd")
    with pytest.raises(FileFormatError, match=r"marked as encoding 'ctd' but 'bgrd'"):
        read_rgbd_png(ctd)  # seed 000's reader does not take seed 002's channels for colour
    with pytest.raises(
        FileFormatError, match=r"b.png: the image is marked as encoding 'bgrd' but 'ctd'"
    ):
        read_encoded_image(bgrd, "ctd")
    with pytest.raises(FileFormatError, match=r"marked as encoding 'bgrd' but 'rgb' \(B,G,R\)"):
        read_encoded_image(bgrd, "rgb")


def _with_marker_json(path, info: dict) -> None:
    """Replace the marker chunk after IHDR by one holding ``info`` (an older writer's)."""
    b = path.read_bytes()
    i = 8 + 25
    n = struct.unpack(">I", b[i : i + 4])[0]
    assert b[i + 4 : i + 8] == b"tEXt"
    data = b"pickpoint\0" + json.dumps(info).encode()
    chunk = (
        struct.pack(">I", len(data))
        + b"tEXt"
        + data
        + struct.pack(">I", zlib.crc32(b"tEXt" + data))
    )
    path.write_bytes(b[:i] + chunk + b[i + 12 + n :])


def test_an_older_marker_without_encoding_reads_as_bgrd(tmp_path, toy):
    path = write_rgbd_png(tmp_path / "old.png", fuse_rgbd(toy))
    old = {"rgbd": 1, "channels": "R,G,B,D", "depth_code": "linear 1..255, 0 = none",
           "near_mm": NEAR_MM, "far_mm": FAR_MM}  # fmt: skip
    _with_marker_json(path, old)
    assert rgbd_png_marker(path) == old and image_encoding(path) == "bgrd"
    np.testing.assert_array_equal(
        read_encoded_image(path, "bgrd"), to_network_order(fuse_rgbd(toy))
    )
    with pytest.raises(FileFormatError, match="marked as encoding 'bgrd' but 'ctd'"):
        read_encoded_image(path, "ctd")


def test_unmarked_four_channel_png_is_not_a_ctd_image(tmp_path, toy):
    path = tmp_path / "plain.png"
    cv2.imwrite(str(path), get_encoding("ctd").encode(toy, NEAR_MM, FAR_MM))
    with pytest.raises(FileFormatError, match="without pickpoint's marker; a 'ctd' image"):
        read_encoded_image(path, "ctd")


def test_write_checks_the_array_against_the_encoding(tmp_path, toy):
    x = get_encoding("bgrd").encode(toy, NEAR_MM, FAR_MM)
    with pytest.raises(ShapeError, match=r"'rgb' \(B,G,R\) image must be \(H, W, 3\)"):
        write_encoded_image(tmp_path / "x.png", x, "rgb")
    with pytest.raises(FileFormatError, match="as .png"):
        write_encoded_image(tmp_path / "x.jpg", x, "bgrd")
    with pytest.raises(ConfigError, match="unknown input encoding"):
        write_encoded_image(tmp_path / "x.png", x, "lab")


# ---- configs, models, checkpoints ---------------------------------------------------------------


def test_encoding_of_cfg_reads_the_key_then_falls_back():
    assert encoding_of_cfg({"input_encoding": "ctd", "input_order": "LabN"}).name == "ctd"
    assert encoding_of_cfg({"input_order": "BGRD", "channels": 4}).name == "bgrd"  # older YAMLs
    assert encoding_of_cfg({"input_order": "BGR"}).name == "rgb"
    assert encoding_of_cfg({"channels": 4}).name == "bgrd"  # stock Ultralytics YAML, rebuilt
    assert encoding_of_cfg({}).name == "rgb"  # Ultralytics' default: 3 channels
    with pytest.raises(
        ConfigError, match=r"m.yaml: field 'input_encoding': unknown input encoding 'hsv'"
    ):
        encoding_of_cfg({"input_encoding": "hsv"}, where="m.yaml")
    with pytest.raises(
        ConfigError, match="field 'input_order' 'RGBD' names no registered input encoding"
    ):
        encoding_of_cfg({"input_order": "RGBD"})
    with pytest.raises(ConfigError, match=r"channels \(6\)"):
        encoding_of_cfg({"channels": 6})


def test_every_packaged_model_declares_its_encoding():
    import yaml

    from pickpoint.models.factory import MODELS, cfg_path, load_cfg

    expect = {"yolov7-tiny-ctd": "ctd"}
    for name in MODELS:
        raw = yaml.safe_load(cfg_path(name).read_text())
        want = expect.get(name, "bgrd" if raw["channels"] == 4 else "rgb")
        assert raw["input_encoding"] == want, name
        cfg, _ = load_cfg(name)
        enc = get_encoding(want)
        assert (cfg["input_encoding"], cfg["input_order"], cfg["channels"]) == (
            want,
            enc.input_order,
            enc.channels,
        ), name


def test_channel_override_keeps_the_encoding_consistent(tmp_path):
    from pickpoint.models.factory import cfg_path, load_cfg

    def key(name, ch):
        cfg, _ = load_cfg(name, channels=ch)
        return cfg["input_encoding"], cfg["input_order"], cfg["channels"]

    assert key("yolov7-tiny-ctd", 4) == ("ctd", "LabN", 4)  # its own 4-channel encoding stays
    assert key("yolov7-tiny-ctd", 3) == ("rgb", "BGR", 3)
    assert key("yolo-tmppd", 4) == ("bgrd", "BGRD", 4)
    assert key("starbl-yolo", 3) == ("rgb", "BGR", 3)
    mine = tmp_path / "mine.yaml"
    base = cfg_path("yolov8n-pose-rgb").read_text()
    mine.write_text(base.replace("input_encoding: rgb", "input_encoding: ctd"))
    with pytest.raises(ConfigError, match="input_order 'BGR' contradicts input_encoding 'ctd'"):
        load_cfg(mine)
    old = "\n".join(line for line in base.splitlines() if not line.startswith("input_encoding"))
    mine.write_text(old)  # a YAML from before the key
    cfg, _ = load_cfg(mine)
    assert cfg["input_encoding"] == "rgb"


@pytest.mark.parametrize(
    "name, old_order, want",
    [("yolov8n-pose-rgbd", "BGRD", "bgrd"), ("yolov7-tiny-ctd", "BGRD", "bgrd"),
     ("yolov8n-pose-rgb", "BGR", "rgb"), ("yolov8n-pose-rgbd", None, "bgrd")],
)  # fmt: skip
def test_encoding_of_model_on_checkpoints_without_input_encoding(tmp_path, name, old_order, want):
    """Checkpoints written before ``input_encoding`` existed: ``input_order``, else channels.

    An old ``yolov7-tiny-ctd`` checkpoint said ``input_order: BGRD`` and was trained on the
    synth writer's B, G, R, D images, so ``bgrd`` is what it takes."""
    from pickpoint.models import PickpointYOLO, create

    model = create(name, scale="n")
    assert encoding_of_model(model) is get_encoding("ctd" if name == "yolov7-tiny-ctd" else want)
    yaml = model.model.yaml
    yaml.pop("input_encoding")
    if old_order is None:
        yaml.pop("input_order")
    else:
        yaml["input_order"] = old_order
    path = tmp_path / "old.pt"
    model.save(path)
    loaded = PickpointYOLO(str(path))
    assert "input_encoding" not in loaded.model.yaml
    assert encoding_of_model(loaded) is get_encoding(want)
    assert encoding_of_model(loaded.model) is get_encoding(want)


def test_a_checkpoint_carries_its_encoding(tmp_path):
    from pickpoint.models import PickpointYOLO, create

    model = create("yolov7-tiny-ctd", scale="n")
    model.save(tmp_path / "ctd.pt")
    loaded = PickpointYOLO(str(tmp_path / "ctd.pt"))
    assert loaded.model.yaml["input_encoding"] == "ctd"
    assert encoding_of_model(loaded).name == "ctd"


def test_encoding_of_model_refuses_a_network_of_other_channels():
    from ultralytics import YOLO

    from pickpoint.models.factory import cfg_path

    stock = YOLO(str(cfg_path("starbl-yolo")))  # stock Ultralytics builds 3 channels
    with pytest.raises(
        ConfigError,
        match=r"'bgrd' \(B,G,R,D\), 4 channels, but the network's first convolution takes 3",
    ):
        encoding_of_model(stock)


def test_the_shipped_checkpoint_takes_bgrd():
    """``starbl-yolo-synth.pt`` predates ``input_encoding``; its ``input_order: BGRD`` says bgrd."""
    from importlib import resources

    from pickpoint.models import PickpointYOLO

    path = resources.files("pickpoint") / "weights" / "starbl-yolo-synth.pt"
    if not path.is_file():
        pytest.skip("shipped weights not installed")
    model = PickpointYOLO(str(path))
    assert "input_encoding" not in model.model.yaml
    assert encoding_of_model(model) is get_encoding("bgrd")
