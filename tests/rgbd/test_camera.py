import json

import numpy as np
import pytest

from pickpoint.errors import CalibrationError, FileFormatError, PickpointError
from pickpoint.rgbd import CameraRig, Intrinsics


def test_intrinsics_matrix_and_dict_round_trip(intr):
    assert intr.K.tolist() == [[600.0, 0.0, 319.5], [0.0, 600.0, 239.5], [0.0, 0.0, 1.0]]
    assert Intrinsics.from_dict(intr.to_dict()) == intr


def test_scaled_keeps_pixel_centre_convention(intr):
    half = intr.scaled(320, 240)
    assert (half.fx, half.fy, half.cx, half.cy) == (300.0, 300.0, 159.5, 119.5)


def test_ros_camera_info_both_spellings():
    ros1 = {"width": 640, "height": 480, "K": [610, 0, 320, 0, 612, 241, 0, 0, 1], "D": [0.1]}
    ros2 = {"width": 640, "height": 480, "k": [610, 0, 320, 0, 612, 241, 0, 0, 1], "d": []}
    for msg in (ros1, ros2):
        k = Intrinsics.from_dict(msg)
        assert (k.fx, k.fy, k.cx, k.cy, k.width, k.height) == (610, 612, 320, 241, 640, 480)
    assert Intrinsics.from_dict(ros1).distortion == (0.1,)


def test_realsense_dump_with_column_major_extrinsics():
    # rs2_extrinsics stores the rotation column-major: this is a +90 deg rotation about z.
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    dump = {
        "color": {"width": 640, "height": 480, "ppx": 321.2, "ppy": 238.9, "fx": 615.0,
                  "fy": 615.5, "model": "brown_conrady", "coeffs": [0, 0, 0, 0, 0]},
        "depth": {"width": 848, "height": 480, "ppx": 424.0, "ppy": 240.0, "fx": 420.0,
                  "fy": 420.0, "coeffs": [0, 0, 0, 0, 0]},
        "depth_to_color": {"rotation": R.T.reshape(-1).tolist(), "translation": [0.015, 0, 0]},
        "depth_scale": 0.00025,
    }  # fmt: skip
    rig = CameraRig.from_dict(dump)
    assert rig.color.cx == 321.2 and rig.depth.width == 848
    np.testing.assert_allclose(rig.T_color_depth[:3, :3], R)
    np.testing.assert_allclose(rig.T_color_depth[:3, 3], [0.015, 0, 0])
    assert rig.depth_scale == 0.00025 and not rig.is_registered


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_rig_save_load_round_trip(tmp_path, intr, suffix):
    T = np.eye(4)
    T[:3, 3] = [0.025, -0.001, 0.002]
    rig = CameraRig(intr, intr.scaled(320, 240), T, 0.001)
    path = rig.save(tmp_path / f"rig{suffix}")
    assert CameraRig.load(path) == rig


def test_bare_intrinsics_file_gives_registered_rig(tmp_path, intr):
    path = tmp_path / "k.json"
    path.write_text(json.dumps(intr.to_dict()))
    rig = CameraRig.load(path)
    assert rig.is_registered and rig.color == intr


@pytest.mark.parametrize(
    "bad, field",
    [
        ({"fx": -1, "fy": 1, "cx": 0, "cy": 0, "width": 10, "height": 10}, "fx"),
        ({"fx": 1, "fy": 1, "cx": float("nan"), "cy": 0, "width": 10, "height": 10}, "cx"),
        ({"fx": 1, "fy": 1, "cx": 0, "cy": 0, "width": 10.5, "height": 10}, "width"),
        ({"fx": 1, "fy": 1, "cx": 0, "cy": 0, "width": 10, "height": "tall"}, "height"),
        ({"fx": 1, "fy": 1, "cx": 0, "width": 10, "height": 10}, "cy"),
    ],
)
def test_bad_intrinsics_name_the_field(bad, field):
    with pytest.raises(CalibrationError, match=field):
        Intrinsics.from_dict(bad)


def test_bad_extrinsic_is_rejected(intr):
    with pytest.raises(CalibrationError, match="4x4"):
        CameraRig(intr, T_color_depth=np.eye(3))
    T = np.eye(4)
    T[0, 0] = 2.0
    with pytest.raises(CalibrationError, match="rotation"):
        CameraRig(intr, T_color_depth=T)
    with pytest.raises(CalibrationError, match="depth_scale"):
        CameraRig(intr, depth_scale=0)


def test_rig_file_errors(tmp_path):
    with pytest.raises(FileFormatError, match="not found"):
        CameraRig.load(tmp_path / "missing.yaml")
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(FileFormatError, match="broken.json"):
        CameraRig.load(broken)
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text("color: {fx: 1}\n")
    with pytest.raises(CalibrationError, match="wrong.yaml.*fy"):
        CameraRig.load(wrong)
    with pytest.raises(FileFormatError, match=".txt"):
        CameraRig(Intrinsics(1, 1, 0, 0, 2, 2)).save(tmp_path / "rig.txt")


def test_errors_share_one_base():
    assert issubclass(CalibrationError, PickpointError)
    assert issubclass(FileFormatError, PickpointError)
