"""Cherry-tomato ROI masks and ROI image patches of seed 002 §2.2.2 (Eqs. 1-4).

Lab colour thresholds (Eq. 1) intersected with a depth window (Eq. 2) give the initial ROI
(Eq. 3), cleaned by morphological opening and closing. The image is cut into a fixed patch grid,
patches with fewer than ``S_p`` ROI pixels are dropped (Eq. 4), and the remaining patches are
merged when they touch / lie within a gap of each other or lie near the image border (the
paper's distance-based merge; :func:`merge_patches` defines the distance exactly).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pickpoint.errors import ConfigError, DTypeError, ShapeError
from pickpoint.rgbd.encode import FAR_MM, NEAR_MM

__all__ = [
    "LabThresholds",
    "rgb_to_lab",
    "lab_mask",
    "depth_mask",
    "roi_mask",
    "roi_patches",
    "merge_patches",
]


@dataclass(frozen=True)
class LabThresholds:
    """Inclusive Lab ranges in CIE units (seed 002 §2.2.2, values for its dataset).

    L in [0, 100]; a and b in [-128, 127].
    """

    L: tuple[float, float] = (30.0, 70.0)
    a: tuple[float, float] = (18.0, 127.0)
    b: tuple[float, float] = (10.0, 50.0)

    def __post_init__(self) -> None:
        for name, (lo, hi), (rlo, rhi) in (
            ("L", self.L, (0, 100)),
            ("a", self.a, (-128, 127)),
            ("b", self.b, (-128, 127)),
        ):
            if not rlo <= lo <= hi <= rhi:
                raise ConfigError(
                    f"Lab threshold {name}={lo, hi} must satisfy {rlo} <= lo <= hi <= {rhi}"
                )


def _check_rgb(rgb: np.ndarray) -> np.ndarray:
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ShapeError(f"colour must be (H, W, 3) RGB, got shape {rgb.shape}")
    if rgb.dtype != np.uint8:
        raise DTypeError(f"colour must be uint8, got {rgb.dtype}")
    return rgb


def rgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (H, W, 3) float32 CIE Lab (L in [0, 100], a/b in [-128, 127]).

    Uses OpenCV's 8-bit conversion and undoes its scaling (L * 255/100, a + 128, b + 128).
    """
    lab8 = cv2.cvtColor(_check_rgb(rgb), cv2.COLOR_RGB2Lab).astype(np.float32)
    lab8[..., 0] *= np.float32(100.0 / 255.0)
    lab8[..., 1:] -= np.float32(128.0)
    return lab8


def lab_mask(rgb: np.ndarray, thresholds: LabThresholds | None = None) -> np.ndarray:
    """Eq. 1 for all three channels, intersected: (H, W) bool."""
    thresholds = thresholds or LabThresholds()
    lab = rgb_to_lab(rgb)
    mask = np.ones(lab.shape[:2], dtype=bool)
    for c, (lo, hi) in enumerate((thresholds.L, thresholds.a, thresholds.b)):
        ch = lab[..., c]
        mask &= (ch >= lo) & (ch <= hi)
    return mask


def depth_mask(
    depth_mm: np.ndarray, near_mm: float = NEAR_MM, far_mm: float = FAR_MM
) -> np.ndarray:
    """Eq. 2: (H, W) bool, True where ``near_mm <= depth <= far_mm`` (0 = no reading is False)."""
    depth_mm = np.asarray(depth_mm)
    if depth_mm.ndim != 2:
        raise ShapeError(f"depth must be (H, W), got shape {depth_mm.shape}")
    return (depth_mm > 0) & (depth_mm >= near_mm) & (depth_mm <= far_mm)


def roi_mask(
    rgb: np.ndarray,
    depth_mm: np.ndarray,
    thresholds: LabThresholds | None = None,
    near_mm: float = NEAR_MM,
    far_mm: float = FAR_MM,
    kernel: int = 5,
) -> np.ndarray:
    """Eq. 3 plus clean-up: Lab mask AND depth mask, then opening and closing.

    Args:
        rgb: (H, W, 3) uint8 RGB; depth_mm: (H, W) uint16 registered to the colour image.
        kernel: diameter (px) of the elliptical structuring element; 0 or 1 disables morphology.

    Returns:
        (H, W) bool ROI mask.
    """
    rgb = _check_rgb(rgb)
    if np.shape(depth_mm) != rgb.shape[:2]:
        raise ShapeError(
            f"depth {np.shape(depth_mm)} and colour {rgb.shape[:2]} must have the same size; "
            "register depth to colour first"
        )
    mask = (lab_mask(rgb, thresholds) & depth_mask(depth_mm, near_mm, far_mm)).astype(np.uint8)
    if kernel > 1:
        se = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (kernel, kernel))
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, se)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, se)
    return mask.astype(bool)


