"""Eye-in-hand hand-eye calibration with OpenCV, and its residual report (seed 002 §2.3).

Seed 002 §2.3 mounts the RGB-D camera "on the cobot end arm in the eye-in-hand mode" and moves it
over a fixed board. With ``G_i = T_base_gripper`` (robot pose of view ``i``), ``C_i =
T_camera_board`` (board pose measured in image ``i``) and the unknown ``X = T_gripper_camera``, the
board stays put: ``G_i X C_i = T_base_board`` for every ``i``, i.e. ``A X = X B`` with ``A =
G_j^-1 G_i`` and ``B = C_j C_i^-1``. :func:`solve_hand_eye` hands this to
``cv2.calibrateHandEye`` (Tsai, Park, Horaud, Andreff or Daniilidis); the section's own 9-point
method lives in :mod:`pickpoint.robot.calibration.nine_point` and returns the same
:class:`HandEyeResult`.

OpenCV's names for the same quantities: ``R_gripper2base, t_gripper2base`` = ``G_i``,
``R_target2cam, t_target2cam`` = ``C_i``, and the result ``R_cam2gripper, t_cam2gripper`` = ``X``.

The residual report (docs/hand-eye.md, "Reading the residual report"): each view's own estimate
``G_i X C_i`` of the board pose against their mean (rotations averaged with ``Rotation.mean``),
the ``A X = X B`` residuals of all pairs of views, and :func:`reprojection_report` in pixels.
Units: metres and (4, 4) ``T_<to>_<from>`` transforms; residuals in degrees and millimetres.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from pickpoint.errors import CalibrationError, ConfigError, ShapeError
from pickpoint.rgbd.camera import Intrinsics
from pickpoint.robot.calibration.result import (
    HandEyeResult,
    PointResidual,
    T_base_camera,
    ViewResidual,
    _rms,
    _stack,
    compare_transforms,
)

__all__ = [
    "HAND_EYE_METHODS",
    "HandEyeResult",
    "MotionSummary",
    "PointResidual",
    "ViewResidual",
    "T_base_camera",
    "check_motion",
    "compare_transforms",
    "reprojection_report",
    "solve_hand_eye",
]

#: The solvers of ``cv2.calibrateHandEye``, by pickpoint's name.
HAND_EYE_METHODS = ("tsai", "park", "horaud", "andreff", "daniilidis")
_CV2_FLAGS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
#: Median |angle(A) - angle(B)| over pairs above which robot and camera motions cannot belong
#: together (the rotation angle of ``A`` equals that of ``B`` whatever ``X`` is).
MAX_ANGLE_MISMATCH_DEG = 2.0
#: Residuals above which the result carries a warning (docs/hand-eye.md).
WARN_MOTION_ROTATION_DEG = 1.0
WARN_MOTION_TRANSLATION_MM = 5.0
WARN_CAMERA_OFFSET_M = 0.5


class MotionSummary(NamedTuple):
    """What :func:`check_motion` measured: pose count, largest relative rotation, axis spread."""

    n_poses: int
    max_rotation_deg: float
    axis_spread_deg: float


def _relative(G: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pair indices (i, j), i < j, and the relative motions ``G_j^-1 G_i`` of all pairs."""
    i, j = np.triu_indices(len(G), k=1)
    return i, j, np.linalg.inv(G[j]) @ G[i]


def check_motion(
    T_base_gripper: np.ndarray,
    min_pairs: int = 3,
    min_rotation_deg: float = 5.0,
    min_axis_angle_deg: float = 10.0,
) -> MotionSummary:
    """Refuse robot motions from which no hand-eye transform can be solved.

    ``A X = X B`` fixes ``X`` only when the relative motions ``A = G_j^-1 G_i`` rotate about at
    least two non-parallel axes; pure translations leave the rotation free, one axis leaves the
    translation along it free.

    Args:
        T_base_gripper: (n, 4, 4) robot poses.
        min_pairs: fewest (image, pose) pairs accepted (OpenCV needs 3).
        min_rotation_deg: relative rotations smaller than this count as none.
        min_axis_angle_deg: rotation axes closer than this (either sign) count as parallel.

    Raises:
        CalibrationError: too few poses, only translations, or all axes parallel.
    """
    G = np.asarray(T_base_gripper, dtype=np.float64).reshape(-1, 4, 4)
    if len(G) < min_pairs:
        raise CalibrationError(
            f"hand-eye calibration needs at least {min_pairs} poses, got {len(G)}; record 15 or "
            "more with rotations about different axes (docs/hand-eye.md)"
        )
    _, _, A = _relative(G)
    rotvecs = Rotation.from_matrix(A[:, :3, :3]).as_rotvec()
    angles = np.degrees(np.linalg.norm(rotvecs, axis=1))
    big = angles >= min_rotation_deg
    if not np.any(big):
        raise CalibrationError(
            f"the gripper only translated (largest relative rotation {angles.max():.2f}° < "
            f"{min_rotation_deg:g}°); hand-eye needs rotations about at least two non-parallel axes"
        )
    axes = rotvecs[big] / np.linalg.norm(rotvecs[big], axis=1, keepdims=True)
    ref = axes[np.argmax(angles[big])]
    spread = float(np.degrees(np.arccos(np.clip(np.abs(axes @ ref), 0.0, 1.0))).max())
    if spread < min_axis_angle_deg:
        raise CalibrationError(
            f"all relative rotations of the gripper are about one axis (within {spread:.2f}° of "
            f"{np.round(ref, 3).tolist()} in the gripper frame, < {min_axis_angle_deg:g}°); "
            "hand-eye needs rotations about at least two non-parallel axes"
        )
    return MotionSummary(len(G), float(angles.max()), spread)


