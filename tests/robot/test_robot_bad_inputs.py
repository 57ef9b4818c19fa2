"""Bad inputs to the robot room: each gets a clear PickpointError (CLI: one line, exit 2)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from pickpoint.cli import main
from pickpoint.errors import CalibrationError, ConfigError, FileFormatError
from pickpoint.rgbd.camera import Intrinsics
from pickpoint.robot.calibration.board import DEFAULT_BOARD, CircleBoard, save_printable
from pickpoint.robot.calibration.hand_eye import solve_hand_eye
from pickpoint.robot.calibration.nine_point import nine_point_from_file, read_nine_point_file
from pickpoint.robot.calibration.poses import read_poses
from pickpoint.robot.calibration.simulate import run_simulation
from pickpoint.robot.calibration.synthetic_poses import (
    synthetic_hand_eye_pairs,
    synthetic_nine_points,
)
from pickpoint.robot.obstacles.config import ObstacleConfig
from pickpoint.robot.obstacles.runs import watch, write_aisle_frames

HEADER = "name,x,y,z,qx,qy,qz,qw\n"


def _cli(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


# ---- robot poses file ----------------------------------------------------------------------
def test_poses_csv_duplicate_column_refused(tmp_path):
    p = tmp_path / "poses.csv"
    p.write_text("name,x,y,z,x,qx,qy,qz,qw\nv0,0.4,0,0.3,0.5,0,0,0,1\n")
    with pytest.raises(FileFormatError, match=r"line 1 names the column 'x' twice"):
        read_poses(p)


def test_poses_csv_semicolons_get_a_hint(tmp_path):
    p = tmp_path / "poses.csv"
    p.write_text("name;x;y;z;qx;qy;qz;qw\nv0;0.4;0;0.3;0;0;0;1\n")
    with pytest.raises(FileFormatError, match="columns must be separated by commas"):
        read_poses(p)


def test_poses_yaml_list_of_strings_says_mapping(tmp_path):
    p = tmp_path / "poses.yaml"
    p.write_text("- view_000\n- view_001\n")
    with pytest.raises(
        CalibrationError, match=r"poses\[0\] must be a mapping of fields.*'view_000'"
    ):
        read_poses(p)


def test_poses_csv_bom_and_windows_line_endings_read(tmp_path):
    p = tmp_path / "poses.csv"
    p.write_bytes(("\ufeff" + HEADER + "v0,0.4,0,0.3,0,0,0,1\n").replace("\n", "\r\n").encode())
    assert read_poses(p)["v0"][:3, 3].tolist() == [0.4, 0.0, 0.3]


# ---- hand-eye --------------------------------------------------------------------------------
def test_inverted_robot_poses_refused_not_internal_error():
    d = synthetic_hand_eye_pairs(15, rng=0)
    inverted = np.linalg.inv(d.T_base_gripper)  # T_gripper_base given for T_base_gripper
    with pytest.raises(CalibrationError, match=r"\(park\) found no rotation.*not its inverse"):
        solve_hand_eye(inverted, d.T_camera_board, "park")


def test_hand_eye_cli_prints_the_warnings(tmp_path, capsys):
    rec = tmp_path / "rec"
    assert main(["calibrate", "render", "--arm", "--out", str(rec), "--views", "8"]) == 0
    poses = read_poses(rec / "poses.csv")
    inv = tmp_path / "inv.yaml"
    records = [{"name": n, "T_base_gripper": np.linalg.inv(T).tolist()} for n, T in poses.items()]
    inv.write_text(yaml.safe_dump({"poses": records}))
    capsys.readouterr()
    rc, out, err = _cli(capsys, "calibrate", "hand-eye", "--images", rec / "images", "--poses",
                        inv, "--rig", rec / "rig.yaml", "--out", tmp_path / "he",
                        "--method", "tsai")  # fmt: skip
    assert rc == 0
    assert "pickpoint calibrate: warning: large AX=XB residuals" in err


# ---- output paths ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "argv",
    [
        ["calibrate", "render", "--views", "2", "--out"],
        ["calibrate", "intrinsics", "--images", "nowhere", "--out"],
        ["calibrate", "simulate", "--seeds", "1", "--out"],
        ["obstacles", "scene", "--frames", "1", "--out"],
        ["obstacles", "evaluate", "--frames", "1", "--out"],
    ],
)
def test_out_that_is_a_file_is_a_clear_error(tmp_path, capsys, argv):
    target = tmp_path / "afile"
    target.write_text("x")
    rc, _, err = _cli(capsys, *argv, target)
    assert rc == 2
    assert f"error: --out {target} exists and is not a folder" in err


def test_out_below_a_file_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    rc, _, err = _cli(capsys, "calibrate", "render", "--views", "1", "--out",
                      tmp_path / "afile" / "sub")  # fmt: skip
    assert rc == 2
    assert "afile is a file, so the folder cannot be made" in err


def test_compose_out_folder_and_bad_matrix_name_the_file(tmp_path, capsys):
    poses = tmp_path / "poses.csv"
    poses.write_text(HEADER + "v0,0.4,0,0.3,0,0,0,1\n")
    he = tmp_path / "he.yaml"
    he.write_text("T_gripper_camera: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n")
    rc, _, err = _cli(capsys, "calibrate", "compose", "--hand-eye", he, "--poses", poses,
                      "--pose", "v0", "--out", tmp_path)  # fmt: skip
    assert rc == 2
    assert f"--out {tmp_path} is a folder; expected a file name" in err
    he.write_text("T_gripper_camera: [[2,0,0,0],[0,2,0,0],[0,0,2,0],[0,0,0,1]]\n")
    rc, _, err = _cli(capsys, "calibrate", "compose", "--hand-eye", he, "--poses", poses,
                      "--pose", "v0", "--out", tmp_path / "T.yaml")  # fmt: skip
    assert rc == 2
    assert f"{he}: T_gripper_camera rotation block is not orthonormal" in err


# ---- board, intrinsics, simulate -----------------------------------------------------------
def test_board_circles_too_small_to_print(tmp_path):
    board = CircleBoard(rows=11, cols=4, spacing_m=0.015, diameter_m=1e-5)
    with pytest.raises(ConfigError, match=r"diameter_m' is 1e-05 m: 0\.\d+ px at 300 dpi"):
        save_printable(board, tmp_path / "b.png")
    assert not (tmp_path / "b.png").exists()


def test_board_not_found_anywhere_asks_about_the_board(tmp_path, capsys):
    assert main(["calibrate", "render", "--out", str(tmp_path / "v"), "--views", "3"]) == 0
    board = tmp_path / "board.yaml"
    CircleBoard(rows=11, cols=5, spacing_m=0.015, diameter_m=0.0075).save(board)
    rc, _, err = _cli(capsys, "calibrate", "intrinsics", "--images", tmp_path / "v" / "images",
                      "--board", board, "--min-views", "3", "--out", tmp_path / "i")  # fmt: skip
    assert rc == 2
    assert "found in 0 of 3 images" in err
    assert "do rows, cols, asymmetric match the printed board?" in err


def test_simulate_views_below_the_intrinsics_minimum():
    with pytest.raises(ConfigError, match=r"--views >= 10 .* got 1, 3, 15"):
        run_simulation(None, seeds=1, views=3, pairs=15, quiet=True)


def test_simulate_two_pairs():
    with pytest.raises(ConfigError, match=r"--pairs >= 3, got 1, 30, 2"):
        run_simulation(None, seeds=1, pairs=2, quiet=True)


# ---- nine-point --------------------------------------------------------------------------------
K = Intrinsics(600.0, 600.0, 319.5, 239.5, 640, 480)


def _nine_doc():
    d = synthetic_nine_points(rng=5)
    T = d.T_base_gripper_obs
    obs = dict(zip("xyz", T[:3, 3].tolist(), strict=True)) | dict(
        zip(
            ("qx", "qy", "qz", "qw"),
            Rotation.from_matrix(T[:3, :3]).as_quat().tolist(),
            strict=True,
        )  # fmt: skip
    )
    points = [
        {"name": n, "base": b.tolist(), "camera": c.tolist()}
        for n, b, c in zip(d.names, d.points_base, d.points_camera, strict=True)
    ]
    return {"observation_pose": obs, "points": points}


def _pixel(doc, k, uv, depth):
    doc["points"][k].pop("camera")
    doc["points"][k].update(pixel=uv, depth_m=depth)


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (lambda d: d["points"][0]["base"].__setitem__(0, float("nan")),
         r"points\[0\] 'p1' base is \[nan, "),
        (lambda d: d["points"].__setitem__(0, {**d["points"][0], "name": None}),
         r"points\[0\]: 'name' must be text \(e\.g\. p1\), got None"),
        (lambda d: d.update(units="mm"),
         r"units: mm is declared but the farthest touched point is .* use units: m"),
        (lambda d: _pixel(d, 0, [5000.0, 3000.0], 0.5),
         r"pixel \[5000\.0, 3000\.0\] is outside the 640x480 image"),
        (lambda d: _pixel(d, 1, [320.0, 240.0], 498.0),
         r"'p2' depth_m is 498, more than 5 m: depth_m is always metres"),
    ],
)  # fmt: skip
def test_nine_point_file_bad_values(tmp_path, change, expected):
    doc = _nine_doc()
    change(doc)
    path = tmp_path / "nine.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(CalibrationError, match=expected) as err:
        read_nine_point_file(path, intrinsics=K)
    assert str(path) in str(err.value)


@pytest.mark.parametrize(
    ("n", "expected"),
    [(2, r"points_base \(touched\): 2 points; a rigid fit needs at least 3"),
     (9, r"points_base \(touched\): the points are collinear")],
)  # fmt: skip
def test_nine_point_degenerate_points_name_the_file(tmp_path, n, expected):
    doc = _nine_doc()
    doc["points"] = doc["points"][:n]
    if n == 9:
        for i, p in enumerate(doc["points"]):
            p["base"], p["camera"] = [0.4 + 0.01 * i, 0.1, 0.0], [0.01 * i, 0.0, 0.5]
    path = tmp_path / "nine.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(CalibrationError, match=f"^{path}: {expected}"):
        nine_point_from_file(path)


def test_nine_point_pixel_without_rig_mentions_rig(tmp_path, capsys):
    doc = _nine_doc()
    _pixel(doc, 0, [320.0, 240.0], 0.5)
    path = tmp_path / "nine.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    rc, _, err = _cli(capsys, "calibrate", "nine-point", "--points", path, "--out", tmp_path / "o")
    assert rc == 2
    assert "gives a pixel; pass the camera intrinsics to back-project it (--rig rig.yaml" in err
    assert not (tmp_path / "o").exists()


def test_nine_point_cli_prints_the_warnings(tmp_path, capsys):
    doc = _nine_doc()
    doc["points"] = doc["points"][:5]
    path = tmp_path / "nine.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    rc, _, err = _cli(capsys, "calibrate", "nine-point", "--points", path, "--out", tmp_path / "o")
    assert rc == 0
    assert "pickpoint calibrate: warning: only 5 points" in err


# ---- obstacles -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("field", "value", "expected"),
    [
        ("sensor_height_m", 350, r"sensor_height_m must be <= 5 m \(millimetres or centimetres"),
        ("max_range_m", 300, r"max_range_m must be <= 20 m"),
        ("red_m", float("nan"), r"red_m must be a finite number, got nan"),
    ],
)
def test_obstacle_config_units_and_values(field, value, expected):
    with pytest.raises(ConfigError, match=expected):
        ObstacleConfig(**{field: value})


def test_obstacle_config_red_beyond_yellow_names_the_file(tmp_path):
    path = tmp_path / "obstacles.yaml"
    path.write_text("red_m: 2.5\nyellow_m: 2.0\n")
    with pytest.raises(ConfigError, match=f"^{path}: ObstacleConfig: need red_m < yellow_m"):
        ObstacleConfig.load(path)


def test_watch_rig_of_another_size_names_the_frame(tmp_path):
    frames = write_aisle_frames(tmp_path / "f", n_frames=1, seed=0)
    rig = tmp_path / "rig.yaml"
    rig.write_text((frames / "rig.yaml").read_text().replace("width: 640", "width: 1280")
                   .replace("height: 480", "height: 720"))  # fmt: skip
    with pytest.raises(CalibrationError, match=r"aisle_0000_color\.png: color image is 640x480 "
                       r"\(WxH\) but the intrinsics are for 1280x720.*--rig"):  # fmt: skip
        watch(frames, rig=rig)


def test_watch_max_frames_below_one_refused(tmp_path):
    frames = write_aisle_frames(tmp_path / "f", n_frames=1, seed=0)
    with pytest.raises(ConfigError, match=r"--max-frames >= 1, got -1"):
        watch(frames, max_frames=-1)


def test_default_board_still_prints(tmp_path):
    out = save_printable(DEFAULT_BOARD, tmp_path / "b.png", dpi=50)
    assert out.exists()
