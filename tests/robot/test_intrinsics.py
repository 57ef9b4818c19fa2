"""Intrinsics from the circle board (seed 002 §2.3) on 30 synthetic views with exact truth."""

from __future__ import annotations

import csv
import json
import math

import cv2
import numpy as np
import pytest
import yaml

from pickpoint.errors import CalibrationError, DTypeError, FileFormatError
from pickpoint.rgbd.camera import CameraRig, Intrinsics
from pickpoint.rgbd.camera_info_yaml import write_ros_camera_info
from pickpoint.robot.calibration.board import DEFAULT_BOARD
from pickpoint.robot.calibration.board_views import DEFAULT_TRUE_INTRINSICS, write_view_set
from pickpoint.robot.calibration.intrinsics import (
    board_pose,
    calibrate_intrinsics,
    coverage_image,
    detect_board,
    run_intrinsics,
)
from pickpoint.robot.calibration.intrinsics_report import read_images

TRUE = DEFAULT_TRUE_INTRINSICS


@pytest.fixture(scope="module")
def view_set(tmp_path_factory):
    """30 views of the default board at the default noise (seed 0), and their truth."""
    folder = write_view_set(tmp_path_factory.mktemp("views"), DEFAULT_BOARD, TRUE, n=30, seed=0)
    truth = json.loads((folder / "truth.json").read_text())
    return folder, truth


@pytest.fixture(scope="module")
def images(view_set):
    return read_images(view_set[0] / "images")


@pytest.fixture(scope="module")
def run(view_set, tmp_path_factory):
    out = tmp_path_factory.mktemp("calib")
    return run_intrinsics(view_set[0] / "images", DEFAULT_BOARD, out), out


def test_thirty_views_meet_the_bar(run):
    """The issue's bar: fx, fy within 0.5 %, cx, cy within 1 px, RMS <= 0.3 px."""
    calib, _ = run
    c = calib.intrinsics
    fx_pct, fy_pct = 100 * (c.fx / TRUE.fx - 1), 100 * (c.fy / TRUE.fy - 1)
    dcx, dcy = c.cx - TRUE.cx, c.cy - TRUE.cy
    print(
        f"\n30 views: fx {fx_pct:+.4f} %, fy {fy_pct:+.4f} %, cx {dcx:+.3f} px, cy {dcy:+.3f} px,"
        f" RMS {calib.rms_px:.4f} px, k1 {c.distortion[0]:.4f}, k2 {c.distortion[1]:.4f}"
    )
    assert len(calib.used_views) == 30
    assert abs(fx_pct) < 0.5 and abs(fy_pct) < 0.5
    assert abs(dcx) < 1.0 and abs(dcy) < 1.0
    assert calib.rms_px <= 0.3
    # the distortion is recovered too, and the reported uncertainty covers the error
    err = np.abs(np.subtract(c.distortion[:4], TRUE.distortion[:4]))
    assert np.all(err < [0.005, 0.02, 5e-4, 5e-4]), err
    assert abs(c.fx - TRUE.fx) < 5 * calib.std["fx"] + 0.05
    assert calib.std_focal_px[0] < 0.01 * TRUE.fx
    assert calib.coverage >= 0.9 and calib.warnings == []


def test_board_pose_matches_the_true_pose(images, view_set):
    """solvePnP with the true camera: every view within 0.5 mm and 0.1 degrees."""
    truth = view_set[1]["views"]
    worst_t, worst_r = 0.0, 0.0
    for name, img in images:
        T_true = np.array(truth[name.removesuffix(".png")]["T_camera_board"])
        T = board_pose(detect_board(img, DEFAULT_BOARD), DEFAULT_BOARD, TRUE)
        worst_t = max(worst_t, float(np.linalg.norm(T[:3, 3] - T_true[:3, 3])))
        cos = (np.trace(T[:3, :3].T @ T_true[:3, :3]) - 1) / 2
        worst_r = max(worst_r, math.degrees(math.acos(min(1.0, cos))))
    assert worst_t < 0.5e-3 and worst_r < 0.1


