"""Camera intrinsics from views of the circle board (seed 002 §2.3), with OpenCV.

Seed 002 §2.3 obtains the intrinsics "with about 30 calibration images" of a plane board of
small circles. :func:`detect_board` finds the circles (``cv2.findCirclesGrid`` with the
:func:`blob_detector`); :func:`calibrate_intrinsics` fits pinhole + k1, k2, p1, p2, k3
(``cv2.calibrateCameraExtended``), rejects views above ``max_view_rms_px`` with the reason and
fits again; :func:`board_pose` is one view's ``T_camera_board`` (``cv2.solvePnP``) for hand-eye.
:func:`run_intrinsics` and :func:`coverage_image` (in :mod:`.intrinsics_report`, forwarded
here) run a folder and write its outputs (docs/calibration.md, "Intrinsics").
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from pickpoint.errors import CalibrationError, ConfigError, DTypeError, ShapeError
from pickpoint.rgbd.camera import Intrinsics
from pickpoint.rgbd.camera_info_yaml import write_ros_camera_info
from pickpoint.rgbd.transforms import check_rigid_transform
from pickpoint.robot.calibration.board import CircleBoard

__all__ = [
    "IntrinsicsCalibration",
    "ViewReport",
    "blob_detector",
    "board_pose",
    "calibrate_intrinsics",
    "detect_board",
    "write_ros_camera_info",
]
# coverage_image and run_intrinsics live in .intrinsics_report; __getattr__ below forwards them

#: Names of ``calibrateCameraExtended``'s intrinsic standard deviations, in its order.
_STD_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2")
_STD_NAMES += ("s3", "s4", "tx", "ty")


def blob_detector(
    min_area_px: float = 6.0,
    max_area_px: float = 20000.0,
    min_circularity: float = 0.75,
    min_convexity: float = 0.8,
    min_inertia_ratio: float = 0.15,
    thresholds: tuple[float, float, float] = (10.0, 230.0, 10.0),
    min_dist_px: float = 2.0,
) -> cv2.SimpleBlobDetector:
    """A ``cv2.SimpleBlobDetector`` for small dark circles on light paper.

    OpenCV's defaults (``minArea`` 25 px, ``minDistBetweenBlobs`` 10 px) lose the 7.5 mm
    circles of the default board at 0.6 m and 40° tilt (about 8 x 6 px, area ~ 35 px) and merge
    neighbours; these defaults keep them. Circularity, convexity and inertia (elongation) filters
    stay on, loose enough for a circle seen at 60° (an ellipse of axis ratio 0.5, inertia ratio
    0.25, circularity 0.84) and for the pixelated outline of a small blob. Clutter cut by the
    board's edge leaves small dark fragments beside the grid: with a minimum circularity of
    0.5 one took a circle's place in 6 of 360 synthetic views, with 0.75 in none of 480.

    Args:
        min_area_px, max_area_px: blob area range, pixels.
        min_circularity: ``4 pi area / perimeter^2`` lower bound.
        min_convexity: area / convex-hull area lower bound.
        min_inertia_ratio: minor / major second-moment ratio lower bound.
        thresholds: (min, max, step) of the binarisation thresholds, grey levels.
        min_dist_px: blobs of different thresholds closer than this are merged, pixels.
    """
    p = cv2.SimpleBlobDetector_Params()
    p.filterByColor, p.blobColor = True, 0  # dark on light
    p.filterByArea, p.minArea, p.maxArea = True, float(min_area_px), float(max_area_px)
    p.filterByCircularity, p.minCircularity = True, float(min_circularity)
    p.filterByConvexity, p.minConvexity = True, float(min_convexity)
    p.filterByInertia, p.minInertiaRatio = True, float(min_inertia_ratio)
    p.minThreshold, p.maxThreshold, p.thresholdStep = (float(t) for t in thresholds)
    p.minDistBetweenBlobs = float(min_dist_px)
    return cv2.SimpleBlobDetector_create(p)


def _check_image(image: Any, what: str = "image") -> None:
    """Raise unless ``image`` is an (H, W) grey or (H, W, 3) RGB uint8 array."""
    if not isinstance(image, np.ndarray):
        raise ShapeError(f"{what} must be a NumPy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise DTypeError(f"{what} must be uint8 (8-bit grey or RGB), got {image.dtype}")
    if not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
        raise ShapeError(f"{what} must be (H, W) grey or (H, W, 3) RGB, got shape {image.shape}")


def _grey(image: np.ndarray) -> np.ndarray:
    """(H, W) uint8 from an (H, W) grey or (H, W, 3) RGB uint8 image."""
    _check_image(image)
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)


def detect_board(
    image: np.ndarray, board: CircleBoard, detector: cv2.SimpleBlobDetector | None = None
) -> np.ndarray | None:
    """Centres of the board's circles in ``image``, or ``None`` when the grid is not found.

    Args:
        image: (H, W) grey or (H, W, 3) RGB, uint8.
        board: the board; its whole grid must be visible.
        detector: blob detector (default :func:`blob_detector`).

    ``cv2.findCirclesGrid`` is tried as it is first and, when it finds nothing, with
    ``CALIB_CB_CLUSTERING``: the plain grid search is the better one next to clutter, the
    clustering one under strong perspective: on 240 synthetic views tilted 30-60° the plain
    search missed 24 %, clustering alone about 3 %, the pair none (docs/calibration.md).

    Returns:
        (N, 2) float32 pixel centres (pixel centres at integer coordinates), N = rows * cols,
        in the order of :meth:`~.board.CircleBoard.object_points`; ``None`` when neither
        search finds the whole grid.

    Raises:
        ShapeError, DTypeError: not a grey or RGB uint8 image.
    """
    grey = _grey(image)
    det = blob_detector() if detector is None else detector
    for extra in (0, cv2.CALIB_CB_CLUSTERING):
        found, centres = cv2.findCirclesGrid(
            grey, board.pattern_size, flags=board.find_flags | extra, blobDetector=det
        )
        if found and centres is not None and len(centres) == board.n_points:
            return centres.reshape(-1, 2).astype(np.float32)
    return None


def board_pose(centres: np.ndarray, board: CircleBoard, intrinsics: Intrinsics) -> np.ndarray:
    """``T_camera_board`` (4, 4, metres) of one view, by ``cv2.solvePnP`` (iterative).

    Args:
        centres: (N, 2) detected centres (:func:`detect_board`), pixels.
        board: the board (object points, metres).
        intrinsics: the calibrated camera, distortion included.

    Raises:
        ShapeError: centres of the wrong shape. CalibrationError: solvePnP fails or gives no
            rigid transform within 5 m (:func:`~pickpoint.rgbd.transforms.check_rigid_transform`).
    """
    c = np.asarray(centres, dtype=np.float64)
    if c.shape != (board.n_points, 2) or not np.all(np.isfinite(c)):
        raise ShapeError(
            f"board centres must be ({board.n_points}, 2) finite pixels for a {board.cols}x"
            f"{board.rows} board, got shape {c.shape}"
        )
    ok, rvec, tvec = cv2.solvePnP(
        board.object_points().astype(np.float64),
        c,
        intrinsics.K,
        np.array(intrinsics.distortion, dtype=np.float64),
        flags=cv2.SOLVEPNP_ITERATIVE,
    )
    if not ok:
        raise CalibrationError("solvePnP found no board pose for these centres")
    return check_rigid_transform(_transform(rvec, tvec), "board pose T_camera_board")


def _transform(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, np.float64).reshape(3))[0]
    T[:3, 3] = np.asarray(tvec, np.float64).reshape(3)
    return T


@dataclass
class ViewReport:
    """One calibration image: used, or not, and why.

    Attributes:
        name: the image's name (file name in :func:`run_intrinsics`).
        used: True when the view is in the final calibration.
        reason: why not (``"board not found"``, ``"reprojection 2.31 px > 1.00 px"``); ``""``.
        rms_px: the view's reprojection RMS (final calibration when used, first when
            rejected), pixels; ``None`` when the board was not found.
        T_camera_board: (4, 4) board pose of the final calibration (metres), used views only.
        centres: (N, 2) float32 detected centres, pixels; ``None`` when not found.
    """

    name: str
    used: bool
    reason: str = ""
    rms_px: float | None = None
    T_camera_board: np.ndarray | None = None
    centres: np.ndarray | None = None

    def to_dict(self) -> dict[str, Any]:
        T = self.T_camera_board
        return {
            "name": self.name,
            "used": self.used,
            "reason": self.reason,
            "rms_px": self.rms_px,
            "T_camera_board": None if T is None else T.tolist(),
        }


@dataclass
class IntrinsicsCalibration:
    """Result of :func:`calibrate_intrinsics`.

    Attributes:
        intrinsics: the calibrated camera (distortion k1, k2, p1, p2, k3; OpenCV order).
        rms_px: reprojection RMS over all points of the used views, pixels.
        views: every image, in input order.
        image_size: (width, height), pixels.
        std: standard deviation of each intrinsic (``fx, fy, cx, cy`` in px, ``k1..k3``),
            from ``cv2.calibrateCameraExtended``.
        board: the board.
        first_rms_px: RMS of the first calibration, before rejection.
        max_view_rms_px: the rejection threshold used.
        coverage: fraction of the cells of an 8 x 6 grid over the image in which some used
            view put a board centre.
        warnings: things a user should look at (low coverage, uncertain focal length).
    """

    intrinsics: Intrinsics
    rms_px: float
    views: list[ViewReport]
    image_size: tuple[int, int]
    std: dict[str, float]
    board: CircleBoard
    first_rms_px: float
    max_view_rms_px: float
    coverage: float = 0.0
    warnings: list[str] = field(default_factory=list)

    @property
    def std_focal_px(self) -> tuple[float, float]:
        """(std fx, std fy), pixels."""
        return (self.std["fx"], self.std["fy"])

    @property
    def std_principal_px(self) -> tuple[float, float]:
        """(std cx, std cy), pixels."""
        return (self.std["cx"], self.std["cy"])

    @property
    def used_views(self) -> list[ViewReport]:
        return [v for v in self.views if v.used]

    @property
    def rejected_views(self) -> list[ViewReport]:
        return [v for v in self.views if not v.used]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (``report.json``)."""
        return {
            "intrinsics": self.intrinsics.to_dict(),
            "std": dict(self.std),
            "rms_px": self.rms_px,
            "first_rms_px": self.first_rms_px,
            "image_size": list(self.image_size),
            "max_view_rms_px": self.max_view_rms_px,
            "views_used": len(self.used_views),
            "views_total": len(self.views),
            "coverage": self.coverage,
            "warnings": list(self.warnings),
            "board": self.board.to_dict(),
            "views": [v.to_dict() for v in self.views],
            "rejected": {v.name: v.reason for v in self.rejected_views},
        }


