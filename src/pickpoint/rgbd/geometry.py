"""Pinhole geometry: back-projection, projection, transforms, organised clouds, box depth.

Pure, vectorised functions in the style of ``kornia.geometry.depth``. Units: pixels for image
coordinates (pixel centres at integers), metres for 3D points, millimetres for uint16 depth.
"""

from __future__ import annotations

import numpy as np

from pickpoint.errors import ShapeError
from pickpoint.rgbd.camera import Intrinsics

__all__ = [
    "back_project",
    "project",
    "transform_points",
    "point_cloud",
    "box_depth",
    "surface_depth",
]


def _points(arr: np.ndarray, dim: int, name: str) -> np.ndarray:
    a = np.asarray(arr, dtype=np.float64)
    if a.ndim == 1 and a.shape[0] == dim:
        a = a[None]
    if a.ndim != 2 or a.shape[1] != dim:
        raise ShapeError(f"{name} must have shape (N, {dim}), got {np.shape(arr)}")
    return a


def back_project(uv: np.ndarray, z: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Lift pixels with depth to camera-frame points.

    Args:
        uv: (N, 2) pixel coordinates (u right, v down).
        z: (N,) depth along the optical axis, metres.
        intrinsics: the camera the pixels belong to.

    Returns:
        (N, 3) float64 points ``(X, Y, Z)`` in the camera optical frame, metres.

    Example:
        >>> K = Intrinsics(500, 500, 320, 240, 640, 480)
        >>> back_project([[320, 240]], [0.5], K).tolist()
        [[0.0, 0.0, 0.5]]
    """
    uv = _points(uv, 2, "uv")
    z = np.asarray(z, dtype=np.float64).reshape(-1)
    if z.shape[0] != uv.shape[0]:
        raise ShapeError(f"z has {z.shape[0]} values for {uv.shape[0]} pixels")
    x = (uv[:, 0] - intrinsics.cx) * z / intrinsics.fx
    y = (uv[:, 1] - intrinsics.cy) * z / intrinsics.fy
    return np.stack([x, y, z], axis=1)


def project(xyz: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Project camera-frame points to pixels.

    Args:
        xyz: (N, 3) points in the camera optical frame, metres; Z must be > 0.

    Returns:
        (N, 2) float64 pixel coordinates. Points with Z <= 0 give NaN.
    """
    xyz = _points(xyz, 3, "xyz")
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(xyz[:, 2] > 0, xyz[:, 2], np.nan)
        u = intrinsics.fx * xyz[:, 0] / z + intrinsics.cx
        v = intrinsics.fy * xyz[:, 1] / z + intrinsics.cy
    return np.stack([u, v], axis=1)


def transform_points(T: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """Apply a 4x4 homogeneous transform ``T_<to>_<from>`` to (N, 3) points -> (N, 3)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ShapeError(f"transform must be 4x4, got {T.shape}")
    xyz = _points(xyz, 3, "xyz")
    return xyz @ T[:3, :3].T + T[:3, 3]


def point_cloud(depth_mm: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Organised point cloud of a depth image.

    Args:
        depth_mm: (H, W) uint16 depth in millimetres, 0 = no reading.
        intrinsics: intrinsics of the depth image (size must match).

    Returns:
        (H, W, 3) float32 camera-frame XYZ in metres; NaN where there is no reading.
    """
    depth_mm = np.asarray(depth_mm)
    if depth_mm.ndim != 2:
        raise ShapeError(f"depth must be (H, W), got shape {depth_mm.shape}")
    intrinsics.check_image(depth_mm.shape, "depth image")
    h, w = depth_mm.shape
    z = depth_mm.astype(np.float32) * np.float32(0.001)
    z[depth_mm == 0] = np.nan
    u = (np.arange(w, dtype=np.float32) - np.float32(intrinsics.cx)) / np.float32(intrinsics.fx)
    v = (np.arange(h, dtype=np.float32) - np.float32(intrinsics.cy)) / np.float32(intrinsics.fy)
    return np.stack([z * u[None, :], z * v[:, None], z], axis=-1)


def box_depth(
    depth_mm: np.ndarray,
    box_xyxy: np.ndarray,
    percentile: float = 50.0,
    near_mm: float | None = None,
    far_mm: float | None = None,
) -> float:
    """Robust depth of a box: a percentile of the CDF of its valid depths (seed 002 §2.2.4).

    Single pixel depths are volatile (holes, flying pixels, the leaf in front); seed 002 takes
    the depth at a percentile of the cumulative distribution of the box's depth values (its
    Fig. 7). The percentile is a parameter; 50 (the median) is our default because the paper
    gives no number.

    Args:
        depth_mm: (H, W) uint16 depth, millimetres, 0 = no reading.
        box_xyxy: (4,) box ``x0, y0, x1, y1`` in pixels (clipped to the image; x1/y1 exclusive
            after rounding outwards).
        percentile: in [0, 100].
        near_mm, far_mm: optional limits; readings outside are ignored.

    Returns:
        The depth in millimetres (float), or NaN when the box holds no valid reading.
    """
    depth_mm = np.asarray(depth_mm)
    if depth_mm.ndim != 2:
        raise ShapeError(f"depth must be (H, W), got shape {depth_mm.shape}")
    box = np.asarray(box_xyxy, dtype=np.float64).reshape(-1)
    if box.shape[0] != 4 or not np.all(np.isfinite(box)):
        raise ShapeError(f"box must be 4 finite numbers x0, y0, x1, y1, got {box_xyxy!r}")
    if not 0.0 <= percentile <= 100.0:
        raise ValueError(f"percentile must be in [0, 100], got {percentile}")
    h, w = depth_mm.shape
    x0, y0 = int(np.clip(np.floor(box[0]), 0, w)), int(np.clip(np.floor(box[1]), 0, h))
    x1, y1 = int(np.clip(np.ceil(box[2]), 0, w)), int(np.clip(np.ceil(box[3]), 0, h))
    vals = depth_mm[y0:y1, x0:x1].reshape(-1)
    keep = vals > 0
    if near_mm is not None:
        keep &= vals >= near_mm
    if far_mm is not None:
        keep &= vals <= far_mm
    vals = vals[keep]
    if vals.size == 0:
        return float("nan")
    return float(np.percentile(vals, percentile))


def surface_depth(
    depth_mm: np.ndarray,
    box_xyxy: np.ndarray,
    percentile: float = 10.0,
    margin_mm: float = 20.0,
) -> float:
    """Depth of the nearest surface in a box: the median of the valid depths within
    ``margin_mm`` of the box's ``percentile``-th depth.

    For a small window around a picking point on a thin stalk, seed 002 §2.2.4's plain
    percentile is either pulled to the background (high percentiles) or biased towards the
    camera by sensor noise (low percentiles: the 10th percentile of N(z, sigma) is z - 1.3
    sigma). Anchoring at a low percentile and taking the median of the surface found there
    removes both; on pickpoint's synthetic ToF depth it halves the depth error at the true
    point (docs/decisions.md).

    Returns:
        Millimetres (float), NaN when the box holds no valid reading.
    """
    anchor = box_depth(depth_mm, box_xyxy, percentile)
    if not np.isfinite(anchor):
        return anchor
    return box_depth(depth_mm, box_xyxy, 50.0, near_mm=1, far_mm=anchor + margin_mm)