def test_outputs_are_written_and_read_back(run):
    calib, out = run
    for name in ("rig.yaml", "camera_info.yaml", "report.json", "report.md", "views.csv"):
        assert (out / name).is_file(), name
    assert CameraRig.load(out / "rig.yaml").color == calib.intrinsics
    assert CameraRig.load(out / "camera_info.yaml").color == calib.intrinsics
    report = json.loads((out / "report.json").read_text())
    assert report["views_used"] == 30 and report["rejected"] == {}
    assert report["rms_px"] == pytest.approx(calib.rms_px)
    assert set(report["std"]) == {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"}
    assert report["board"] == DEFAULT_BOARD.to_dict()
    rows = list(csv.DictReader((out / "views.csv").open()))
    assert len(rows) == 30 and rows[0]["name"] == "view_000.png" and rows[0]["used"] == "1"
    assert 0.2 < float(rows[0]["distance_m"]) < 0.8
    assert "| fx (px) |" in (out / "report.md").read_text()
    cover = cv2.imread(str(out / "coverage.png"))
    assert cover.shape == (480, 640, 3)


def test_coverage_image_marks_the_seen_centres(run):
    calib, _ = run
    img = coverage_image(calib)
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    u, v = np.round(calib.views[0].centres[0]).astype(int)
    assert img[v, u].max() < 250  # a dot is drawn at a detected centre
    small = coverage_image(calib, size=(320, 240))
    assert small.shape == (240, 320, 3)


def test_unfound_boards_are_skipped_and_reported(images):
    blank = np.full((480, 640, 3), 200, np.uint8)
    cut = images[0][1].copy()
    u = int(detect_board(cut, DEFAULT_BOARD)[:, 0].mean())
    cut[:, u:] = 90  # half the board cut off
    views = [*images[:12], ("blank.png", blank), ("cut.png", cut)]
    calib = calibrate_intrinsics(views, DEFAULT_BOARD, min_views=10)
    by_name = {v.name: v for v in calib.views}
    for name in ("blank.png", "cut.png"):
        assert not by_name[name].used and by_name[name].reason == "board not found"
        assert by_name[name].centres is None and by_name[name].T_camera_board is None
    assert len(calib.used_views) == 12
    assert any("2 of 14 views not used" in w for w in calib.warnings)


def test_a_warped_view_is_rejected_with_its_reprojection(images):
    """A view whose centres no pinhole + distortion model explains (a bent board)."""
    name, img = images[3]
    h, w = img.shape[:2]
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    bend_u = uu + 3.0 * np.sin(2 * np.pi * vv / 150.0).astype(np.float32)
    bend_v = vv + 3.0 * np.sin(2 * np.pi * uu / 150.0).astype(np.float32)
    warped = cv2.remap(img, bend_u, bend_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    assert detect_board(warped, DEFAULT_BOARD) is not None
    views = [*images[:3], ("bent.png", warped), *images[4:]]
    calib = calibrate_intrinsics(views, DEFAULT_BOARD, max_view_rms_px=1.0)
    bent = next(v for v in calib.views if v.name == "bent.png")
    assert not bent.used and bent.rms_px > 1.0
    assert bent.reason == f"reprojection {bent.rms_px:.2f} px > 1.00 px"
    assert calib.first_rms_px > calib.rms_px and len(calib.used_views) == 29
    assert abs(calib.intrinsics.fx / TRUE.fx - 1) < 0.005


def test_too_few_views_name_the_counts(images):
    views = [*images[:5], ("blank.png", np.zeros((480, 640), np.uint8))]
    with pytest.raises(CalibrationError, match=r"found in 5 of 6 images, at least 10.*blank\.png"):
        calibrate_intrinsics(views, DEFAULT_BOARD, min_views=10)


def test_mixed_sizes_name_the_files(images):
    small = ("small.png", cv2.resize(images[0][1], (320, 240)))
    with pytest.raises(CalibrationError, match=r"different sizes .*320x240: small\.png"):
        calibrate_intrinsics([*images[:12], small], DEFAULT_BOARD)


def test_bad_inputs_are_refused(images, tmp_path):
    with pytest.raises(CalibrationError, match="no calibration images"):
        calibrate_intrinsics([], DEFAULT_BOARD)
    with pytest.raises(CalibrationError, match="two calibration images are named"):
        calibrate_intrinsics([images[0], images[0]], DEFAULT_BOARD)
    with pytest.raises(DTypeError, match="uint8"):
        detect_board(np.zeros((48, 64), np.float32), DEFAULT_BOARD)
    grey = cv2.cvtColor(images[0][1], cv2.COLOR_RGB2GRAY)
    np.testing.assert_array_equal(
        detect_board(grey, DEFAULT_BOARD), detect_board(images[0][1], DEFAULT_BOARD)
    )
    (tmp_path / "good.png").write_bytes(cv2.imencode(".png", images[0][1])[1].tobytes())
    (tmp_path / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    with pytest.raises(FileFormatError, match=r"broken\.png"):
        run_intrinsics(tmp_path, DEFAULT_BOARD, tmp_path / "out")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileFormatError, match="no calibration images"):
        run_intrinsics(tmp_path / "empty", DEFAULT_BOARD, tmp_path / "out")
    with pytest.raises(FileFormatError, match="folder not found"):
        run_intrinsics(tmp_path / "missing", DEFAULT_BOARD, tmp_path / "out")
    assert not (tmp_path / "out").exists()  # nothing written when the run fails


def test_camera_info_yaml_round_trip(tmp_path):
    path = write_ros_camera_info(tmp_path / "camera_info.yaml", TRUE, camera_name="wrist")
    data = yaml.safe_load(path.read_text())
    assert list(data) == [
        "image_width",
        "image_height",
        "camera_name",
        "camera_matrix",
        "distortion_model",
        "distortion_coefficients",
        "rectification_matrix",
        "projection_matrix",
    ]
    assert data["camera_name"] == "wrist" and data["distortion_model"] == "plumb_bob"
    assert data["camera_matrix"]["data"] == [TRUE.fx, 0, TRUE.cx, 0, TRUE.fy, TRUE.cy, 0, 0, 1]
    assert data["projection_matrix"]["data"][:4] == [TRUE.fx, 0, TRUE.cx, 0]
    assert Intrinsics.from_dict(data) == TRUE
    assert CameraRig.load(path).color == TRUE
    rational = Intrinsics(600, 601, 320, 240, 640, 480, (0.1, -0.2, 0.001, 0.002, 0.01, 0.1, 0, 0))
    data = yaml.safe_load(write_ros_camera_info(tmp_path / "r.yaml", rational).read_text())
    assert data["distortion_model"] == "rational_polynomial"
    assert Intrinsics.from_dict(data) == rational


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"distortion_model": "equidistant"}, "equidistant"),
        ({"camera_matrix": {"rows": 3, "cols": 3, "data": [1, 0, 0]}}, "3x3"),
        (
            {"camera_matrix": {"rows": 3, "cols": 3, "data": [600, 1, 320, 0, 600, 240, 0, 0, 1]}},
            "skew",
        ),
        ({"image_width": -640}, "width"),
        ({"distortion_coefficients": {"rows": 1, "cols": 4, "data": [0, 0, 0, 0]}}, "5 coeff"),
    ],
)
def test_camera_info_yaml_errors_name_the_field(tmp_path, change, message):
    path = write_ros_camera_info(tmp_path / "camera_info.yaml", TRUE)
    data = {**yaml.safe_load(path.read_text()), **change}
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(CalibrationError, match=message):
        CameraRig.load(path)