def _names(items: Sequence[str], limit: int = 8) -> str:
    shown = ", ".join(items[:limit])
    return shown + (f" and {len(items) - limit} more" if len(items) > limit else "")


def _check_images(images: Sequence[tuple[str, np.ndarray]]) -> tuple[int, int]:
    """Common (width, height) of ``images``; raises naming the odd ones out."""
    if len(images) == 0:
        raise CalibrationError(
            "no calibration images given; seed 002 §2.3 calibrates with about 30 views"
        )
    sizes: dict[tuple[int, int], list[str]] = {}
    seen: set[str] = set()
    for item in images:
        if not (isinstance(item, tuple | list) and len(item) == 2):
            raise ConfigError(f"calibration images must be (name, image) pairs, got {item!r:.80}")
        name, img = item
        if name in seen:
            raise CalibrationError(f"two calibration images are named {name!r}; names must differ")
        seen.add(name)
        _check_image(img, f"calibration image {name!r}")
        sizes.setdefault((img.shape[1], img.shape[0]), []).append(str(name))
    if len(sizes) > 1:
        order = sorted(sizes.items(), key=lambda item: -len(item[1]))
        parts = [f"{w}x{h}: {_names(n)}" for (w, h), n in order]
        raise CalibrationError(
            "calibration images have different sizes (" + "; ".join(parts) + "); calibrate "
            "one camera resolution at a time"
        )
    return next(iter(sizes))