def roi_patches(mask: np.ndarray, patch: int = 160, min_pixels: int = 10) -> np.ndarray:
    """Fixed patch grid with the S_p filter of Eq. 4.

    Args:
        mask: (H, W) bool ROI mask.
        patch: patch side in pixels; border patches are cut short by the image edge.
        min_pixels: the S_p threshold; patches with fewer ROI pixels are discarded (paper: 10).

    Returns:
        (N, 4) int64 rectangles ``x0, y0, x1, y1`` (x1, y1 exclusive) of the kept patches, in
        row-major grid order.
    """
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ShapeError(f"mask must be (H, W), got shape {mask.shape}")
    if patch < 1 or min_pixels < 0:
        raise ConfigError(f"patch must be >= 1 and min_pixels >= 0, got {patch}, {min_pixels}")
    h, w = mask.shape
    ny, nx = -(-h // patch), -(-w // patch)
    padded = np.zeros((ny * patch, nx * patch), dtype=np.int32)
    padded[:h, :w] = mask
    counts = padded.reshape(ny, patch, nx, patch).sum(axis=(1, 3))
    gy, gx = np.nonzero(counts >= max(min_pixels, 1))
    x0, y0 = gx * patch, gy * patch
    return np.stack([x0, y0, np.minimum(x0 + patch, w), np.minimum(y0 + patch, h)], axis=1).astype(
        np.int64
    )


def merge_patches(
    patches: np.ndarray, image_size: tuple[int, int], gap: int = 0, border: int = 0
) -> np.ndarray:
    """Merge kept patches (seed 002 §2.2.2, last paragraph).

    The *separation* of two patches is the number of empty pixels between them along the
    axis where they are farther apart: the Chebyshev distance between their nearest pixels
    minus 1. So side-by-side or corner-to-corner patches are 0 apart, patches with ``k`` empty
    columns (or ``k`` empty rows, or both, diagonally) between them are ``k`` apart, and
    overlapping patches are -1 apart. Patches whose separation is at most ``gap`` are linked,
    and each chain of links (single linkage) is merged into its bounding rectangle.

    A merged rectangle closer than ``border`` pixels to an image edge is extended to that edge,
    so fruit cut by the border are not split.

    Implementation: the patch map is dilated by a ``(gap + 1) x (gap + 1)`` square and cut into
    8-connected components. Two dilated patches overlap or touch exactly when their pixels are
    at most ``gap + 1`` apart in Chebyshev distance, i.e. separated by at most ``gap``; this is
    exact for every ``gap``, even or odd.

    Args:
        patches: (N, 4) int rectangles ``x0, y0, x1, y1`` (exclusive ends), inside the image.
        image_size: ``(width, height)`` in pixels.
        gap: largest separation (pixels) of two patches that are merged; 0 = touching.
        border: snapping distance (pixels) to the image edges; 0 = no snapping.

    Returns:
        (M, 4) int64 merged rectangles, sorted by (y0, x0).

    Example:
        >>> merge_patches(np.array([[0, 0, 10, 10], [13, 13, 20, 20]]), (32, 32), gap=3).tolist()
        [[0, 0, 20, 20]]
    """
    patches = np.asarray(patches, dtype=np.int64).reshape(-1, 4)
    w, h = int(image_size[0]), int(image_size[1])
    if gap < 0 or border < 0:
        raise ConfigError(f"gap and border must be >= 0, got {gap}, {border}")
    if patches.size == 0:
        return patches
    x0, y0, x1, y1 = patches.T
    bad = (x0 < 0) | (y0 < 0) | (x1 > w) | (y1 > h) | (x1 <= x0) | (y1 <= y0)
    if bad.any():
        raise ShapeError(
            f"patch {patches[np.argmax(bad)].tolist()} is empty or outside the {w}x{h} image; "
            "expected 0 <= x0 < x1 <= width and 0 <= y0 < y1 <= height"
        )
    occupied = np.zeros((h, w), dtype=np.uint8)
    for px0, py0, px1, py1 in patches:  # N patches, not pixels
        occupied[py0:py1, px0:px1] = 1
    if gap > 0:
        occupied = cv2.dilate(occupied, np.ones((gap + 1, gap + 1), np.uint8))
    _, labels = cv2.connectedComponents(occupied, connectivity=8)
    comp = labels[y0, x0]
    out = []
    for c in np.unique(comp):
        sel = patches[comp == c]
        mx0, my0 = sel[:, 0].min(), sel[:, 1].min()
        mx1, my1 = sel[:, 2].max(), sel[:, 3].max()
        if mx0 < border:
            mx0 = 0
        if my0 < border:
            my0 = 0
        if w - mx1 < border:
            mx1 = w
        if h - my1 < border:
            my1 = h
        out.append((mx0, my0, mx1, my1))
    out_arr = np.array(out, dtype=np.int64)
    return out_arr[np.lexsort((out_arr[:, 0], out_arr[:, 1]))]
