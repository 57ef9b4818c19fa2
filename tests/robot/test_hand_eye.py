"""Eye-in-hand hand-eye calibration with OpenCV's five solvers (seed 002 §2.3).

The accuracy bar (docs/hand-eye.md, "Accuracy"): from 15 noisy pairs (robot noise 0.5 mm and
0.1° per axis) every method recovers ``T_gripper_camera`` within 0.3° and 2 mm, on each of 20
seeds. ``pytest tests/robot/test_hand_eye.py -k bar -s`` prints the table.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import yaml

from pickpoint.errors import CalibrationError, ConfigError
from pickpoint.rgbd.camera import Intrinsics
from pickpoint.rgbd.transforms import load_hand_eye
from pickpoint.robot.calibration.hand_eye import (
    HAND_EYE_METHODS,
    T_base_camera,
    check_motion,
    compare_transforms,
    reprojection_report,
    solve_hand_eye,
)
from pickpoint.robot.calibration.synthetic_poses import make_transform, synthetic_hand_eye_pairs

BAR_ROTATION_DEG = 0.3
BAR_TRANSLATION_MM = 2.0
BAR_SEEDS = range(20)


@pytest.fixture(scope="module")
def exact():
    return synthetic_hand_eye_pairs(15, rng=7, robot_noise_mm=0.0, robot_noise_deg=0.0)


@pytest.mark.parametrize("method", HAND_EYE_METHODS)
def test_exact_data_exact_answer(exact, method):
    result = solve_hand_eye(exact.T_base_gripper, exact.T_camera_board, method, exact.names)
    np.testing.assert_allclose(result.T_gripper_camera, exact.T_gripper_camera_true, atol=1e-6)
    np.testing.assert_allclose(result.T_base_board, exact.T_base_board_true, atol=1e-6)
    assert result.method == method
    assert result.rotation_rms_deg < 1e-5 and result.translation_rms_mm < 1e-5
    assert result.motion_rotation_rms_deg < 1e-5 and result.motion_translation_rms_mm < 1e-5
    assert [v.name for v in result.per_view] == exact.names
    assert result.warnings == []


@pytest.fixture(scope="module")
def bar_errors() -> dict[str, np.ndarray]:
    """(seeds, 2) rotation (deg) and translation (mm) errors per method."""
    errors: dict[str, list[tuple[float, float]]] = {m: [] for m in HAND_EYE_METHODS}
    for seed in BAR_SEEDS:
        data = synthetic_hand_eye_pairs(15, rng=seed, robot_noise_mm=0.5, robot_noise_deg=0.1)
        for method in HAND_EYE_METHODS:
            r = solve_hand_eye(data.T_base_gripper, data.T_camera_board, method, data.names)
            errors[method].append(
                compare_transforms(r.T_gripper_camera, data.T_gripper_camera_true)
            )
    table = {m: np.array(e) for m, e in errors.items()}
    print(f"\nhand-eye bar: 15 pairs, robot noise 0.5 mm / 0.1° per axis, {len(BAR_SEEDS)} seeds")
    print(f"{'method':<11} {'rot mean°':>9} {'rot max°':>9} {'t mean mm':>9} {'t max mm':>9}")
    for m, e in table.items():
        print(
            f"{m:<11} {e[:, 0].mean():9.3f} {e[:, 0].max():9.3f} {e[:, 1].mean():9.3f} "
            f"{e[:, 1].max():9.3f}"
        )
    return table


@pytest.mark.parametrize("method", HAND_EYE_METHODS)
def test_bar_noisy_pairs(bar_errors, method):
    e = bar_errors[method]
    assert e[:, 0].max() <= BAR_ROTATION_DEG, f"{method}: rotation errors {e[:, 0].round(3)}"
    assert e[:, 1].max() <= BAR_TRANSLATION_MM, f"{method}: translation errors {e[:, 1].round(3)}"


def test_noisy_residual_report_reflects_noise():
    data = synthetic_hand_eye_pairs(15, rng=1, robot_noise_mm=0.5, robot_noise_deg=0.1)
    r = solve_hand_eye(data.T_base_gripper, data.T_camera_board, "park", data.names)
    # 0.1° per axis on the gripper moves the 0.3-0.6 m chain to the board by about a millimetre
    assert 0.1 < r.rotation_rms_deg < 0.25
    assert 0.8 < r.translation_rms_mm < 2.0
    assert 0.1 < r.motion_rotation_rms_deg < 0.5
    rot, trans = compare_transforms(r.T_base_board, data.T_base_board_true)
    assert rot < 0.1 and trans < 1.0
    assert r.warnings == []


def test_method_name_case_and_unknown_method(exact):
    r = solve_hand_eye(exact.T_base_gripper, exact.T_camera_board, "Daniilidis")
    assert r.method == "daniilidis"
    with pytest.raises(ConfigError) as err:
        solve_hand_eye(exact.T_base_gripper, exact.T_camera_board, "kabsch")
    assert str(err.value) == (
        "unknown hand-eye method 'kabsch'; choose one of tsai, park, horaud, andreff, daniilidis"
    )


def test_pure_translations_refused():
    G = np.array(
        [make_transform([0.1, 0.2, 0.3], [0.4 + 0.05 * k, 0.1 * (k % 2), 0.3]) for k in range(6)]
    )
    with pytest.raises(CalibrationError) as err:
        check_motion(G)
    assert "the gripper only translated" in str(err.value)
    assert "hand-eye needs rotations about at least two non-parallel axes" in str(err.value)
    with pytest.raises(CalibrationError, match="the gripper only translated"):
        solve_hand_eye(G, G, "tsai")


def test_parallel_axes_refused():
    axis = np.array([0.2, -0.3, 0.9]) / np.linalg.norm([0.2, -0.3, 0.9])
    G = np.array(
        [
            make_transform(axis * np.deg2rad(a), [0.4, 0.1 * k, 0.3])
            for k, a in enumerate([0, 20, -15, 35, 50])
        ]
    )
    with pytest.raises(CalibrationError) as err:
        check_motion(G)
    assert "all relative rotations of the gripper are about one axis" in str(err.value)
    assert "at least two non-parallel axes" in str(err.value)
    summary = check_motion(synthetic_hand_eye_pairs(15, rng=0).T_base_gripper)
    assert summary.n_poses == 15 and summary.max_rotation_deg > 40 and summary.axis_spread_deg > 45


def test_too_few_and_mismatched_counts(exact):
    with pytest.raises(CalibrationError, match="needs at least 3 poses, got 2"):
        solve_hand_eye(exact.T_base_gripper[:2], exact.T_camera_board[:2])
    with pytest.raises(CalibrationError) as err:
        solve_hand_eye(exact.T_base_gripper, exact.T_camera_board[:14])
    assert "15 robot poses (T_base_gripper) but 14 board poses (T_camera_board)" in str(err.value)


def test_non_rigid_pose_names_the_view(exact):
    G = exact.T_base_gripper.copy()
    G[3, :3, :3] *= 1.1
    with pytest.raises(
        CalibrationError, match="pose 'view_003' T_base_gripper rotation block is not"
    ):
        solve_hand_eye(G, exact.T_camera_board, names=exact.names)
    G = exact.T_base_gripper.copy()
    G[2, :3, 3] *= 1000.0
    with pytest.raises(
        CalibrationError,
        match="pose 'view_002' T_base_gripper translation is .* m"
        "illimetres given where metres are expected",
    ):
        solve_hand_eye(G, exact.T_camera_board, names=exact.names)


def test_pairing_out_of_order_refused(exact):
    order = np.roll(np.arange(15), 1)
    with pytest.raises(CalibrationError, match="robot and camera motions disagree"):
        solve_hand_eye(exact.T_base_gripper, exact.T_camera_board[order])


def test_inverted_poses_get_a_warning(exact):
    r = solve_hand_eye(np.linalg.inv(exact.T_base_gripper), exact.T_camera_board)
    assert any("not its inverse" in w for w in r.warnings)


def test_compare_transforms_values():
    T = make_transform([0, 0, np.deg2rad(90)], [0.003, 0.004, 0.0])
    rot, trans = compare_transforms(T, np.eye(4))
    assert rot == pytest.approx(90.0) and trans == pytest.approx(5.0)
    rots, transs = compare_transforms(np.stack([T, np.eye(4)]), np.stack([np.eye(4), np.eye(4)]))
    np.testing.assert_allclose(rots, [90.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(transs, [5.0, 0.0], atol=1e-9)


def test_T_base_camera_helper(exact):
    X = exact.T_gripper_camera_true
    stack = T_base_camera(exact.T_base_gripper, X)
    np.testing.assert_allclose(stack, exact.T_base_gripper @ X, atol=1e-12)
    np.testing.assert_allclose(T_base_camera(exact.T_base_gripper[0], X), stack[0], atol=1e-12)
    bad = X.copy()
    bad[:3, 3] = [50.0, 65.0, 40.0]
    with pytest.raises(CalibrationError, match="T_gripper_camera translation"):
        T_base_camera(exact.T_base_gripper, bad)


def _board_points() -> np.ndarray:
    gx, gy = np.meshgrid(np.arange(5) * 0.04 + 0.02, np.arange(4) * 0.04 + 0.015)
    return np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)


def test_reprojection_report(exact):
    K = Intrinsics(600.0, 600.0, 319.5, 239.5, 640, 480, (0.05, -0.1, 0.0, 0.0, 0.0))
    obj = _board_points()
    centres = []
    for C in exact.T_camera_board_true:
        rvec = cv2.Rodrigues(C[:3, :3])[0]
        centres.append(cv2.projectPoints(obj, rvec, C[:3, 3], K.K, np.array(K.distortion))[0][:, 0])
    r = solve_hand_eye(exact.T_base_gripper, exact.T_camera_board, "tsai", exact.names)
    report = reprojection_report(r, exact.T_base_gripper, centres, obj, K)
    assert report["rms_px"] < 1e-4 and report["max_px"] < 1e-4
    assert [v["name"] for v in report["per_view"]] == exact.names
    json.dumps(report, allow_nan=False)
    rng = np.random.default_rng(0)
    noisy = [c + rng.normal(0.0, 0.5, c.shape) for c in centres]
    report = reprojection_report(r, exact.T_base_gripper, noisy, obj, K)
    assert report["rms_px"] == pytest.approx(0.5 * np.sqrt(2), rel=0.15)
    wrong = r.__class__(
        **{
            **r.__dict__,
            "T_gripper_camera": r.T_gripper_camera @ make_transform([0, 0.01, 0], [0, 0, 0]),
        }
    )
    assert reprojection_report(wrong, exact.T_base_gripper, centres, obj, K)["rms_px"] > 3.0


def test_to_dict_and_save(tmp_path, exact):
    r = solve_hand_eye(exact.T_base_gripper, exact.T_camera_board, "horaud", exact.names)
    json.dumps(r.to_dict(), allow_nan=False)
    path = r.save(tmp_path / "hand_eye.yaml")
    data = yaml.safe_load(path.read_text())
    assert list(data)[:3] == ["T_gripper_camera", "method", "units"]
    assert data["method"] == "horaud" and len(data["residuals"]["per_view"]) == 15
    np.testing.assert_allclose(
        load_hand_eye(path, "T_gripper_camera"), r.T_gripper_camera, atol=1e-12
    )
    G = exact.T_base_gripper[0]
    path = r.save(tmp_path / "hand_eye.json", T_base_gripper=G)
    np.testing.assert_allclose(load_hand_eye(path), G @ r.T_gripper_camera, atol=1e-12)
    np.testing.assert_allclose(r.T_base_camera(G), G @ r.T_gripper_camera, atol=1e-12)
    with pytest.raises(CalibrationError, match="has no observation pose"):
        r.T_base_camera()