def _calibrate(obj: list, img: list, size: tuple[int, int], flags: int) -> tuple:
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    try:
        return cv2.calibrateCameraExtended(
            obj, img, size, None, None, flags=flags, criteria=criteria
        )
    except cv2.error as exc:
        detail = str(exc).strip().splitlines()[-1]
        raise CalibrationError(f"OpenCV calibrateCamera failed ({detail})") from None


def calibrate_intrinsics(
    images: Sequence[tuple[str, np.ndarray]],
    board: CircleBoard,
    min_views: int = 10,
    max_view_rms_px: float = 1.0,
    flags: int = 0,
    detector: cv2.SimpleBlobDetector | None = None,
) -> IntrinsicsCalibration:
    """Calibrate one camera from named views of ``board`` (seed 002 §2.3: about 30 views).

    The board is searched in every image (:func:`detect_board`). A first
    ``cv2.calibrateCameraExtended`` uses every view where it was found; views whose own
    reprojection RMS is above ``max_view_rms_px`` (a misdetection, motion blur, a bent board)
    are rejected with the reason and the camera is calibrated again without them.

    Args:
        images: ``(name, image)`` pairs; images (H, W) grey or (H, W, 3) RGB uint8, one size.
        board: the board seen in the images.
        min_views: fewest usable views accepted (>= 3).
        max_view_rms_px: per-view reprojection RMS above which a view is rejected, pixels.
        flags: ``cv2.CALIB_*`` flags passed to OpenCV (e.g. ``cv2.CALIB_FIX_K3``).
        detector: blob detector for :func:`detect_board`.

    Raises:
        CalibrationError: no images, images of different sizes (named), duplicate names, or
            fewer than ``min_views`` usable views (with the counts and the names left out).
    """
    if isinstance(min_views, bool) or not isinstance(min_views, int) or min_views < 3:
        raise ConfigError(f"min_views must be an integer >= 3, got {min_views!r}")
    if not (isinstance(max_view_rms_px, int | float) and max_view_rms_px > 0):
        raise ConfigError(f"max_view_rms_px must be a number > 0, got {max_view_rms_px!r}")
    size = _check_images(images)
    det = blob_detector() if detector is None else detector
    views = []
    for name, img in images:
        centres = detect_board(img, board, det)
        reason = "" if centres is not None else "board not found"
        views.append(ViewReport(str(name), centres is not None, reason, centres=centres))
    found = [v for v in views if v.used]
    what = f"{board.cols}x{board.rows} board"
    if len(found) < min_views:
        missing = [v.name for v in views if not v.used]
        hint = "take more views" if found else "do rows, cols, asymmetric match the printed board?"
        raise CalibrationError(
            f"the {what} was found in {len(found)} of {len(views)} images, at least {min_views} "
            f"are needed (not found in: {_names(missing) or 'none'}); {hint}"
        )
    obj = board.object_points()
    first = _calibrate([obj] * len(found), [v.centres for v in found], size, flags)
    per_view = np.asarray(first[7], float).reshape(-1)
    for v, e in zip(found, per_view, strict=True):
        v.rms_px = float(e)
        if e > max_view_rms_px:
            v.used, v.reason = False, f"reprojection {e:.2f} px > {max_view_rms_px:.2f} px"
    used = [v for v in found if v.used]
    if len(used) < min_views:
        bad = [f"{v.name} ({v.reason})" for v in found if not v.used]
        raise CalibrationError(
            f"only {len(used)} of {len(views)} images are usable ({len(found)} with the {what}, "
            f"{len(found) - len(used)} rejected: {_names(bad, 5)}), at least {min_views} are "
            "needed"
        )
    result = (
        first
        if len(used) == len(found)
        else _calibrate([obj] * len(used), [v.centres for v in used], size, flags)
    )
    rms, K, dist, rvecs, tvecs, std_in = result[:6]
    for v, e, r, t in zip(used, np.asarray(result[7]).reshape(-1), rvecs, tvecs, strict=True):
        v.rms_px = float(e)
        v.T_camera_board = check_rigid_transform(_transform(r, t), f"{v.name}: T_camera_board")
    d = tuple(float(x) for x in np.asarray(dist).reshape(-1))
    intr = Intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2], size[0], size[1], d)
    n = 4 + len(d)
    std = {k: float(s) for k, s in zip(_STD_NAMES[:n], np.ravel(std_in)[:n], strict=True)}
    calib = IntrinsicsCalibration(
        intr, float(rms), views, size, std, board, float(first[0]), float(max_view_rms_px)
    )
    _assess(calib)
    return calib


def _assess(calib: IntrinsicsCalibration) -> None:
    """Refuse a principal point outside the image; fill ``coverage`` and ``warnings``."""
    from pickpoint.robot.calibration.intrinsics_report import assess

    (w, h), intr = calib.image_size, calib.intrinsics
    if not (0 <= intr.cx < w and 0 <= intr.cy < h):
        raise CalibrationError(
            f"calibration put the principal point at ({intr.cx:.1f}, {intr.cy:.1f}), outside "
            f"the {w}x{h} image: the views do not constrain the camera (vary tilt and position)"
        )
    assess(calib)


def __getattr__(name: str) -> Any:
    """:func:`coverage_image` and :func:`run_intrinsics` live in :mod:`.intrinsics_report`."""
    if name in ("coverage_image", "run_intrinsics", "IMAGE_SUFFIXES"):
        from pickpoint.robot.calibration import intrinsics_report

        return getattr(intrinsics_report, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
