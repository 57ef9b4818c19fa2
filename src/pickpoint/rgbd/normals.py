"""Surface normals by integral-image smoothing and the normal-angle image (seed 002 §2.2.3).

Steps, with the paper's equation numbers:

1. integral images of Z and of the valid-pixel mask (Eq. 5, ``cv2.integral``);
2. the mean depth of a (2 r_s + 1)^2 box around every pixel from four look-ups (Eq. 7), taken
   over valid pixels only so that holes do not pull the mean to zero; ``r_s = r - 1`` as in
   Eq. 6;
3. horizontal and vertical tangents as half the difference of the points ``r`` pixels to either
   side (Eq. 6) and the normal as their cross product (Eq. 8).

Where we differ from the text, deliberately: Eq. 6 takes X and Y from the raw cloud and only Z
from the smoothed image, and mixes offsets (``m +/- 1`` for Z, ``m +/- r`` for X, Y). We
back-project X and Y from the smoothed Z and use ``+/- r`` for all three components, so the
tangent is that of one consistent smoothed surface; on a plane both give the same normal, on
noisy ToF depth ours is steadier. Normals are oriented towards the camera (n_z < 0).

Eq. 9 is garbled in the source (its P_theta depends on theta). We take theta as the angle
between the normal and the optical axis, ``theta = arccos(|n_z|)`` in [0, pi/2], and encode it
in 8 bits as ``1 + round(254 * theta / (pi / 2))`` so that 0 stays free for "no normal"
(invalid depth, image border, depth discontinuity), matching the depth encoding.
"""

from __future__ import annotations

import cv2
import numpy as np

from pickpoint.errors import ConfigError, ShapeError
from pickpoint.rgbd.camera import Intrinsics

__all__ = ["box_mean", "normals_from_depth", "normal_angle", "normal_angle_image"]


def box_mean(values: np.ndarray, valid: np.ndarray, radius: int) -> np.ndarray:
    """Mean of ``values`` over valid pixels in a (2 radius + 1)^2 box, by integral images.

    Boxes are clipped at the image border. Each box sum is four look-ups in the integral image
    (seed 002 Eq. 7); the look-ups are whole-array slices of the edge-padded integral image, so
    the cost is O(H W) whatever the radius.

    Returns:
        (H, W) float64, NaN where the box holds no valid pixel.
    """
    h, w = values.shape
    r = int(radius)
    pad = ((r, r + 1), (r, r + 1))
    ii_v = np.pad(cv2.integral(np.where(valid, values, 0.0).astype(np.float64)), pad, "edge")
    ii_c = np.pad(cv2.integral(valid.astype(np.uint8), sdepth=cv2.CV_32S), pad, "edge")
    k = 2 * r + 1  # padded index p maps to integral index clip(p - r, 0, H)

    def window(ii: np.ndarray) -> np.ndarray:
        return ii[k : k + h, k : k + w] - ii[:h, k : k + w] - ii[k : k + h, :w] + ii[:h, :w]

    count = window(ii_c)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, window(ii_v) / count, np.nan)


def normals_from_depth(
    depth_mm: np.ndarray,
    intrinsics: Intrinsics,
    radius: int = 4,
    max_depth_change: float | None = 0.1,
) -> np.ndarray:
    """Per-pixel unit normals of an organised depth image (seed 002 Eqs. 5-8).

    Args:
        depth_mm: (H, W) uint16 millimetres, 0 = no reading.
        intrinsics: intrinsics of the depth image (size must match).
        radius: ``r`` of Eq. 6 in pixels (>= 1); smoothing radius is ``r - 1``.
        max_depth_change: a tangent whose smoothed-depth change across its 2 r span exceeds
            this fraction of the depth is taken to cross an object boundary and gives no normal
            (a leaf 10 cm in front of a fruit at 50 cm: 0.2); ``None`` disables.

    Accuracy: depth quantised to 1 mm makes a staircase of a tilted plane; at 0.6 m and
    f = 600 px the angle error over a plane is < 1 deg for ``radius >= 10`` and about 2 deg at
    ``radius = 6`` (``tests/rgbd/test_normals.py``). The default 4 suits cherry tomatoes
    (10-15 mm radius, 10-30 px at working distance); raise it for large flat objects.

    Returns:
        (H, W, 3) float32 unit normals in the camera optical frame, facing the camera;
        NaN where undefined (no reading, within ``radius`` of the border, discontinuity).
    """
    depth_mm = np.asarray(depth_mm)
    if depth_mm.ndim != 2:
        raise ShapeError(f"depth must be (H, W), got shape {depth_mm.shape}")
    intrinsics.check_image(depth_mm.shape, "depth image")
    if radius < 1:
        raise ConfigError(f"normal radius must be >= 1 pixel, got {radius}")
    h, w = depth_mm.shape
    valid = depth_mm > 0
    z = box_mean(depth_mm.astype(np.float64) * 1e-3, valid, radius - 1)
    z[~valid] = np.nan
    z = z.astype(np.float32)
    u = (np.arange(w, dtype=np.float32) - np.float32(intrinsics.cx)) / np.float32(intrinsics.fx)
    v = (np.arange(h, dtype=np.float32) - np.float32(intrinsics.cy)) / np.float32(intrinsics.fy)
    pts = np.stack([z * u[None, :], z * v[:, None], z], axis=-1)

    r = radius
    t_h = np.full_like(pts, np.nan)
    t_v = np.full_like(pts, np.nan)
    t_h[:, r:-r] = 0.5 * (pts[:, 2 * r :] - pts[:, : -2 * r])
    t_v[r:-r, :] = 0.5 * (pts[2 * r :, :] - pts[: -2 * r, :])
    a, b = t_v, t_h  # n = t_v x t_h, written out: np.cross is several times slower here
    n = np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )
    if max_depth_change is not None:
        jump = np.maximum(np.abs(t_h[..., 2]), np.abs(t_v[..., 2])) * 2.0
        n[~(jump <= max_depth_change * z)] = np.nan
    with np.errstate(invalid="ignore", divide="ignore"):
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return n.astype(np.float32)


def normal_angle(normals: np.ndarray) -> np.ndarray:
    """(H, W, 3) unit normals -> (H, W) float32 angle to the optical axis, radians, NaN kept."""
    normals = np.asarray(normals)
    if normals.ndim != 3 or normals.shape[2] != 3:
        raise ShapeError(f"normals must be (H, W, 3), got shape {normals.shape}")
    return np.arccos(np.clip(np.abs(normals[..., 2]), 0.0, 1.0)).astype(np.float32)


def normal_angle_image(
    depth_mm: np.ndarray,
    intrinsics: Intrinsics,
    radius: int = 4,
    max_depth_change: float | None = 0.1,
) -> np.ndarray:
    """The 8-bit normal-angle image of seed 002 Eq. 9 (our reading, see module docstring).

    Returns:
        (H, W) uint8: 0 = no normal, 1..255 = angle 0..90 degrees to the optical axis.
    """
    theta = normal_angle(normals_from_depth(depth_mm, intrinsics, radius, max_depth_change))
    code = 1.0 + np.rint(theta * np.float32(254.0 / (np.pi / 2)))
    return np.where(np.isfinite(theta), code, 0).astype(np.uint8)
