"""The 9-point hand-eye method of seed 002 §2.3: touched points seen by the RGB-D camera.

Seed 002 §2.3: "Hand-eye calibration is performed with the relatively simple 9-point method
[38,39]". The section gives no procedure; the classic nine-point calibrations it cites pair points
known in the robot frame with the same points seen by the camera. With an RGB-D camera each
observation is a 3D point, so pickpoint reads the method as (docs/hand-eye.md, "The nine-point
method"; docs/decisions.md):

1. park the arm at one observation pose ``T_base_gripper_obs`` from which the camera sees the
   work area (e.g. the board on the ground or the AGV platform) and record the camera's view;
2. touch N >= 9 marked points (a 3x3 grid spread over the view) with the calibrated tool tip and
   record each ``p_base`` (metres, robot base frame);
3. read the same points in the RGB-D image, as camera-frame ``p_camera`` (metres), directly or as
   pixel ``(u, v)`` plus depth back-projected with the intrinsics;
4. fit ``T_base_camera`` with ``p_base = T_base_camera p_camera`` (Kabsch, no scale:
   :func:`fit_rigid`), and ``T_gripper_camera = T_base_gripper_obs^-1 T_base_camera``.

Three non-collinear points determine the fit; fewer than 9 are accepted with a warning in the
result, since the method's name and accuracy rest on 9 spread points. ``T_base_camera`` at the
observation pose is measured directly (no robot pose error enters it); ``T_gripper_camera``
carries the observation pose's error as well.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from pickpoint.errors import CalibrationError, ShapeError
from pickpoint.rgbd._parse import as_numbers, short
from pickpoint.rgbd.camera import Intrinsics
from pickpoint.rgbd.transforms import MAX_TRANSLATION_M, check_rigid_transform
from pickpoint.robot.calibration.hand_eye import HandEyeResult, PointResidual
from pickpoint.robot.calibration.poses import pose_from_record

__all__ = [
    "MIN_POINTS",
    "RECOMMENDED_POINTS",
    "NinePointData",
    "fit_rigid",
    "nine_point_from_file",
    "nine_point_hand_eye",
    "read_nine_point_file",
]

#: Fewest points :func:`fit_rigid` accepts (three non-collinear points fix a rigid motion).
MIN_POINTS = 3
#: Points the method asks for (seed 002 §2.3's "9-point method"); fewer gives a warning.
RECOMMENDED_POINTS = 9
#: Points whose RMS spread is below this (m) count as coincident.
MIN_SPREAD_M = 1e-3
#: Points whose spread across their best-fit line is below this fraction of the spread along it
#: count as collinear (the rotation about the line would be undetermined).
MIN_OFF_LINE_RATIO = 0.02
#: A fit RMS above this (mm) gets a warning: a point mis-ordered, mis-touched or misread.
WARN_RMS_MM = 5.0
_TOP_KEYS = ("units", "observation_pose", "points", "description")
_UNITS = {"m": 1.0, "mm": 1e-3}
#: Under ``units: mm``, a farthest touched point below this (mm) means metres were written.
_MIN_MM = 10.0


def _points(value: Any, what: str) -> np.ndarray:
    P = np.asarray(value, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ShapeError(f"{what} must have shape (n, 3), got {P.shape}")
    if not np.all(np.isfinite(P)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(P), axis=1))[0])
        raise CalibrationError(f"{what}: point {bad} is {P[bad].tolist()}, expected finite metres")
    return P


def _check_spread(P: np.ndarray, what: str) -> None:
    if len(P) < MIN_POINTS:
        raise CalibrationError(
            f"{what}: {len(P)} points; a rigid fit needs at least {MIN_POINTS} non-collinear "
            f"points (the nine-point method uses {RECOMMENDED_POINTS})"
        )
    s = np.linalg.svd(P - P.mean(axis=0), compute_uv=False) / math.sqrt(len(P))
    if s[0] < MIN_SPREAD_M:
        raise CalibrationError(
            f"{what}: the points coincide (RMS spread {1e3 * s[0]:.2f} mm < "
            f"{1e3 * MIN_SPREAD_M:g} mm); spread them over the work area"
        )
    if s[1] < max(MIN_OFF_LINE_RATIO * s[0], MIN_SPREAD_M):
        raise CalibrationError(
            f"{what}: the points are collinear (spread across their line {1e3 * s[1]:.2f} mm vs "
            f"{1e3 * s[0]:.1f} mm along it), so the rotation about that line is undetermined; "
            "use points that span a plane, e.g. a 3x3 grid"
        )


def fit_rigid(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, float]:
    """Least-squares rigid motion (no scale) taking ``src`` onto ``dst`` (Kabsch / Umeyama).

    Centres both sets (weighted), finds the rotation with
    ``scipy.spatial.transform.Rotation.align_vectors`` and the translation from the centroids.

    Args:
        src: (n, 3) points in frame ``src``, metres.
        dst: (n, 3) the same points in frame ``dst``, metres.
        weights: (n,) non-negative weights (default: all 1).

    Returns:
        ``(T_dst_src, rms_m)``: the (4, 4) transform and the RMS of ``|T src_i - dst_i|``
        (unweighted), metres.

    Raises:
        ShapeError: shapes differ or are not (n, 3).
        CalibrationError: fewer than 3 points, NaN, coincident or collinear points, bad weights.

    Example:
        >>> src = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]])
        >>> T, rms = fit_rigid(src, src + [0.1, 0, 0])
        >>> T[:3, 3].round(9).tolist(), round(rms, 9)
        ([0.1, 0.0, 0.0], 0.0)
    """
    a, b = _points(src, "source points"), _points(dst, "destination points")
    if a.shape != b.shape:
        raise ShapeError(f"source points {a.shape} and destination points {b.shape} differ")
    _check_spread(a, "source points")
    _check_spread(b, "destination points")
    w = np.ones(len(a)) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape != (len(a),) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
        raise CalibrationError(
            f"weights must be {len(a)} finite non-negative numbers, not all zero; got {short(w)}"
        )
    ca, cb = w @ a / w.sum(), w @ b / w.sum()
    rot, _ = Rotation.align_vectors(b - cb, a - ca, weights=w)
    T = np.eye(4)
    T[:3, :3] = rot.as_matrix()
    T[:3, 3] = cb - T[:3, :3] @ ca
    residual = a @ T[:3, :3].T + T[:3, 3] - b
    return T, float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))


def nine_point_hand_eye(
    points_base: np.ndarray,
    points_camera: np.ndarray,
    T_base_gripper_obs: np.ndarray,
    names: Sequence[str] | None = None,
) -> HandEyeResult:
    """Seed 002 §2.3's 9-point method: ``T_gripper_camera`` from touched and seen points.

    Args:
        points_base: (n, 3) points touched by the tool tip, robot base frame, metres.
        points_camera: (n, 3) the same points in the camera optical frame at the observation
            pose, metres (z > 0).
        T_base_gripper_obs: (4, 4) robot pose at which the camera saw the points.
        names: n point names for the report (default ``p1`` ... ``pn``).

    Returns:
        :class:`~pickpoint.robot.calibration.hand_eye.HandEyeResult` with ``method =
        "nine_point"``, ``T_base_gripper_obs`` (so ``result.T_base_camera()`` is the fitted camera
        pose), ``per_point`` residuals and ``translation_rms_mm`` their RMS; ``warnings`` says
        when fewer than 9 points were given or the fit is poor.

    Raises:
        CalibrationError: fewer than 3 points, collinear or coincident points, NaN, a point
            behind the camera or beyond 5 m (millimetres?), a pose that is not rigid.
    """
    Pb = _points(points_base, "points_base")
    Pc = _points(points_camera, "points_camera")
    if len(Pb) != len(Pc):
        raise CalibrationError(
            f"{len(Pb)} touched points (points_base) but {len(Pc)} camera points; each touched "
            "point needs its camera observation"
        )
    labels = [str(n) for n in names] if names is not None else [f"p{i + 1}" for i in range(len(Pb))]
    if len(labels) != len(Pb):
        raise CalibrationError(f"{len(labels)} names for {len(Pb)} points")
    _check_spread(Pb, "points_base (touched)")
    _check_spread(Pc, "points_camera (seen)")
    for what, P in (("points_base", Pb), ("points_camera", Pc)):
        far = np.linalg.norm(P, axis=1)
        if far.max() > MAX_TRANSLATION_M:
            k = int(np.argmax(far))
            raise CalibrationError(
                f"{what}: point {labels[k]!r} is {far[k]:.1f} m away (> {MAX_TRANSLATION_M:g} m): "
                "millimetres given where metres are expected? convert, or declare units: mm in "
                "the nine-point file"
            )
    behind = np.flatnonzero(Pc[:, 2] <= 0)
    if behind.size:
        k = int(behind[0])
        raise CalibrationError(
            f"points_camera: point {labels[k]!r} has z = {Pc[k, 2]:.3f} m, behind the camera; "
            "expected the camera optical frame (x right, y down, z forward)"
        )
    G = check_rigid_transform(T_base_gripper_obs, "nine-point observation pose T_base_gripper")
    T_base_camera, rms = fit_rigid(Pc, Pb)
    X = check_rigid_transform(np.linalg.inv(G) @ T_base_camera, "nine-point T_gripper_camera")
    err = 1e3 * np.linalg.norm(Pc @ T_base_camera[:3, :3].T + T_base_camera[:3, 3] - Pb, axis=1)
    warnings = []
    if len(Pb) < RECOMMENDED_POINTS:
        warnings.append(
            f"only {len(Pb)} points: seed 002 §2.3's method uses {RECOMMENDED_POINTS}, spread "
            "over the camera's view; fewer points give a less accurate fit"
        )
    if 1e3 * rms > WARN_RMS_MM:
        worst = int(np.argmax(err))
        warnings.append(
            f"fit RMS {1e3 * rms:.1f} mm > {WARN_RMS_MM:g} mm (worst point {labels[worst]!r}, "
            f"{err[worst]:.1f} mm): are the points paired in the same order?"
        )
    return HandEyeResult(
        T_gripper_camera=X,
        method="nine_point",
        T_base_gripper_obs=G,
        per_point=[PointResidual(n, float(e)) for n, e in zip(labels, err, strict=True)],
        translation_rms_mm=1e3 * rms,
        warnings=warnings,
    )


@dataclass(frozen=True)
class NinePointData:
    """The content of a nine-point file: names, (n, 3) points in base and camera, the pose."""

    names: list[str]
    points_base: np.ndarray
    points_camera: np.ndarray
    T_base_gripper_obs: np.ndarray

    def solve(self) -> HandEyeResult:
        """:func:`nine_point_hand_eye` on this data."""
        return nine_point_hand_eye(
            self.points_base, self.points_camera, self.T_base_gripper_obs, self.names
        )


def _pixel_to_camera(uv: np.ndarray, depth_m: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """(n, 3) camera points from pixels and depths along the optical axis (undistorted first)."""
    import cv2

    if intrinsics.distortion:
        xy = cv2.undistortPoints(
            uv.reshape(-1, 1, 2), intrinsics.K, np.asarray(intrinsics.distortion)
        ).reshape(-1, 2)
    else:
        xy = (uv - [intrinsics.cx, intrinsics.cy]) / [intrinsics.fx, intrinsics.fy]
    return np.column_stack([xy * depth_m[:, None], depth_m])


def read_nine_point_file(path: str | Path, intrinsics: Intrinsics | None = None) -> NinePointData:
    """Read a nine-point file (YAML, or JSON for ``.json``; docs/hand-eye.md).

    Layout::

        units: m                  # optional: m (default) or mm, for base, camera and the pose
        observation_pose:         # T_base_gripper when the camera saw the points: the fields
          x: 0.45                 # of a poses-file record without name (x, y, z and qx..qw or
          y: 0.0                  # rx, ry, rz), or {T_base_gripper: 4x4}
          z: 0.62
          qx: 1.0
          qy: 0.0
          qz: 0.0
          qw: 0.0
        points:
          - {name: p1, base: [0.40, -0.10, -0.05], camera: [-0.10, 0.08, 0.66]}
          - {name: p2, base: [0.40, 0.00, -0.05], pixel: [412.3, 251.0], depth_m: 0.663}

    ``depth_m`` is always metres, along the optical axis; ``pixel`` points need ``intrinsics``
    (distortion, when present, is undone with ``cv2.undistortPoints``).

    Raises:
        FileFormatError: missing, unreadable, not valid YAML/JSON.
        CalibrationError: unknown or missing fields, bad numbers, both or neither of
            ``camera`` and ``pixel``, pixels without intrinsics, duplicate names, bad units.
    """
    from pickpoint.files import read_structured_file

    data = read_structured_file(path, "nine-point file")
    if not isinstance(data, dict):
        raise CalibrationError(
            f"{path}: expected a mapping with observation_pose and points, got {short(data)}"
        )
    unknown = [k for k in data if k not in _TOP_KEYS]
    if unknown:
        raise CalibrationError(
            f"{path}: unknown field {unknown[0]!r}; expected {', '.join(_TOP_KEYS)}"
        )
    units = str(data.get("units", "m")).strip().lower()
    if units not in _UNITS:
        raise CalibrationError(f"{path}: units {data.get('units')!r} is not supported; use m or mm")
    for key in ("observation_pose", "points"):
        if data.get(key) is None:
            raise CalibrationError(f"{path}: missing field {key!r}")
    G = pose_from_record(data["observation_pose"], f"{path}: observation_pose", units)
    points = data["points"]
    if not isinstance(points, list) or not points:
        raise CalibrationError(f"{path}: 'points' must be a non-empty list, got {short(points)}")
    names: list[str] = []
    base, camera = [], []
    scale = _UNITS[units]
    for i, p in enumerate(points):
        where = f"{path}: points[{i}]"
        if not isinstance(p, dict):
            raise CalibrationError(f"{where} must be a mapping, got {short(p)}")
        bad = [k for k in p if k not in ("name", "base", "camera", "pixel", "depth_m")]
        if bad:
            raise CalibrationError(
                f"{where}: unknown field {bad[0]!r}; expected name, base and either camera or "
                "pixel with depth_m"
            )
        name = p.get("name", f"p{i + 1}")
        if not isinstance(name, str | int) or isinstance(name, bool) or not str(name).strip():
            raise CalibrationError(f"{where}: 'name' must be text (e.g. p1), got {short(name)}")
        name = str(name)
        where += f" {name!r}"
        if name in names:
            raise CalibrationError(f"{where}: duplicate name {name!r}")
        if "base" not in p:
            raise CalibrationError(f"{where} is missing field 'base' (the touched [x, y, z])")
        names.append(name)
        xyz = as_numbers(p["base"], f"{where} base", 3)
        base.append(_finite_point(xyz, f"{where} base", scale))
        if ("camera" in p) == ("pixel" in p):
            raise CalibrationError(
                f"{where} must give exactly one of 'camera' ([x, y, z]) and 'pixel' ([u, v] "
                "with depth_m)"
            )
        if "camera" in p:
            xyz = as_numbers(p["camera"], f"{where} camera", 3)
            camera.append(_finite_point(xyz, f"{where} camera", scale))
            continue
        if intrinsics is None:
            raise CalibrationError(
                f"{where} gives a pixel; pass the camera intrinsics to back-project it (--rig "
                "rig.yaml on the command line), or give camera: [x, y, z]"
            )
        if "depth_m" not in p:
            raise CalibrationError(f"{where} gives a pixel but no depth_m (metres)")
        uv = _finite_point(as_numbers(p["pixel"], f"{where} pixel", 2), f"{where} pixel", 1.0)
        W, H = intrinsics.size
        if not (-0.5 <= uv[0] <= W - 0.5 and -0.5 <= uv[1] <= H - 0.5):
            raise CalibrationError(
                f"{where} pixel {uv.tolist()} is outside the {W}x{H} image of the intrinsics; "
                "expected [u, v] = [column, row] in pixels"
            )
        (d,) = as_numbers([p["depth_m"]], f"{where} depth_m", 1)
        if not d > 0 or not math.isfinite(d):
            raise CalibrationError(f"{where} depth_m is {d}, expected a positive distance (m)")
        if d > MAX_TRANSLATION_M:
            raise CalibrationError(
                f"{where} depth_m is {d:g}, more than {MAX_TRANSLATION_M:g} m: depth_m is always "
                "metres (units does not apply to it); millimetres given?"
            )
        camera.append(_pixel_to_camera(uv[None], np.array([d]), intrinsics)[0])
    longest = max(float(np.linalg.norm(b)) for b in base)
    if units == "mm" and 1e3 * longest < _MIN_MM:
        raise CalibrationError(
            f"{path}: units: mm is declared but the farthest touched point is {1e3 * longest:.3f} "
            "mm from the base: metres given where millimetres are declared? use units: m"
        )
    return NinePointData(names, np.array(base), np.array(camera), G)


def _finite_point(values: Sequence[float], where: str, scale: float = 1.0) -> np.ndarray:
    P = np.array(values, dtype=np.float64)
    if not np.all(np.isfinite(P)):
        raise CalibrationError(f"{where} is {P.tolist()}, expected finite numbers")
    return P * scale


def nine_point_from_file(path: str | Path, intrinsics: Intrinsics | None = None) -> HandEyeResult:
    """:func:`read_nine_point_file` then :func:`nine_point_hand_eye` (``pickpoint calibrate
    nine-point``); the result's ``save`` writes ``T_base_camera`` at the observation pose."""
    data = read_nine_point_file(path, intrinsics)
    try:
        return data.solve()
    except CalibrationError as exc:
        raise CalibrationError(f"{path}: {exc}") from None
