"""Every malformed rig file gives a one-line PickpointError naming the file and the field."""

import json
import re

import numpy as np
import pytest

from pickpoint.errors import CalibrationError, FileFormatError
from pickpoint.rgbd import CameraRig, Intrinsics

COLOR = {"fx": 600, "fy": 600, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480}
RS = {"width": 640, "height": 480, "ppx": 320, "ppy": 240, "fx": 600, "fy": 600}
K9 = [600, 0, 320, 0, 600, 240, 0, 0, 1]
EYE = np.eye(4).tolist()


def rig(**fields):
    return json.dumps({"color": COLOR, **fields})


CASES = [
    # (case id, file text (.json) or YAML text (str starting with '#yaml'), message pattern)
    ("depth_scale_text", "#yaml\ncolor: {fx: 1, fy: 1, cx: 0, cy: 0, width: 2, height: 2}\n"
     "depth_scale: abc\n", r"depth_scale must be a number, got the text 'abc'"),
    ("depth_scale_zero", rig(depth_scale=0), r"depth_scale must be > 0 \(metres/unit\), got 0"),
    ("depth_scale_bool", rig(depth_scale=True), r"depth_scale must be a number, got the boolean"),
    ("T_ragged", rig(T_color_depth=[[1, 0, 0, 0], [0, 1, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
     r"T_color_depth must be a 4x4 homogeneous transform .*ragged, with \[4, 3, 4, 4\]"),
    ("T_text", rig(T_color_depth="identity"),
     r"T_color_depth must be a 4x4 matrix of numbers, got the text 'identity'"),
    ("T_text_entry", rig(T_color_depth=[["a", 0, 0, 0]] + EYE[1:]),
     r"T_color_depth\[0\]\[0\] must be a number, got the text 'a'"),
    ("T_3x3", rig(T_color_depth=np.eye(3).tolist()), r"T_color_depth must be a 4x4 .*got 3 rows"),
    ("T_mm", rig(T_color_depth=[[1, 0, 0, 15], *EYE[1:]]),
     r"T_color_depth translation is 15.000 m, more than 5 m: millimetres given"),
    ("T_typo", rig(T_colour_depth=EYE), r"unknown field 'T_colour_depth'.*'T_color_depth'"),
    ("both_extrinsics", rig(T_color_depth=EYE, depth_to_color={}),
     r"both 'T_color_depth' and 'depth_to_color'"),
    ("distortion_text", json.dumps({"color": {**COLOR, "distortion": "abc"}}),
     r"color: intrinsics field 'distortion' must be a list of numbers, got str 'abc'"),
    ("distortion_entry", json.dumps({"color": {**COLOR, "distortion": [0.1, "x"]}}),
     r"color: intrinsics field 'distortion'\[1\] must be a number, got the text 'x'"),
    ("distortion_scalar", json.dumps({"color": {**COLOR, "distortion": 0.1}}),
     r"color: intrinsics field 'distortion' must be a list of numbers, got float 0.1"),
    ("distortion_nan", json.dumps({"color": {**COLOR, "distortion": [float("nan")]}}),
     r"color: intrinsics field 'distortion' must be finite"),
    ("ros_D_text", json.dumps({"width": 640, "height": 480, "K": K9, "D": "plumb_bob"}),
     r"CameraInfo field 'D' must be a list of numbers, got str 'plumb_bob'"),
    ("ros_K_text", json.dumps({"width": 640, "height": 480, "K": ["a"] * 9}),
     r"CameraInfo field 'K'\[0\] must be a number, got the text 'a'"),
    ("ros_K_length", json.dumps({"width": 640, "height": 480, "K": [1, 2, 3, 4]}),
     r"CameraInfo field 'K' must hold 9 numbers, got 4"),
    ("ros_K_scalar", json.dumps({"width": 640, "height": 480, "k": 5}),
     r"CameraInfo field 'k' must be a list of numbers, got int 5"),
    ("ros_K_last_row", json.dumps({"width": 640, "height": 480, "K": K9[:8] + [0]}),
     r"CameraInfo 'K' must be \[fx, 0, cx, 0, fy, cy, 0, 0, 1\]"),
    ("ros_no_width", json.dumps({"height": 480, "K": K9}), r"CameraInfo is missing field 'width'"),
    ("rs_no_translation", json.dumps({"color": RS, "depth": RS,
                                      "depth_to_color": {"rotation": [1, 0, 0, 0, 1, 0, 0, 0, 1]}}),
     r"depth_to_color is missing field 'translation'"),
    ("rs_ragged_rotation", json.dumps({"color": RS, "depth_to_color": {
        "rotation": [[1, 0, 0], [0, 1], [0, 0, 1]], "translation": [0, 0, 0]}}),
     r"depth_to_color.rotation must be a flat list of 9 numbers"),
    ("rs_short_rotation", json.dumps({"color": RS, "depth_to_color": {
        "rotation": [1, 0, 0], "translation": [0, 0, 0]}}),
     r"depth_to_color.rotation must hold 9 numbers, got 3"),
    ("rs_translation_text", json.dumps({"color": RS, "depth_to_color": {
        "rotation": [1, 0, 0, 0, 1, 0, 0, 0, 1], "translation": "0 0 0"}}),
     r"depth_to_color.translation must be a list of numbers, got str"),
    ("rs_mirror", json.dumps({"color": RS, "depth_to_color": {
        "rotation": [1, 0, 0, 0, 1, 0, 0, 0, -1], "translation": [0.015, 0, 0]}}),
     r"depth_to_color rotation block has determinant -1.0000, expected \+1"),
    ("rs_extrinsics_list", json.dumps({"color": RS, "depth_to_color": [1, 2]}),
     r"depth_to_color must be a mapping with 'rotation'"),
    ("rs_no_ppy", json.dumps({"color": {k: v for k, v in RS.items() if k != "ppy"}}),
     r"color: RealSense intrinsics is missing field 'ppy'"),
    ("color_list", "#yaml\ncolor: [1, 2, 3]\n", r"color: intrinsics must be a mapping, got list"),
    ("color_null", "#yaml\ncolor:\n", r"color: intrinsics must be a mapping, got NoneType"),
    ("depth_number", rig(depth=5), r"depth: intrinsics must be a mapping, got int"),
    ("width_fraction", json.dumps({"color": {**COLOR, "width": 1.5}}),
     r"color: intrinsics field 'width' must be a positive integer, got 1.5"),
    ("width_bool", json.dumps({"color": {**COLOR, "width": True}}),
     r"color: intrinsics field 'width' must be a number, got the boolean True"),
    ("fx_huge_int", json.dumps({"color": {**COLOR, "fx": 10**400}}),
     r"color: intrinsics field 'fx' is too large for a float"),
    ("fx_date", "#yaml\ncolor: {fx: 2001-01-01, fy: 1, cx: 0, cy: 0, width: 2, height: 2}\n",
     r"color: intrinsics field 'fx' must be a number, got date"),
    ("top_level_list", "#yaml\n[1, 2]\n", r"rig must be a mapping, got list"),
    ("empty", "", r"rig file is empty; expected a mapping with 'color'"),
    ("comment_only", "#yaml\n# nothing here\n", r"rig file is empty"),
]  # fmt: skip


@pytest.mark.parametrize("text, pattern", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_rig_file_names_file_and_field(tmp_path, text, pattern):
    suffix = ".yaml" if text.startswith("#yaml") or not text else ".json"
    path = tmp_path / f"rig{suffix}"
    path.write_text(text.removeprefix("#yaml\n"))
    with pytest.raises(CalibrationError) as info:
        CameraRig.load(path)
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    assert re.search(pattern, message), message
    assert "\n" not in message


@pytest.mark.parametrize(
    "make, pattern",
    [
        (lambda p: p.mkdir(), r"is a directory, expected a rig file"),
        (lambda p: p.write_bytes(b"color: \xff\xfe bad\n"), r"rig file is not UTF-8 text"),
        (lambda p: p.write_text("color: {fx: [1, 2\n"), r"rig file is not valid YAML"),
        (
            lambda p: p.write_text("[" * 5000 + "]" * 5000),
            r"rig file is nested too deeply to be YAML",
        ),
        (lambda p: None, r"rig file not found"),
    ],
    ids=["directory", "not_utf8", "bad_yaml", "too_deep", "missing"],
)
def test_unreadable_rig_file_is_a_file_format_error(tmp_path, make, pattern):
    path = tmp_path / "rig.yaml"
    make(path)
    with pytest.raises(FileFormatError, match=re.escape(str(path)) + ": " + pattern):
        CameraRig.load(path)


def test_numeric_text_is_a_number():
    """PyYAML (YAML 1.1) reads 1e-3 as text; such numeric text is read as the number."""
    rig_ = CameraRig.from_dict({"color": {**COLOR, "fx": "6e2"}, "depth_scale": "2.5e-4"})
    assert rig_.color.fx == 600.0 and rig_.depth_scale == 0.00025


def test_direct_readers_raise_calibration_errors():
    with pytest.raises(CalibrationError, match="CameraInfo must be a mapping"):
        Intrinsics.from_ros_camera_info([1, 2])
    with pytest.raises(CalibrationError, match="RealSense intrinsics is missing field 'fx'"):
        Intrinsics.from_realsense({"ppx": 1})
    with pytest.raises(CalibrationError, match="intrinsics field 'distortion'"):
        Intrinsics(1, 1, 0, 0, 2, 2, distortion="k1")  # type: ignore[arg-type]
