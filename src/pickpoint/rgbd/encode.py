"""Network encodings of RGB-D frames and the 4-channel PNG Ultralytics trains on.

Channel order (docs/decisions.md, "4-channel order"):

* ``fuse_rgbd`` returns **R, G, B, D** (the package's RGB convention, depth last).
* ``write_rgbd_png`` stores that as an ordinary **RGBA PNG** (alpha = encoded depth), so any
  viewer shows the colour correctly.
* Ultralytics 8.4 reads images with more than 3 channels via ``cv2.imread(IMREAD_UNCHANGED)``
  and does not reverse them, so the training tensor holds **B, G, R, D**;
  ``to_network_order`` gives exactly that array for inference.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from pickpoint.errors import ConfigError, DTypeError, FileFormatError, ShapeError
from pickpoint.rgbd.frame import RGBDFrame

__all__ = [
    "NEAR_MM",
    "FAR_MM",
    "encode_depth",
    "decode_depth",
    "fuse_rgbd",
    "to_network_order",
    "write_rgbd_png",
    "read_rgbd_png",
]

#: Working range of the eye-in-hand camera, seed 002 §2.2.2 (d_L, d_H = 30-100 cm).
NEAR_MM = 300.0
FAR_MM = 1000.0


def _check_range(near_mm: float, far_mm: float) -> None:
    if not (np.isfinite(near_mm) and np.isfinite(far_mm) and 0 <= near_mm < far_mm):
        raise ConfigError(f"depth range must satisfy 0 <= near < far, got [{near_mm}, {far_mm}]")


def encode_depth(
    depth_mm: np.ndarray, near_mm: float = NEAR_MM, far_mm: float = FAR_MM
) -> np.ndarray:
    """Encode metric depth as 8 bits for a network (seed 000 §2.2.1).

    Depths inside ``[near_mm, far_mm]`` map linearly to 1..255 (near -> 1, far -> 255); no
    reading and depths outside the range ("too close and too far are discarded") map to 0.

    Args:
        depth_mm: (H, W) uint16 millimetres, 0 = no reading.

    Returns:
        (H, W) uint8. Resolution is ``(far - near) / 254`` mm per level (2.76 mm by default).
    """
    depth_mm = np.asarray(depth_mm)
    if depth_mm.ndim != 2:
        raise ShapeError(f"depth must be (H, W), got shape {depth_mm.shape}")
    if depth_mm.dtype != np.uint16:
        raise DTypeError(f"depth must be uint16 millimetres, got {depth_mm.dtype}")
    _check_range(near_mm, far_mm)
    return _depth_lut(float(near_mm), float(far_mm))[depth_mm]


@lru_cache(maxsize=8)
def _depth_lut(near_mm: float, far_mm: float) -> np.ndarray:
    """(65536,) uint8 code of every uint16 depth: one gather encodes a frame (~1 ms at VGA)."""
    d = np.arange(65536, dtype=np.float64)
    valid = (d > 0) & (d >= near_mm) & (d <= far_mm)
    code = np.rint((d - near_mm) * (254.0 / (far_mm - near_mm))) + 1.0
    lut = np.where(valid, code, 0).astype(np.uint8)
    lut.setflags(write=False)
    return lut


def decode_depth(code: np.ndarray, near_mm: float = NEAR_MM, far_mm: float = FAR_MM) -> np.ndarray:
    """Inverse of :func:`encode_depth`: (H, W) uint8 -> float32 mm, NaN where the code is 0."""
    code = np.asarray(code)
    if code.dtype != np.uint8:
        raise DTypeError(f"encoded depth must be uint8, got {code.dtype}")
    _check_range(near_mm, far_mm)
    mm = near_mm + (code.astype(np.float32) - 1.0) * np.float32((far_mm - near_mm) / 254.0)
    return np.where(code > 0, mm, np.nan).astype(np.float32)


def fuse_rgbd(frame: RGBDFrame, near_mm: float = NEAR_MM, far_mm: float = FAR_MM) -> np.ndarray:
    """Single-stream RGB-D fusion of seed 000 §2.2.1: colour plus encoded depth.

    The frame is registered to the colour camera first when its rig says so.

    Returns:
        (H, W, 4) uint8, channels R, G, B, D with D = :func:`encode_depth`.
    """
    frame = frame.registered()
    depth = encode_depth(frame.depth, near_mm, far_mm)
    return np.concatenate([frame.color, depth[..., None]], axis=2)


def to_network_order(rgbd: np.ndarray) -> np.ndarray:
    """R, G, B, D -> B, G, R, D: the array Ultralytics' dataloader builds from our PNGs."""
    rgbd = _check_rgbd(rgbd)
    return np.ascontiguousarray(rgbd[..., [2, 1, 0, 3]])


def _check_rgbd(rgbd: np.ndarray) -> np.ndarray:
    rgbd = np.asarray(rgbd)
    if rgbd.ndim != 3 or rgbd.shape[2] != 4:
        raise ShapeError(f"RGB-D image must be (H, W, 4), got shape {rgbd.shape}")
    if rgbd.dtype != np.uint8:
        raise DTypeError(f"RGB-D image must be uint8, got {rgbd.dtype}")
    return rgbd


def write_rgbd_png(path: str | Path, rgbd: np.ndarray) -> Path:
    """Write an (H, W, 4) uint8 R, G, B, D image as an RGBA PNG (alpha = depth code)."""
    path = Path(path)
    rgbd = _check_rgbd(rgbd)
    if path.suffix.lower() != ".png":
        raise FileFormatError(f"{path}: 4-channel images must be written as .png (lossless)")
    # cv2 stores arrays as BGRA, so B, G, R, D in memory gives R, G, B, A in the file.
    if not cv2.imwrite(str(path), to_network_order(rgbd)):
        raise FileFormatError(f"{path}: OpenCV could not write the image")
    return path


def read_rgbd_png(path: str | Path) -> np.ndarray:
    """Read a 4-channel PNG written by :func:`write_rgbd_png` -> (H, W, 4) uint8 R, G, B, D."""
    path = Path(path)
    if not path.is_file():
        raise FileFormatError(f"{path}: 4-channel image not found")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileFormatError(f"{path}: not a readable image")
    if img.ndim != 3 or img.shape[2] != 4 or img.dtype != np.uint8:
        raise ShapeError(
            f"{path}: expected an 8-bit RGBA PNG (colour + depth code), got shape {img.shape} "
            f"{img.dtype}"
        )
    return np.ascontiguousarray(img[..., [2, 1, 0, 3]])
