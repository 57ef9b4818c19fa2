"""``pickpoint calibrate hand-eye | compose | nine-point | simulate`` on synthetic recordings
with exact truth (seed 002 §2.3; docs/calibration.md, docs/hand-eye.md)."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
import yaml

from pickpoint.cli import main
from pickpoint.rgbd.transforms import load_hand_eye
from pickpoint.robot.calibration.arm_views import arm_views, board_in_view, write_arm_view_set
from pickpoint.robot.calibration.board import DEFAULT_BOARD
from pickpoint.robot.calibration.hand_eye import HAND_EYE_METHODS, compare_transforms
from pickpoint.robot.calibration.hand_eye_run import consensus_method
from pickpoint.robot.calibration.poses import read_poses, write_poses
from pickpoint.robot.calibration.synthetic_poses import make_transform, synthetic_nine_points


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """15 rendered views of an arm motion + the robot's noisy poses (0.5 mm / 0.1°)."""
    folder = tmp_path_factory.mktemp("arm") / "rec"
    write_arm_view_set(folder, n=15, seed=3)
    return folder


def _truth(folder):
    return json.loads((folder / "truth.json").read_text())


def _hand_eye(folder, out, *extra):
    return main(["calibrate", "hand-eye", "--images", str(folder / "images"), "--poses",
                 str(folder / "poses.csv"), "--rig", str(folder / "rig.yaml"), "--board",
                 str(folder / "board.yaml"), "--out", str(out), *extra])  # fmt: skip


def test_arm_views_keep_the_board_in_view_and_truth_is_consistent():
    views = arm_views(6, seed=1, render=False)
    X, W = views.T_gripper_camera_true, views.T_base_board_true
    for G, C in zip(views.T_base_gripper_true, views.T_camera_board_true, strict=True):
        np.testing.assert_allclose(G @ X @ C, W, atol=1e-9)  # the board never moves
        assert board_in_view(DEFAULT_BOARD, views.intrinsics, C)
    rot, trans = compare_transforms(views.T_base_gripper, views.T_base_gripper_true)
    assert 0 < np.max(trans) < 3.0 and 0 < np.max(rot) < 0.6  # 0.5 mm / 0.1° per axis


def test_hand_eye_command_recovers_the_truth(recording, tmp_path, capsys):
    assert _hand_eye(recording, tmp_path / "he") == 0
    X_true = np.array(_truth(recording)["T_gripper_camera"])
    X = load_hand_eye(tmp_path / "he" / "hand_eye.yaml", key="T_gripper_camera")
    rot, trans = compare_transforms(X, X_true)
    assert rot <= 0.3 and trans <= 2.0, (rot, trans)  # the hand-eye bar
    report = json.loads((tmp_path / "he" / "report.json").read_text())
    assert set(report["methods"]) == set(HAND_EYE_METHODS)
    assert report["best_method"] in HAND_EYE_METHODS
    for m in HAND_EYE_METHODS:  # the board through the whole chain lands within a few px
        assert 0.1 < report["methods"][m]["reprojection"]["rms_px"] < 5.0
    rows = list(csv.DictReader(open(tmp_path / "he" / "views.csv")))
    assert len(rows) == 15 and all(r["used"] == "1" for r in rows)
    assert "chosen" in capsys.readouterr().out


def test_without_a_rig_the_intrinsics_come_from_the_same_images(recording, tmp_path):
    code = main(["calibrate", "hand-eye", "--images", str(recording / "images"), "--poses",
                 str(recording / "poses.csv"), "--out", str(tmp_path / "he")])  # fmt: skip
    assert code == 0
    from pickpoint.rgbd.camera import CameraRig

    fx_true = _truth(recording)["intrinsics"]["fx"]
    fx = CameraRig.load(tmp_path / "he" / "intrinsics" / "rig.yaml").color.fx
    assert abs(fx - fx_true) / fx_true < 0.005
    X = load_hand_eye(tmp_path / "he" / "hand_eye.yaml", key="T_gripper_camera")
    rot, trans = compare_transforms(X, np.array(_truth(recording)["T_gripper_camera"]))
    assert rot <= 0.3 and trans <= 2.0