def solve_hand_eye(
    T_base_gripper: np.ndarray | Sequence[np.ndarray],
    T_camera_board: np.ndarray | Sequence[np.ndarray],
    method: str = "tsai",
    names: Sequence[str] | None = None,
    min_rotation_deg: float = 5.0,
    min_axis_angle_deg: float = 10.0,
) -> HandEyeResult:
    """Solve the eye-in-hand ``T_gripper_camera`` from robot poses and board poses.

    Args:
        T_base_gripper: (n, 4, 4) gripper poses in the base as the robot reports them, metres.
        T_camera_board: (n, 4, 4) board poses in the camera, e.g. from ``cv2.solvePnP``.
        method: one of :data:`HAND_EYE_METHODS` (case-insensitive).
        names: n view names for the messages and the report (default ``"0"``, ``"1"``, ...).
        min_rotation_deg, min_axis_angle_deg: degeneracy thresholds of :func:`check_motion`.

    Returns:
        :class:`HandEyeResult` with the residual report.

    Raises:
        ConfigError: unknown ``method`` (the message lists the choices).
        CalibrationError: counts differ, a pose is not a rigid motion in metres (the message
            names it), degenerate motion, or robot and camera motions that cannot belong
            together (images and poses paired in a different order).

    Example:
        >>> from pickpoint.robot.calibration.synthetic_poses import synthetic_hand_eye_pairs
        >>> d = synthetic_hand_eye_pairs(15, rng=0, robot_noise_mm=0, robot_noise_deg=0)
        >>> r = solve_hand_eye(d.T_base_gripper, d.T_camera_board, "park")
        >>> bool(np.allclose(r.T_gripper_camera, d.T_gripper_camera_true, atol=1e-6))
        True
    """
    key = str(method).lower()
    if key not in _CV2_FLAGS:
        raise ConfigError(
            f"unknown hand-eye method {method!r}; choose one of {', '.join(HAND_EYE_METHODS)}"
        )
    n_g, n_c = len(T_base_gripper), len(T_camera_board)
    if n_g != n_c:
        raise CalibrationError(
            f"{n_g} robot poses (T_base_gripper) but {n_c} board poses (T_camera_board); each "
            "image needs the robot pose it was taken at"
        )
    labels = [str(n) for n in names] if names is not None else [str(i) for i in range(n_g)]
    if len(labels) != n_g:
        raise CalibrationError(f"{len(labels)} names for {n_g} poses")
    G = _stack(T_base_gripper, "T_base_gripper", labels)
    C = _stack(T_camera_board, "T_camera_board", labels)
    check_motion(G, 3, min_rotation_deg, min_axis_angle_deg)
    i, j, A = _relative(G)
    B = C[j] @ np.linalg.inv(C[i])
    ang_a = np.degrees(Rotation.from_matrix(A[:, :3, :3]).magnitude())
    ang_b = np.degrees(Rotation.from_matrix(B[:, :3, :3]).magnitude())
    mismatch = float(np.median(np.abs(ang_a - ang_b)))
    if mismatch > MAX_ANGLE_MISMATCH_DEG:
        raise CalibrationError(
            f"robot and camera motions disagree: the median difference of their relative rotation "
            f"angles is {mismatch:.2f}° (> {MAX_ANGLE_MISMATCH_DEG:g}°, whatever the mount); are "
            "the images and poses paired in the same order, and are the rotations in radians?"
        )
    R, t = cv2.calibrateHandEye(
        G[:, :3, :3], G[:, :3, 3:], C[:, :3, :3], C[:, :3, 3:], method=_CV2_FLAGS[key]
    )
    X = np.eye(4)
    X[:3, :3] = np.asarray(R, dtype=np.float64)
    X[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(X)):
        raise CalibrationError(f"cv2.calibrateHandEye ({key}) returned no solution (NaN)")
    if np.linalg.det(X[:3, :3]) <= 0:  # no rotation fits: e.g. T_gripper_base given (inverse)
        raise CalibrationError(
            f"cv2.calibrateHandEye ({key}) found no rotation (its solution is a mirror): the robot "
            "and camera motions do not fit one rigid mount; are the poses T_base_gripper (the "
            "gripper in the base, not its inverse), and is the board fixed?"
        )
    X[:3, :3] = Rotation.from_matrix(X[:3, :3]).as_matrix()  # re-orthonormalise (Andreff)
    return _report(X, key, G, C, labels, A, B)


