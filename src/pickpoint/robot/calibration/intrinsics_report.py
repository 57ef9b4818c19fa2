"""The intrinsics run over a folder, its coverage picture and its reports (docs/calibration.md).

:func:`run_intrinsics` reads a folder of board images, calibrates
(:func:`~.intrinsics.calibrate_intrinsics`, seed 002 §2.3) and writes ``rig.yaml``,
``camera_info.yaml``, ``report.json``, ``report.md``, ``views.csv`` and ``coverage.png``;
:func:`coverage_image` draws where in the image the board was seen. Both are also reachable
as ``pickpoint.robot.calibration.intrinsics.run_intrinsics`` / ``.coverage_image``.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import cv2
import numpy as np

from pickpoint.errors import FileFormatError
from pickpoint.robot.calibration.board import CircleBoard
from pickpoint.robot.calibration.intrinsics import (
    IntrinsicsCalibration,
    ViewReport,
    calibrate_intrinsics,
)

__all__ = [
    "IMAGE_SUFFIXES",
    "assess",
    "coverage_image",
    "read_images",
    "report_markdown",
    "run_intrinsics",
    "write_reports",
]

#: Image files :func:`run_intrinsics` reads from a folder (case-insensitive).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")

_COEFFS = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tx", "ty")
_GRID = (8, 6)  # the coverage cells, as in IntrinsicsCalibration.coverage


def assess(calib: IntrinsicsCalibration) -> None:
    """Fill ``calib.coverage`` (8 x 6 cells with a centre of a used view) and ``warnings``.

    Warnings: coverage under 75 %, a focal length standard deviation over 0.5 %, views not used.
    """
    w, h = calib.image_size
    cells = np.zeros(_GRID[::-1], bool)
    for v in calib.used_views:
        col = np.clip((v.centres[:, 0] * _GRID[0] / w).astype(int), 0, _GRID[0] - 1)
        cells[np.clip((v.centres[:, 1] * _GRID[1] / h).astype(int), 0, _GRID[1] - 1), col] = True
    calib.coverage = float(cells.mean())
    if calib.coverage < 0.75:
        calib.warnings.append(
            f"the board was seen in {calib.coverage:.0%} of the image's 8x6 cells; add views with "
            "the board near the edges and corners (distortion is extrapolated there)"
        )
    intr = calib.intrinsics
    rel = max(calib.std["fx"] / intr.fx, calib.std["fy"] / intr.fy)
    if rel > 0.005:
        calib.warnings.append(
            f"focal length uncertain ({rel:.2%} std); add views with more tilt and distance range"
        )
    if calib.rejected_views:
        calib.warnings.append(
            f"{len(calib.rejected_views)} of {len(calib.views)} views not used (see the table)"
        )


def coverage_image(calib: IntrinsicsCalibration, size: tuple[int, int] | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB picture of where the board centres were seen.

    Each used view: its centres as dots and its convex hull, one colour per view; a rejected
    view: grey crosses and a grey hull; the 8 x 6 cells of :attr:`IntrinsicsCalibration.coverage`
    as light grey lines; a caption with the counts, the RMS and the coverage.

    Args:
        calib: the calibration.
        size: (width, height) of the picture; default the calibrated image size.
    """
    w, h = calib.image_size
    out_w, out_h = size if size is not None else (w, h)
    scale = np.array([out_w / w, out_h / h])
    img = np.full((out_h, out_w, 3), 255, np.uint8)
    for k in range(1, _GRID[0]):
        x = round(k * out_w / _GRID[0])
        cv2.line(img, (x, 0), (x, out_h - 1), (225, 225, 225), 1)
    for k in range(1, _GRID[1]):
        y = round(k * out_h / _GRID[1])
        cv2.line(img, (0, y), (out_w - 1, y), (225, 225, 225), 1)
    used = calib.used_views
    grey = (150, 150, 150)
    for v in calib.views:
        if v.centres is None:
            continue
        pts = np.round(v.centres * scale).astype(np.int32)
        hull = cv2.convexHull(pts.reshape(-1, 1, 2))
        if v.used:
            hue = int(170 * used.index(v) / max(1, len(used)))
            hsv = np.array([[[hue, 230, 200]]], np.uint8)
            colour = tuple(int(c) for c in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0])
            cv2.polylines(img, [hull], True, colour, 1, cv2.LINE_AA)
            for x, y in pts:
                cv2.circle(img, (int(x), int(y)), 2, colour, -1, cv2.LINE_AA)
        else:
            cv2.polylines(img, [hull], True, grey, 1, cv2.LINE_AA)
            for x, y in pts:
                cv2.drawMarker(img, (int(x), int(y)), grey, cv2.MARKER_CROSS, 5, 1)
    n_missing = sum(v.centres is None for v in calib.views)
    caption = (
        f"{len(used)} used, {len(calib.views) - len(used) - n_missing} rejected, {n_missing} "
        f"not found; RMS {calib.rms_px:.3f} px; coverage {calib.coverage:.0%}"
    )
    cv2.putText(img, caption, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def _view_geometry(v: ViewReport) -> tuple[float, float]:
    """(distance to the board origin in m, tilt of the board normal from the optical axis in °)."""
    if v.T_camera_board is None:
        return (math.nan, math.nan)
    T = v.T_camera_board
    tilt = math.degrees(math.acos(min(1.0, abs(float(T[2, 2])))))
    return (float(np.linalg.norm(T[:3, 3])), tilt)


def _fmt(value: float | None, digits: int = 3) -> str:
    return "" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def report_markdown(calib: IntrinsicsCalibration, source: str = "") -> str:
    """The calibration as Markdown: camera, uncertainties, warnings, one row per view."""
    c, s, b = calib.intrinsics, calib.std, calib.board
    kind = "asymmetric" if b.asymmetric else "symmetric"
    lines = [
        "# Camera intrinsics (circle board, seed 002 §2.3)",
        "",
        f"Images: {source or 'given in memory'}; board {b.cols}x{b.rows} {kind}, spacing "
        f"{b.spacing_m * 1000:g} mm, diameter {b.diameter_m * 1000:g} mm.",
        f"Views used: {len(calib.used_views)} of {len(calib.views)}; reprojection RMS "
        f"{calib.rms_px:.3f} px (first pass {calib.first_rms_px:.3f} px); views above "
        f"{calib.max_view_rms_px:.2f} px are rejected; coverage {calib.coverage:.0%} of the "
        f"8x6 image cells.",
        "",
        "| parameter | value | std |",
        "|---|---|---|",
    ]
    for name in ("fx", "fy", "cx", "cy"):
        lines.append(f"| {name} (px) | {getattr(c, name):.3f} | {s[name]:.3f} |")
    for name, value in zip(_COEFFS, c.distortion, strict=False):
        lines.append(f"| {name} | {value:.5f} | {s.get(name, math.nan):.5f} |")
    lines += ["", f"Image size: {c.width}x{c.height} px.", ""]
    if calib.warnings:
        lines += ["Warnings:", ""] + [f"- {w}" for w in calib.warnings] + [""]
    lines += [
        "| view | used | reprojection RMS (px) | distance (m) | tilt (deg) | reason |",
        "|---|---|---|---|---|---|",
    ]
    for v in calib.views:
        dist, tilt = _view_geometry(v)
        lines.append(
            f"| {v.name} | {'yes' if v.used else 'no'} | {_fmt(v.rms_px)} | {_fmt(dist)} | "
            f"{_fmt(tilt, 1)} | {v.reason} |"
        )
    return "\n".join(lines) + "\n"


def write_reports(calib: IntrinsicsCalibration, out_dir: str | Path, source: str = "") -> Path:
    """Write ``report.json``, ``report.md`` and ``views.csv`` into ``out_dir`` (created)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = {"source": source, **calib.to_dict()}
    (out / "report.json").write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    (out / "report.md").write_text(report_markdown(calib, source), encoding="utf-8")
    with open(out / "views.csv", "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(["name", "used", "reason", "rms_px", "distance_m", "tilt_deg"])
        for v in calib.views:
            dist, tilt = _view_geometry(v)
            writer.writerow(
                [v.name, int(v.used), v.reason, _fmt(v.rms_px, 4), _fmt(dist, 4), _fmt(tilt, 2)]
            )
    return out


def read_images(images_dir: str | Path) -> list[tuple[str, np.ndarray]]:
    """``(file name, (H, W, 3) uint8 RGB)`` of every image in ``images_dir``, sorted by name.

    Reads ``.png/.jpg/.jpeg/.bmp`` (any case) with the bounded reader of docs/trust.md
    (:func:`pickpoint.rgbd.images.read_image`); OpenCV's BGR is converted to RGB.

    Raises:
        FileFormatError: the folder is missing or holds no image, or an image cannot be read
            (naming the file).
    """
    from pickpoint.rgbd.images import read_image

    folder = Path(images_dir)
    if not folder.is_dir():
        raise FileFormatError(f"{folder}: calibration image folder not found")
    paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not paths:
        raise FileFormatError(
            f"{folder}: no calibration images (expected {', '.join(IMAGE_SUFFIXES)} files)"
        )
    images = []
    for p in paths:
        bgr = read_image(p, cv2.IMREAD_COLOR, "calibration image")
        images.append((p.name, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)))
    return images


def run_intrinsics(
    images_dir: str | Path,
    board: CircleBoard,
    out_dir: str | Path,
    min_views: int = 10,
    max_view_rms_px: float = 1.0,
    camera_name: str = "pickpoint",
    flags: int = 0,
) -> IntrinsicsCalibration:
    """Calibrate the camera from the board images in ``images_dir``; write the results.

    Reads the images (:func:`read_images`), runs :func:`~.intrinsics.calibrate_intrinsics`
    and writes into ``out_dir`` (created): ``rig.yaml`` (pickpoint rig with identity
    ``T_color_depth``, read by ``CameraRig.load``), ``camera_info.yaml`` (ROS
    camera_calibration_parsers, read by ``CameraRig.load`` and ROS drivers), ``report.json``,
    ``report.md``, ``views.csv`` and ``coverage.png``.

    Args:
        images_dir: folder of board images of one camera at one resolution.
        board: the printed board (measured spacing, see docs/calibration.md).
        out_dir: output folder.
        min_views, max_view_rms_px, flags: see :func:`~.intrinsics.calibrate_intrinsics`.
        camera_name: ``camera_name`` of ``camera_info.yaml``.

    Raises:
        FileFormatError: see :func:`read_images`; CalibrationError: see
            :func:`~.intrinsics.calibrate_intrinsics`. Nothing is written when they raise.
    """
    from pickpoint.rgbd.camera import CameraRig
    from pickpoint.rgbd.camera_info_yaml import write_ros_camera_info

    images = read_images(images_dir)
    calib = calibrate_intrinsics(images, board, min_views, max_view_rms_px, flags)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    CameraRig.from_intrinsics(calib.intrinsics).save(out / "rig.yaml")
    write_ros_camera_info(out / "camera_info.yaml", calib.intrinsics, camera_name)
    write_reports(calib, out, source=str(images_dir))
    picture = cv2.cvtColor(coverage_image(calib), cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(out / "coverage.png"), picture):
        raise FileFormatError(f"{out / 'coverage.png'}: cannot write the coverage picture")
    return calib
