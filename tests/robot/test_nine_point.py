"""Seed 002 §2.3's 9-point hand-eye method (pickpoint.robot.calibration.nine_point)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from pickpoint.errors import CalibrationError
from pickpoint.rgbd.camera import Intrinsics
from pickpoint.rgbd.transforms import load_hand_eye
from pickpoint.robot.calibration.hand_eye import compare_transforms
from pickpoint.robot.calibration.nine_point import (
    fit_rigid,
    nine_point_hand_eye,
    read_nine_point_file,
)
from pickpoint.robot.calibration.synthetic_poses import make_transform, synthetic_nine_points

BAR_ROTATION_DEG = 0.3
BAR_TRANSLATION_MM = 2.0

EXACT = dict(
    touch_noise_mm=0.0,
    depth_noise_mm=0.0,
    pixel_noise_px=0.0,
    robot_noise_mm=0.0,
    robot_noise_deg=0.0,
)


def test_fit_rigid_exact_and_weighted():
    rng = np.random.default_rng(0)
    src = rng.uniform(-0.3, 0.3, (9, 3))
    T = make_transform([0.3, -1.2, 2.0], [0.4, -0.2, 0.6])
    dst = src @ T[:3, :3].T + T[:3, 3]
    est, rms = fit_rigid(src, dst)
    np.testing.assert_allclose(est, T, atol=1e-12)
    assert rms < 1e-12
    dst[4] += [0.05, 0.0, 0.0]  # one bad point, weighted out
    est, rms = fit_rigid(src, dst, weights=np.r_[np.ones(4), 0.0, np.ones(4)])
    np.testing.assert_allclose(est, T, atol=1e-12)
    assert rms == pytest.approx(0.05 / 3.0, rel=1e-9)  # unweighted RMS: sqrt(0.05**2 / 9)


@pytest.mark.parametrize(
    ("points", "expected"),
    [
        ([[0, 0, 0], [0.1, 0, 0]], "2 points; a rigid fit needs at least 3 non-collinear points"),
        ([[0, 0, 0], [0.1, 0, 0], [0.2, 0.0001, 0], [0.3, 0, 0]], "the points are collinear"),
        ([[0.5, 0, 0]] * 4, "the points coincide"),
        ([[0, 0, 0], [0.1, 0, 0], [0, np.nan, 0]], "point 2 is [0.0, nan, 0.0]"),
    ],
)
def test_fit_rigid_refuses_degenerate_points(points, expected):
    P = np.array(points, dtype=np.float64)
    with pytest.raises(CalibrationError) as err:
        fit_rigid(P, P)
    assert expected in str(err.value)


def test_exact_data_exact_answer():
    d = synthetic_nine_points(rng=4, **EXACT)
    r = nine_point_hand_eye(d.points_base, d.points_camera, d.T_base_gripper_obs, d.names)
    np.testing.assert_allclose(r.T_gripper_camera, d.T_gripper_camera_true, atol=1e-6)
    np.testing.assert_allclose(r.T_base_camera(), d.T_base_camera_true, atol=1e-6)
    assert r.method == "nine_point" and r.translation_rms_mm < 1e-6
    assert [p.name for p in r.per_point] == [f"p{i}" for i in range(1, 10)]
    assert r.warnings == []


def _bar(kwargs: dict, seeds=range(20)) -> np.ndarray:
    """(seeds, 4): rotation deg / translation mm errors of T_gripper_camera, then T_base_camera."""
    rows = []
    for seed in seeds:
        d = synthetic_nine_points(rng=seed, **kwargs)
        r = nine_point_hand_eye(d.points_base, d.points_camera, d.T_base_gripper_obs)
        rows.append(
            compare_transforms(r.T_gripper_camera, d.T_gripper_camera_true)
            + compare_transforms(r.T_base_camera(), d.T_base_camera_true)
        )
    e = np.array(rows)
    print(
        f"\nnine-point {kwargs or 'default noise'}: T_gripper_camera rot mean/max "
        f"{e[:, 0].mean():.3f}/{e[:, 0].max():.3f}°, t {e[:, 1].mean():.2f}/{e[:, 1].max():.2f} mm;"
        f" T_base_camera rot {e[:, 2].mean():.3f}/{e[:, 2].max():.3f}°, "
        f"t {e[:, 3].mean():.2f}/{e[:, 3].max():.2f} mm"
    )
    return e


@pytest.mark.xfail(
    strict=True,
    reason="not met (docs/hand-eye.md, Accuracy): 9 coplanar points with 0.5 mm touch and 1 mm "
    "depth noise give about 0.26° mean / 0.43° max and 2.3 / 4.0 mm over 20 seeds",
)
def test_bar_nine_point_default_noise():
    e = _bar({})
    assert e[:, 0].max() <= BAR_ROTATION_DEG and e[:, 1].max() <= BAR_TRANSLATION_MM


def test_nine_point_error_matches_the_noise():
    """Regression guard, not the bar: the error is the size the noise predicts, and it shrinks
    with the noise (the fit adds nothing of its own)."""
    e = _bar({})
    assert 0.15 < e[:, 0].mean() < 0.35 and 1.2 < e[:, 1].mean() < 3.0
    quiet = _bar(dict(touch_noise_mm=0.05, depth_noise_mm=0.1, pixel_noise_px=0.03))
    assert quiet[:, 2].max() < 0.1 * e[:, 2].max() + 0.01


def test_fewer_than_nine_points_warns_and_two_refused():
    d = synthetic_nine_points(rng=1, **EXACT)
    r = nine_point_hand_eye(
        d.points_base[[0, 2, 6, 8]], d.points_camera[[0, 2, 6, 8]], d.T_base_gripper_obs
    )
    np.testing.assert_allclose(r.T_gripper_camera, d.T_gripper_camera_true, atol=1e-6)
    assert r.warnings and "only 4 points: seed 002 §2.3's method uses 9" in r.warnings[0]
    with pytest.raises(CalibrationError, match="2 points; a rigid fit needs at least 3"):
        nine_point_hand_eye(d.points_base[:2], d.points_camera[:2], d.T_base_gripper_obs)
    with pytest.raises(CalibrationError, match="the points are collinear"):
        nine_point_hand_eye(d.points_base[:3], d.points_camera[:3], d.T_base_gripper_obs)


def test_bad_point_sets():
    d = synthetic_nine_points(rng=2)
    G = d.T_base_gripper_obs
    with pytest.raises(CalibrationError, match="9 touched points .* but 8 camera points"):
        nine_point_hand_eye(d.points_base, d.points_camera[:8], G)
    with pytest.raises(CalibrationError, match=r"point 'p\d' is .* millimetres given where metres"):
        nine_point_hand_eye(d.points_base * 1000, d.points_camera, G)
    flipped = d.points_camera * [1, 1, -1]
    with pytest.raises(CalibrationError, match="point 'p1' has z = -.* behind the camera"):
        nine_point_hand_eye(d.points_base, flipped, G)
    swapped = d.points_camera[[1, 0, *range(2, 9)]]  # (reversing all 9 is a 180° turn of the grid
    r = nine_point_hand_eye(d.points_base, swapped, G)  # and fits: docs/hand-eye.md warns of it)
    assert any("are the points paired in the same order" in w for w in r.warnings)


def _write(path, data):
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _pose_record(T):
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    return dict(zip("xyz", T[:3, 3].tolist(), strict=True)) | dict(
        zip(("qx", "qy", "qz", "qw"), q.tolist(), strict=True)
    )


def test_read_file_camera_points_and_save(tmp_path):
    d = synthetic_nine_points(rng=5)
    points = [
        {"name": n, "base": b.tolist(), "camera": c.tolist()}
        for n, b, c in zip(d.names, d.points_base, d.points_camera, strict=True)
    ]
    path = _write(
        tmp_path / "nine.yaml",
        {"observation_pose": _pose_record(d.T_base_gripper_obs), "points": points},
    )
    data = read_nine_point_file(path)
    assert data.names == d.names
    np.testing.assert_allclose(data.T_base_gripper_obs, d.T_base_gripper_obs, atol=1e-12)
    np.testing.assert_allclose(data.points_camera, d.points_camera, atol=1e-15)
    r = data.solve()
    saved = r.save(tmp_path / "hand_eye.yaml")
    np.testing.assert_allclose(load_hand_eye(saved), r.T_base_camera(), atol=1e-12)
    np.testing.assert_allclose(
        load_hand_eye(saved, "T_gripper_camera"), r.T_gripper_camera, atol=1e-12
    )


@pytest.mark.parametrize("distortion", [(), (0.08, -0.15, 0.001, -0.002, 0.0)])
def test_read_file_pixels_with_depth(tmp_path, distortion):
    d = synthetic_nine_points(rng=6, **EXACT)
    K = Intrinsics(600.0, 600.0, 319.5, 239.5, 640, 480, distortion)
    P = d.points_camera_true
    uv = cv2.projectPoints(
        P, np.zeros(3), np.zeros(3), K.K, np.array(distortion) if distortion else None
    )[0][:, 0]
    points = [
        {"name": n, "base": (1e3 * b).tolist(), "pixel": p.tolist(), "depth_m": float(z)}
        for n, b, p, z in zip(d.names, d.points_base, uv, P[:, 2], strict=True)
    ]
    obs = {"T_base_gripper": (d.T_base_gripper_obs * [1, 1, 1, 1e3]).tolist()}
    obs["T_base_gripper"][3] = [0, 0, 0, 1]
    path = _write(
        tmp_path / "nine.yaml", {"units": "mm", "observation_pose": obs, "points": points}
    )
    data = read_nine_point_file(path, intrinsics=K)
    np.testing.assert_allclose(data.points_camera, P, atol=1e-6)
    np.testing.assert_allclose(data.points_base, d.points_base, atol=1e-12)
    r = data.solve()
    np.testing.assert_allclose(r.T_gripper_camera, d.T_gripper_camera_true, atol=1e-5)


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (lambda doc: doc["points"][0].pop("camera"), "must give exactly one of 'camera'"),
        (lambda doc: doc["points"][0].update(pixel=[1, 2]), "must give exactly one of 'camera'"),
        (lambda doc: doc["points"][1].update(name="p1"), "points[1] 'p1': duplicate name 'p1'"),
        (lambda doc: doc["points"][0].update(colour="red"), "unknown field 'colour'"),
        (lambda doc: doc.pop("observation_pose"), "missing field 'observation_pose'"),
        (lambda doc: doc.update(units="cm"), "units 'cm' is not supported"),
        (lambda doc: doc["points"][2].update(base=[0.1, 0.2]), "points[2] 'p3' base must hold 3"),
        (
            lambda doc: doc["points"][3].pop("camera") and doc["points"][3].update(pixel=[3, 4]),
            "points[3] 'p4' gives a pixel; pass the camera intrinsics",
        ),
    ],
)
def test_read_file_bad_content(tmp_path, change, expected):
    d = synthetic_nine_points(rng=7)
    doc = {
        "observation_pose": _pose_record(d.T_base_gripper_obs),
        "points": [
            {"name": n, "base": b.tolist(), "camera": c.tolist()}
            for n, b, c in zip(d.names, d.points_base, d.points_camera, strict=True)
        ],
    }
    change(doc)
    path = _write(tmp_path / "nine.yaml", doc)
    with pytest.raises(CalibrationError) as err:
        read_nine_point_file(path)
    assert expected in str(err.value)
    assert str(path) in str(err.value)
