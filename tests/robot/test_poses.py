"""The robot poses file of hand-eye calibration (pickpoint.robot.calibration.poses)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from pickpoint.errors import CalibrationError, FileFormatError
from pickpoint.robot.calibration.poses import match_poses, read_poses, write_poses
from pickpoint.robot.calibration.synthetic_poses import make_transform, synthetic_hand_eye_pairs

HEADER_Q = "name,x,y,z,qx,qy,qz,qw\n"


@pytest.fixture()
def poses() -> dict[str, np.ndarray]:
    data = synthetic_hand_eye_pairs(5, rng=3)
    return dict(zip(data.names, data.T_base_gripper, strict=True))


@pytest.mark.parametrize("suffix", [".csv", ".json", ".yaml"])
@pytest.mark.parametrize("rotation", ["quaternion", "rotvec", "matrix"])
def test_round_trip(tmp_path, poses, suffix, rotation):
    if rotation == "matrix" and suffix == ".csv":
        with pytest.raises(CalibrationError, match="cannot be written"):
            write_poses(tmp_path / f"p{suffix}", poses, rotation)
        return
    path = write_poses(tmp_path / f"poses{suffix}", poses, rotation)
    back = read_poses(path)
    assert list(back) == list(poses)
    for name, T in poses.items():
        np.testing.assert_allclose(back[name], T, atol=1e-12)


def test_csv_values_and_order(tmp_path):
    path = tmp_path / "poses.csv"
    path.write_text(
        "# exported from the pendant\n"
        "name,x,y,z,rx,ry,rz\n"
        f"view_001,0.4,-0.1,0.3,0,0,{np.pi / 2}\n"
        "view_000,0.5,0.0,0.2,0,0,0\n"
    )
    poses = read_poses(path)
    assert list(poses) == ["view_001", "view_000"]
    expected = make_transform([0, 0, np.pi / 2], [0.4, -0.1, 0.3])
    np.testing.assert_allclose(poses["view_001"], expected, atol=1e-12)
    np.testing.assert_allclose(poses["view_001"][:3, 0], [0, 1, 0], atol=1e-12)


def test_yaml_bare_list_and_matrix_record(tmp_path):
    T = make_transform([0.1, 0.2, 0.3], [0.3, 0.1, 0.5])
    path = tmp_path / "poses.yaml"
    path.write_text(
        yaml.safe_dump(
            [
                {"name": "a", "T_base_gripper": T.tolist()},
                {"name": "b", "x": 0.1, "y": 0.2, "z": 0.3, "qx": 0, "qy": 0, "qz": 0, "qw": 1},
            ]
        )
    )
    poses = read_poses(path)
    np.testing.assert_allclose(poses["a"], T, atol=1e-12)
    np.testing.assert_allclose(poses["b"][:3, 3], [0.1, 0.2, 0.3])


def test_declared_millimetres_are_converted(tmp_path):
    csv_path = tmp_path / "poses.csv"
    csv_path.write_text("# units: mm\n" + HEADER_Q + "v0,400,-100,300,0,0,0,1\n")
    np.testing.assert_allclose(read_poses(csv_path)["v0"][:3, 3], [0.4, -0.1, 0.3])
    yaml_path = tmp_path / "poses.yaml"
    rec = {"name": "v0", "x": 400, "y": 0, "z": 300, "rx": 0, "ry": 0, "rz": 0}
    yaml_path.write_text(yaml.safe_dump({"units": "mm", "poses": [rec]}))
    np.testing.assert_allclose(read_poses(yaml_path)["v0"][:3, 3], [0.4, 0.0, 0.3])


def test_undeclared_millimetres_are_refused(tmp_path):
    path = tmp_path / "poses.csv"
    path.write_text(HEADER_Q + "v0,0.4,0,0.3,0,0,0,1\nv1,400,-100,300,0,0,0,1\n")
    with pytest.raises(CalibrationError) as err:
        read_poses(path)
    msg = str(err.value)
    assert "line 3 'v1'" in msg and "poses.csv" in msg
    assert "millimetres given where metres are expected? declare units: mm or convert" in msg


def test_metres_declared_as_millimetres_are_refused(tmp_path):
    path = tmp_path / "poses.json"
    rec = {"name": "v0", "x": 0.4, "y": 0.0, "z": 0.3, "rx": 0, "ry": 0, "rz": 0}
    path.write_text(json.dumps({"units": "mm", "poses": [rec]}))
    with pytest.raises(CalibrationError, match="metres given where millimetres are declared"):
        read_poses(path)


def test_unknown_units_refused(tmp_path):
    path = tmp_path / "poses.yaml"
    path.write_text(yaml.safe_dump({"units": "inch", "poses": []}))
    with pytest.raises(CalibrationError, match="units 'inch' is not supported; expected m or mm"):
        read_poses(path)


def test_quaternion_not_unit_refused_and_near_unit_normalised(tmp_path):
    path = tmp_path / "poses.csv"
    path.write_text(HEADER_Q + "v0,0.4,0,0.3,0,0,0.5,1\n")
    with pytest.raises(CalibrationError) as err:
        read_poses(path)
    assert "line 2 'v0'" in str(err.value)
    assert "norm 1.118034, expected a unit quaternion (within 0.001 of 1)" in str(err.value)
    q = Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_quat() * 1.0005
    path.write_text(HEADER_Q + "v0,0.4,0,0.3," + ",".join(repr(float(v)) for v in q) + "\n")
    R = read_poses(path)["v0"][:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R, Rotation.from_quat(q).as_matrix(), atol=1e-12)


def test_both_rotation_forms_refused(tmp_path):
    path = tmp_path / "poses.csv"
    path.write_text("name,x,y,z,qx,qy,qz,qw,rx,ry,rz\nv0,0.4,0,0.3,0,0,0,1,0,0,0\n")
    with pytest.raises(CalibrationError) as err:
        read_poses(path)
    assert "line 2 'v0' gives both a quaternion (qx, qy, qz, qw) and a rotation vector" in str(
        err.value
    )
    assert "give exactly one rotation" in str(err.value)


def test_mixed_forms_by_row_with_empty_cells(tmp_path):
    path = tmp_path / "poses.csv"
    path.write_text(
        "name,x,y,z,qx,qy,qz,qw,rx,ry,rz\nv0,0.4,0,0.3,0,0,0,1,,,\nv1,0.4,0,0.3,,,,,0,0,1\n"
    )
    poses = read_poses(path)
    np.testing.assert_allclose(poses["v1"][:3, :3], Rotation.from_rotvec([0, 0, 1]).as_matrix())


@pytest.mark.parametrize(
    ("row", "expected"),
    [
        ("v0,0.4,0,0.3,0,0,0,", "line 2 'v0' is missing field 'qw'; a quaternion pose needs"),
        ("v0,0.4,abc,0.3,0,0,0,1", "line 2 'v0' field 'y' must be a number, got the text 'abc'"),
        ("v0,0.4,nan,0.3,0,0,0,1", "line 2 'v0' field 'y' is nan, expected a finite number"),
        (",0.4,0,0.3,0,0,0,1", "line 2 needs a 'name'"),
    ],
)
def test_bad_records(tmp_path, row, expected):
    path = tmp_path / "poses.csv"
    path.write_text(HEADER_Q + row + "\n")
    with pytest.raises(CalibrationError) as err:
        read_poses(path)
    assert expected in str(err.value)


def test_unknown_field_and_non_text_name(tmp_path):
    path = tmp_path / "poses.yaml"
    rec = {"name": "v0", "x": 0.4, "y": 0, "z": 0.3, "qx": 0, "qy": 0, "qz": 0, "qw": 1}
    path.write_text(yaml.safe_dump({"poses": [{**rec, "speed": 3}]}))
    with pytest.raises(CalibrationError, match=r"poses\[0\] 'v0': unknown field 'speed'"):
        read_poses(path)
    path.write_text(yaml.safe_dump({"poses": [{**rec, "name": 3}]}))
    with pytest.raises(
        CalibrationError, match=r"poses\[0\] 3 needs a 'name' \(the image file stem"
    ):
        read_poses(path)
    path.write_text(yaml.safe_dump({"robot": "ur5", "poses": [rec]}))
    with pytest.raises(CalibrationError, match="unknown top-level field 'robot'"):
        read_poses(path)


def test_declared_rotation_form_enforced(tmp_path):
    path = tmp_path / "poses.yaml"
    rec = {"name": "v0", "x": 0.4, "y": 0, "z": 0.3, "qx": 0, "qy": 0, "qz": 0, "qw": 1}
    path.write_text(yaml.safe_dump({"rotation": "rotvec", "poses": [rec]}))
    with pytest.raises(CalibrationError, match="does not give a rotvec"):
        read_poses(path)


def test_rotation_vector_in_degrees_refused(tmp_path):
    path = tmp_path / "poses.csv"
    path.write_text("name,x,y,z,rx,ry,rz\nv0,0.4,0,0.3,0,0,90\n")
    with pytest.raises(CalibrationError, match="degrees given where radians are expected"):
        read_poses(path)


def test_duplicate_names_refused(tmp_path):
    path = tmp_path / "poses.csv"
    path.write_text(HEADER_Q + "v0,0.4,0,0.3,0,0,0,1\nv1,0.4,0,0.3,0,0,0,1\nv0,0.5,0,0.3,0,0,0,1\n")
    with pytest.raises(CalibrationError) as err:
        read_poses(path)
    assert "line 4 'v0': duplicate name 'v0' (also at line 2)" in str(err.value)


def test_empty_and_unreadable_files(tmp_path):
    for name, text in (("p.csv", HEADER_Q), ("p.yaml", ""), ("p.json", '{"poses": []}')):
        (tmp_path / name).write_text(text)
        with pytest.raises(CalibrationError, match="no poses; expected one record per"):
            read_poses(tmp_path / name)
    with pytest.raises(FileFormatError, match="robot poses file not found"):
        read_poses(tmp_path / "missing.csv")
    with pytest.raises(FileFormatError, match="unknown robot poses file type '.txt'"):
        read_poses(tmp_path / "poses.txt")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(FileFormatError, match="is not valid JSON"):
        read_poses(tmp_path / "bad.json")
    (tmp_path / "nohead.csv").write_text("v0,0.4,0,0.3,0,0,0,1\n")
    with pytest.raises(FileFormatError, match="line 1 must be a header naming the columns"):
        read_poses(tmp_path / "nohead.csv")


def test_match_poses_aligns_by_stem(poses):
    images = ["calib/view_004.png", "view_000.png", "view_001", "view_002.jpg", "view_003.png"]
    matched = match_poses(poses, images)
    assert len(matched) == 5
    for T, name in zip(
        matched, ["view_004", "view_000", "view_001", "view_002", "view_003"], strict=True
    ):
        np.testing.assert_array_equal(T, poses[name])


def test_match_poses_mismatched_sets(poses):
    images = ["view_000.png", "view_001.png", "view_002.png", "view_009.png"]
    with pytest.raises(CalibrationError) as err:
        match_poses(poses, images)
    msg = str(err.value)
    assert "4 images but 5 robot poses" in msg
    assert "images without a pose: ['view_009']" in msg
    assert "poses without an image: ['view_003', 'view_004']" in msg
    with pytest.raises(CalibrationError, match="images 0 and 1 share the name 'view_000'"):
        match_poses(poses, ["a/view_000.png", "b/view_000.png"])