def test_one_method_and_an_unknown_one(recording, tmp_path, capsys):
    assert _hand_eye(recording, tmp_path / "p", "--method", "park") == 0
    assert json.loads((tmp_path / "p" / "report.json").read_text())["best_method"] == "park"
    assert _hand_eye(recording, tmp_path / "q", "--method", "kabsch") == 2
    err = capsys.readouterr().err
    assert "unknown hand-eye method 'kabsch'" in err and "daniilidis" in err


def test_a_view_without_the_board_is_skipped_and_reported(recording, tmp_path):
    rec = tmp_path / "rec"
    shutil.copytree(recording, rec)
    blank = np.full((480, 640, 3), 200, np.uint8)
    import cv2

    cv2.imwrite(str(rec / "images" / "view_099.png"), blank)
    poses = read_poses(rec / "poses.csv")
    poses["view_099"] = poses["view_000"] @ make_transform([0.3, 0.0, 0.0], [0, 0, 0.01])
    write_poses(rec / "poses.csv", poses)
    assert _hand_eye(rec, tmp_path / "he") == 0
    rows = {r["name"]: r for r in csv.DictReader(open(tmp_path / "he" / "views.csv"))}
    assert rows["view_099"]["used"] == "0" and rows["view_099"]["reason"] == "board not found"
    assert "view_099: board not found" in (tmp_path / "he" / "report.md").read_text()


def test_images_and_poses_that_do_not_match_are_refused(recording, tmp_path, capsys):
    rec = tmp_path / "rec"
    shutil.copytree(recording, rec)
    poses = read_poses(rec / "poses.csv")
    del poses["view_004"]
    write_poses(rec / "poses.csv", poses)
    assert _hand_eye(rec, tmp_path / "he") == 2
    err = capsys.readouterr().err
    assert "view_004" in err and "error:" in err


def test_pure_translations_are_refused_with_the_reason(recording, tmp_path, capsys):
    rec = tmp_path / "rec"
    shutil.copytree(recording, rec)
    poses = read_poses(rec / "poses.csv")
    R0 = poses["view_000"][:3, :3]
    for T in poses.values():
        T[:3, :3] = R0  # the arm only translated
    write_poses(rec / "poses.csv", poses)
    assert _hand_eye(rec, tmp_path / "he") == 2
    assert "only translated" in capsys.readouterr().err


def test_intrinsics_of_another_image_size_are_refused(recording, tmp_path, capsys):
    rig = yaml.safe_load((recording / "rig.yaml").read_text())
    rig["color"]["width"], rig["color"]["height"] = 1280, 960
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(rig))
    code = main(["calibrate", "hand-eye", "--images", str(recording / "images"), "--poses",
                 str(recording / "poses.csv"), "--rig", str(tmp_path / "rig.yaml"), "--board",
                 str(recording / "board.yaml"), "--out", str(tmp_path / "he")])  # fmt: skip
    assert code == 2
    assert "image is 640x480, the intrinsics are for 1280x960" in capsys.readouterr().err


def test_compose_writes_the_T_base_camera_detect_reads(recording, tmp_path):
    assert _hand_eye(recording, tmp_path / "he") == 0
    out = tmp_path / "T_base_camera.yaml"
    assert main(["calibrate", "compose", "--hand-eye", str(tmp_path / "he" / "hand_eye.yaml"),
                 "--poses", str(recording / "poses.csv"), "--pose", "view_007",
                 "--out", str(out)]) == 0  # fmt: skip
    X = load_hand_eye(tmp_path / "he" / "hand_eye.yaml", key="T_gripper_camera")
    G = read_poses(recording / "poses.csv")["view_007"]
    np.testing.assert_allclose(load_hand_eye(out), G @ X, atol=1e-12)
    truth = _truth(recording)["views"]["view_007"]
    true_T = np.array(truth["T_base_gripper"]) @ np.array(_truth(recording)["T_gripper_camera"])
    rot, trans = compare_transforms(load_hand_eye(out), true_T)
    assert rot < 0.5 and trans < 3.0  # hand-eye error plus that pose's robot noise


