"""Cherry-tomato ROI masks and ROI image patches of seed 002 §2.2.2 (Eqs. 1-4).

Lab colour thresholds (Eq. 1) intersected with a depth window (Eq. 2) give the initial ROI
(Eq. 3), cleaned by morphological opening and closing. The image is cut into a fixed patch grid,
patches with fewer than ``S_p`` ROI pixels are dropped (Eq. 4), and the remaining patches are
merged when they touch / lie within a gap of each other or lie near the image border (the
paper's distance-transform merge).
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

    Patches whose separation is at most ``gap`` pixels (0 = touching, including diagonally) are
    merged into their bounding rectangle, found with a distance transform of the patch map.
    A merged rectangle closer than ``border`` pixels to an image edge is extended to that edge,
    so fruit cut by the border are not split.

    Args:
        patches: (N, 4) rectangles ``x0, y0, x1, y1`` (exclusive ends).
        image_size: ``(width, height)``.

    Returns:
        (M, 4) int64 merged rectangles, sorted by (y0, x0).
    """
    patches = np.asarray(patches, dtype=np.int64).reshape(-1, 4)
    w, h = image_size
    if patches.size == 0:
        return patches
    if gap < 0 or border < 0:
        raise ConfigError(f"gap and border must be >= 0, got {gap}, {border}")
    occupied = np.zeros((h, w), dtype=np.uint8)
    for x0, y0, x1, y1 in patches:  # N patches, not pixels
        occupied[y0:y1, x0:x1] = 1
    # Pixels within gap/2 of a patch join it; two patches <= gap apart then share a component.
    dist = cv2.distanceTransform(1 - occupied, cv2.DIST_L2, 5)
    grown = (dist <= gap / 2.0 + 0.5).astype(np.uint8)
    _, labels = cv2.connectedComponents(grown, connectivity=8)
    comp = labels[patches[:, 1], patches[:, 0]]
    out = []
    for c in np.unique(comp):
        sel = patches[comp == c]
        x0, y0 = sel[:, 0].min(), sel[:, 1].min()
        x1, y1 = sel[:, 2].max(), sel[:, 3].max()
        if x0 < border:
            x0 = 0
        if y0 < border:
            y0 = 0
        if w - x1 < border:
            x1 = w
        if h - y1 < border:
            y1 = h
        out.append((x0, y0, x1, y1))
    out_arr = np.array(out, dtype=np.int64)
    return out_arr[np.lexsort((out_arr[:, 0], out_arr[:, 1]))]
