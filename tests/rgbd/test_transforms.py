"""check_rigid_transform and load_hand_eye: each transform defect refused with its message."""

import json
import re

import numpy as np
import pytest
import yaml

from pickpoint.errors import CalibrationError, FileFormatError
from pickpoint.rgbd import CameraRig, Intrinsics, check_rigid_transform, load_hand_eye
from pickpoint.rgbd.transforms import MAX_TRANSLATION_M


def with_entry(i, j, value):
    T = np.eye(4)
    T[i, j] = value
    return T


def quaternion_matrix(q, t=(0.0, 0.0, 0.0)):
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = t
    return T


DEFECTS = [
    ("scaled", np.diag([2.0, 3.0, 1.0, 1.0]),
     r"rotation block is not orthonormal \(max \|R R\^T - I\| = 8 > 0.0001\): a rigid transform "
     r"has no scale or shear"),
    ("mirrored", np.diag([1.0, 1.0, -1.0, 1.0]),
     r"rotation block has determinant -1.0000, expected \+1 \(a determinant of -1 is a mirror"),
    ("nan", with_entry(0, 3, np.nan), r"contains NaN or inf"),
    ("inf", with_entry(1, 3, np.inf), r"contains NaN or inf"),
    ("millimetres", with_entry(0, 3, 500.0),
     r"translation is 500.000 m, more than 5 m: millimetres given where metres are expected\?"),
    ("last_row", with_entry(3, 2, 1.0),
     r"last row must be \[0, 0, 0, 1\], got \[0.0, 0.0, 1.0, 1.0\]"),
    ("ragged", [[1, 0, 0, 0], [0, 1, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
     r"must be a 4x4 homogeneous transform \(4 rows of 4 numbers\); its rows are ragged, with "
     r"\[4, 3, 4, 4\] entries"),
    ("strings", [["x", "0", "0", "0"], ["0", "1", "0", "0"], ["0", "0", "1", "0"],
                 ["0", "0", "0", "1"]], r"\[0\]\[0\] must be a number, got the text 'x'"),
    ("text", "identity", r"must be a 4x4 matrix of numbers, got the text 'identity'"),
    ("booleans", [[True, False, False, False], *np.eye(4)[1:].tolist()],
     r"\[0\]\[0\] must be a number, got the boolean True"),
    ("3x3", np.eye(3),
     r"4x4 homogeneous transform \(4 rows of 4 numbers\), got (shape \(3, 3\)|3 rows)"),
    ("flat16", np.eye(4).ravel().tolist(), r"row 0 is float 1.0"),
    ("five_rows", np.eye(4).tolist() + [[0, 0, 0, 1]], r"got 5 rows"),
    ("mapping", {"rotation": [1, 0, 0]}, r"4 rows of 4 numbers\), got dict"),
    ("sheared", with_entry(0, 1, 0.3), r"not orthonormal"),
]  # fmt: skip
IDS = [d[0] for d in DEFECTS]


@pytest.mark.parametrize("value, pattern", [d[1:] for d in DEFECTS], ids=IDS)
def test_defect_refused_by_check_rigid_transform(value, pattern):
    with pytest.raises(CalibrationError) as info:
        check_rigid_transform(value, "T_base_camera")
    assert str(info.value).startswith("T_base_camera"), info.value
    assert re.search(pattern, str(info.value)), info.value


@pytest.mark.parametrize("value, pattern", [d[1:] for d in DEFECTS], ids=IDS)
@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_defect_refused_by_load_hand_eye(tmp_path, value, pattern, suffix):
    path = tmp_path / f"hand_eye{suffix}"
    data = {"T_base_camera": value.tolist() if isinstance(value, np.ndarray) else value}
    path.write_text(json.dumps(data) if suffix == ".json" else yaml.safe_dump(data))
    with pytest.raises(CalibrationError) as info:
        load_hand_eye(path)
    assert str(info.value).startswith(f"{path}: T_base_camera"), info.value
    assert re.search(pattern, str(info.value)), info.value


def test_rig_extrinsic_uses_the_same_validator():
    intr = Intrinsics(600, 600, 319.5, 239.5, 640, 480)
    for _, value, pattern in DEFECTS:
        with pytest.raises(CalibrationError, match=r"CameraRig.T_color_depth.*" + pattern):
            CameraRig(intr, T_color_depth=value)


def test_rotations_from_quaternions_are_accepted():
    rng = np.random.default_rng(0)
    for _ in range(200):
        T = quaternion_matrix(rng.normal(size=4), rng.uniform(-2.8, 2.8, 3))
        np.testing.assert_array_equal(check_rigid_transform(T), T)
    # Six printed digits, as calibration tools write them, pass the 1e-4 tolerance.
    T = np.round(quaternion_matrix([0.9, 0.1, -0.3, 0.2], (0.4, -0.1, 0.6)), 6)
    assert check_rigid_transform(T.tolist()).dtype == np.float64


def test_translation_bound_and_options():
    assert check_rigid_transform(with_entry(2, 3, MAX_TRANSLATION_M))[2, 3] == 5.0
    assert check_rigid_transform(with_entry(2, 3, 500.0), max_translation_m=None)[2, 3] == 500.0
    with pytest.raises(CalibrationError, match="more than 1 m"):
        check_rigid_transform(with_entry(2, 3, 1.5), max_translation_m=1.0)
    # Integer arrays and numeric text (PyYAML reads 5e-2 as text) are numbers.
    assert check_rigid_transform(np.eye(4, dtype=np.int64)).dtype == np.float64
    text = [[1, 0, 0, "5e-2"], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    assert check_rigid_transform(text)[0, 3] == 0.05


def test_load_hand_eye_file_shapes_and_errors(tmp_path):
    T = quaternion_matrix([1, 0.2, 0, 0], (0.3, 0.0, 0.5))
    bare = tmp_path / "bare.yaml"
    bare.write_text(yaml.safe_dump(T.tolist()))
    np.testing.assert_allclose(load_hand_eye(bare), T)
    keyed = tmp_path / "keyed.json"
    keyed.write_text(json.dumps({"T_tool_camera": T.tolist()}))
    np.testing.assert_allclose(load_hand_eye(keyed, key="T_tool_camera"), T)
    with pytest.raises(CalibrationError, match=r"keyed.json: no field 'T_base_camera' \(found "):
        load_hand_eye(keyed)
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(CalibrationError, match="empty.yaml: T_base_camera is empty"):
        load_hand_eye(empty)
    (tmp_path / "dir.yaml").mkdir()
    with pytest.raises(FileFormatError, match="dir.yaml: is a directory"):
        load_hand_eye(tmp_path / "dir.yaml")
    latin = tmp_path / "latin.yaml"
    latin.write_bytes(b"T_base_camera: \xe9\n")
    with pytest.raises(FileFormatError, match="latin.yaml: hand-eye file is not UTF-8"):
        load_hand_eye(latin)
    with pytest.raises(FileFormatError, match="missing.yaml: hand-eye file not found"):
        load_hand_eye(tmp_path / "missing.yaml")