def test_compose_refuses_an_unknown_pose_and_a_wrong_file(recording, tmp_path, capsys):
    assert _hand_eye(recording, tmp_path / "he") == 0
    args = ["calibrate", "compose", "--poses", str(recording / "poses.csv"), "--out",
            str(tmp_path / "o.yaml")]  # fmt: skip
    he = str(tmp_path / "he" / "hand_eye.yaml")
    assert main([*args, "--hand-eye", he, "--pose", "nope"]) == 2
    assert "no pose named 'nope'" in capsys.readouterr().err
    assert main([*args, "--hand-eye", str(recording / "rig.yaml"), "--pose", "view_001"]) == 2
    assert "expected a mapping with 'T_gripper_camera'" in capsys.readouterr().err


def test_nine_point_command(tmp_path, capsys):
    d = synthetic_nine_points(rng=2, touch_noise_mm=0, depth_noise_mm=0, pixel_noise_px=0,
                              robot_noise_mm=0, robot_noise_deg=0)  # fmt: skip
    G = d.T_base_gripper_obs
    doc = {
        "observation_pose": {"T_base_gripper": G.tolist()},
        "points": [
            {"name": n, "base": b.tolist(), "camera": c.tolist()}
            for n, b, c in zip(d.names, d.points_base, d.points_camera, strict=True)
        ],
    }
    (tmp_path / "nine.yaml").write_text(yaml.safe_dump(doc))
    code = main(["calibrate", "nine-point", "--points", str(tmp_path / "nine.yaml"), "--out",
                 str(tmp_path / "run")])  # fmt: skip
    assert code == 0
    assert "over 9 points" in capsys.readouterr().out
    X = load_hand_eye(tmp_path / "run" / "hand_eye.yaml", key="T_gripper_camera")
    np.testing.assert_allclose(X, d.T_gripper_camera_true, atol=1e-9)
    np.testing.assert_allclose(load_hand_eye(tmp_path / "run" / "hand_eye.yaml"),
                               d.T_base_camera_true, atol=1e-9)  # fmt: skip


def test_consensus_method_never_picks_the_outlier():
    near = {m: make_transform([0.0, 0.0, 0.001 * k], [0.001 * k, 0, 0]) for k, m in
            enumerate(["tsai", "park", "horaud", "daniilidis"])}  # fmt: skip
    near["andreff"] = make_transform([0.0, 0.0, 0.0], [0.004, 0.0, 0.0])  # 4 mm off
    assert consensus_method(near) in ("park", "horaud")  # the middle of the cluster
    two = {"tsai": np.eye(4), "park": make_transform([0, 0, 0], [0.01, 0, 0])}
    assert consensus_method(two) == "tsai"


def test_simulate_writes_the_accuracy_table(tmp_path):
    from pickpoint.robot.calibration.simulate import run_simulation

    report = run_simulation(tmp_path, seeds=1, views=12, pairs=8, quiet=True)
    rec = report.records[0]
    assert rec["intrinsics"]["fx_pct"] < 0.5 and rec["intrinsics"]["rms_px"] < 0.3
    assert rec["hand_eye_images"]["board_found"] == 8
    for m in (*HAND_EYE_METHODS, "chosen (consensus)"):
        assert rec["hand_eye_exact"][m]["rotation_deg"] < 0.5
    table = (tmp_path / "table.md").read_text()
    assert (
        "| nine-point | rotation (deg) |" in table and "hand-eye, board poses from images" in table
    )
    rows = json.loads((tmp_path / "records.json").read_text())["rows"]
    assert len(rows) == 5 + 2 * 2 * (len(HAND_EYE_METHODS) + 1) + 2
    assert (tmp_path / "command.txt").read_text().startswith("pickpoint calibrate simulate")


def test_calibrate_help_imports_no_torch():
    code = (
        "import sys\nfrom pickpoint.cli import main\ntry:\n    main(['calibrate', '--help'])\n"
        "except SystemExit:\n    pass\nassert 'torch' not in sys.modules, 'torch imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)


def test_render_refuses_zero_views(tmp_path, capsys):
    assert main(["calibrate", "render", "--out", str(tmp_path / "r"), "--views", "0"]) == 2
    assert "--views must be >= 1, got 0" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