def _report(
    X: np.ndarray,
    method: str,
    G: np.ndarray,
    C: np.ndarray,
    names: list[str],
    A: np.ndarray,
    B: np.ndarray,
) -> HandEyeResult:
    """Residuals of a solved ``X``: board-pose consistency per view and ``A X = X B``."""
    boards = G @ X @ C
    W = np.eye(4)
    W[:3, :3] = Rotation.from_matrix(boards[:, :3, :3]).mean().as_matrix()
    W[:3, 3] = boards[:, :3, 3].mean(axis=0)
    rot, trans = compare_transforms(boards, np.broadcast_to(W, boards.shape))
    m_rot, m_trans = compare_transforms(A @ X, X @ B)
    warnings = []
    if _rms(m_rot) > WARN_MOTION_ROTATION_DEG or _rms(m_trans) > WARN_MOTION_TRANSLATION_MM:
        warnings.append(
            f"large AX=XB residuals ({_rms(m_rot):.2f}° / {_rms(m_trans):.1f} mm RMS): are the "
            "poses T_base_gripper (the gripper in the base, not its inverse), in metres, and is "
            "the board fixed?"
        )
    offset = float(np.linalg.norm(X[:3, 3]))
    if offset > WARN_CAMERA_OFFSET_M:
        warnings.append(
            f"the camera is {offset:.2f} m from the gripper frame, more than "
            f"{WARN_CAMERA_OFFSET_M:g} m: unusual for an eye-in-hand mount"
        )
    return HandEyeResult(
        T_gripper_camera=X,
        method=method,
        T_base_board=W,
        per_view=[
            ViewResidual(n, float(r), float(t)) for n, r, t in zip(names, rot, trans, strict=True)
        ],
        rotation_rms_deg=_rms(rot),
        translation_rms_mm=_rms(trans),
        motion_rotation_rms_deg=_rms(m_rot),
        motion_translation_rms_mm=_rms(m_trans),
        warnings=warnings,
    )


def reprojection_report(
    result: HandEyeResult,
    T_base_gripper: np.ndarray | Sequence[np.ndarray],
    centres_per_view: Sequence[np.ndarray],
    object_points: np.ndarray,
    intrinsics: Intrinsics,
    names: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Project the board through the calibrated chain and compare with the detections.

    Each view's board pose is predicted without its own image, from
    ``T_camera_board = X^-1 G_i^-1 T_base_board``, projected with ``cv2.projectPoints``
    (``intrinsics.K`` and ``intrinsics.distortion``) and compared with the detected centres.

    Args:
        result: an OpenCV-method :class:`HandEyeResult` (it carries ``T_base_board``).
        T_base_gripper: (n, 4, 4) robot poses of the views.
        centres_per_view: n arrays (N, 2) of detected circle centres, px.
        object_points: (N, 3) board points in the board frame, metres.
        intrinsics: the colour camera.
        names: view names (default: those of ``result.per_view``).

    Returns:
        JSON-safe ``{"rms_px": overall RMS, "max_px": largest error, "per_view": [{"name",
        "rms_px"}, ...]}``, pixels.
    """
    if result.T_base_board is None:
        raise CalibrationError(
            f"a {result.method} result has no board pose; reprojection needs the result of an "
            "OpenCV method"
        )
    if names is None:
        names = [v.name for v in result.per_view] or None
    G = _stack(T_base_gripper, "T_base_gripper", names)
    obj = np.asarray(object_points, dtype=np.float64)
    if obj.ndim != 2 or obj.shape[1] != 3:
        raise ShapeError(f"object_points must have shape (N, 3), got {obj.shape}")
    if len(centres_per_view) != len(G):
        raise CalibrationError(f"{len(centres_per_view)} views of centres for {len(G)} poses")
    labels = list(names) if names is not None else [str(k) for k in range(len(G))]
    X_inv = np.linalg.inv(result.T_gripper_camera)
    dist = np.asarray(intrinsics.distortion, dtype=np.float64) if intrinsics.distortion else None
    per_view, errors = [], []
    for name, g, uv in zip(labels, G, centres_per_view, strict=True):
        uv = np.asarray(uv, dtype=np.float64)
        if uv.shape != (len(obj), 2):
            raise ShapeError(
                f"view {name!r}: {uv.shape} centres for {len(obj)} board points; expected "
                f"({len(obj)}, 2)"
            )
        C = X_inv @ np.linalg.inv(g) @ result.T_base_board
        rvec = Rotation.from_matrix(C[:3, :3]).as_rotvec()
        pred, _ = cv2.projectPoints(obj, rvec, C[:3, 3], intrinsics.K, dist)
        err = np.linalg.norm(pred.reshape(-1, 2) - uv, axis=1)
        per_view.append({"name": name, "rms_px": _rms(err)})
        errors.append(err)
    allerr = np.concatenate(errors)
    return {"rms_px": _rms(allerr), "max_px": float(allerr.max()), "per_view": per_view}
