"""``RGBDFrame``: one validated colour + depth pair, with lossless file I/O.

Colour is (H, W, 3) uint8 RGB. Depth is (H, W) uint16 millimetres with 0 = no reading; float
depth is taken as metres (ROS ``32FC1`` convention, NaN/inf = no reading) and converted on entry.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from pickpoint.errors import DepthError, DTypeError, FileFormatError, ShapeError
from pickpoint.rgbd.camera import CameraRig
from pickpoint.rgbd.images import check_pixels, npy_shape, read_image
from pickpoint.rgbd.registration import register_depth

__all__ = ["RGBDFrame", "depth_to_mm", "read_color", "read_depth", "write_depth"]

_MAX_MM = np.iinfo(np.uint16).max


def depth_to_mm(depth: np.ndarray, name: str = "depth") -> np.ndarray:
    """Return depth as (H, W) uint16 millimetres.

    uint16 input is returned unchanged. float16/32/64 input is metres: NaN, inf and values <= 0
    become 0 (no reading); values above 65.535 m raise :class:`DepthError` rather than wrap.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ShapeError(f"{name} must be a (H, W) array, got shape {depth.shape}")
    if depth.size == 0:
        raise ShapeError(f"{name} is empty: shape {depth.shape}, expected (H, W) with H, W >= 1")
    if depth.dtype == np.uint16:
        return depth
    if not np.issubdtype(depth.dtype, np.floating):
        raise DTypeError(
            f"{name} must be uint16 millimetres or float metres, got dtype {depth.dtype}"
        )
    finite = np.isfinite(depth)
    if not finite.any():
        raise DepthError(f"{name} is entirely NaN/inf: no depth reading at all")
    if (depth[finite] < 0).any():
        raise DepthError(f"{name} has negative values (min {depth[finite].min():.3f} m)")
    mm = np.where(finite, depth, 0.0) * 1000.0
    if mm.max() > _MAX_MM:
        raise DepthError(
            f"{name} reaches {mm.max() / 1000:.1f} m; float depth must be metres <= 65.535"
        )
    return np.rint(mm).astype(np.uint16)


@dataclass
class RGBDFrame:
    """A colour image and its depth map from one RGB-D sensor.

    Attributes:
        color: (H, W, 3) uint8 RGB.
        depth: (Hd, Wd) uint16 millimetres, 0 = no reading. Float metres are converted.
            Without a rig, or with a registered rig, ``(Hd, Wd) == (H, W)`` is required.
        rig: optional sensor rig; its colour intrinsics must match the colour size and its depth
            intrinsics the depth size.
        frame_id: free-form identifier (file stem, ROS header stamp, ...).

    Example:
        >>> f = RGBDFrame(np.zeros((4, 6, 3), np.uint8), np.full((4, 6), 500, np.uint16))
        >>> f.shape
        (4, 6)
    """

    color: np.ndarray
    depth: np.ndarray
    rig: CameraRig | None = None
    frame_id: str = field(default="")

    def __post_init__(self) -> None:
        color = np.asarray(self.color)
        if color.ndim != 3 or color.shape[2] != 3:
            raise ShapeError(f"color must be (H, W, 3) RGB, got shape {color.shape}")
        if color.dtype != np.uint8:
            raise DTypeError(f"color must be uint8, got dtype {color.dtype}")
        if color.size == 0:
            raise ShapeError(
                f"color of frame {self.frame_id or '<unnamed>'} is empty: shape {color.shape}, "
                "expected (H, W, 3) with H, W >= 1"
            )
        depth = depth_to_mm(self.depth)
        if not depth.any():
            raise DepthError(
                f"depth of frame {self.frame_id or '<unnamed>'} is all zero: no valid reading"
            )
        if self.rig is not None:
            if not isinstance(self.rig, CameraRig):
                raise TypeError(f"rig must be a CameraRig, got {type(self.rig).__name__}")
            self.rig.color.check_image(color.shape, "color image")
            self.rig.depth_intrinsics.check_image(depth.shape, "depth image")
        elif depth.shape != color.shape[:2]:
            raise ShapeError(
                f"depth is {depth.shape[1]}x{depth.shape[0]} but color is "
                f"{color.shape[1]}x{color.shape[0]} (WxH); pass a CameraRig with depth "
                "intrinsics and extrinsics to register them"
            )
        self.color, self.depth = color, depth

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the colour image."""
        return (int(self.color.shape[0]), int(self.color.shape[1]))

    @property
    def depth_m(self) -> np.ndarray:
        """(Hd, Wd) float32 depth in metres, NaN where there is no reading."""
        out = self.depth.astype(np.float32) * np.float32(0.001)
        out[self.depth == 0] = np.nan
        return out

    @property
    def is_registered(self) -> bool:
        """True when depth pixels coincide with colour pixels."""
        return self.rig is None or self.rig.is_registered

    def registered(self) -> RGBDFrame:
        """This frame with depth mapped into the colour camera (``self`` if already so)."""
        if self.is_registered:
            return self
        assert self.rig is not None
        rig = CameraRig(self.rig.color, depth_scale=self.rig.depth_scale)
        return RGBDFrame(self.color, register_depth(self.depth, self.rig), rig, self.frame_id)

    # ---- files ---------------------------------------------------------------------------
    @classmethod
    def load(
        cls,
        color_path: str | Path,
        depth_path: str | Path,
        rig: CameraRig | None = None,
        frame_id: str | None = None,
    ) -> RGBDFrame:
        """Read a colour image (any format OpenCV reads) and a depth file.

        Depth files: 16-bit PNG or TIFF, or ``.npy`` (uint16 raw units or float metres). Raw
        integer units are scaled to millimetres by ``rig.depth_scale`` when a rig is given.
        """
        # The two decodes run side by side (OpenCV releases the GIL while decoding).
        scale = rig.depth_scale if rig else 0.001
        pending_depth = _io_pool().submit(read_depth, depth_path, scale)
        color = read_color(color_path)
        depth = pending_depth.result()
        fid = Path(color_path).stem if frame_id is None else frame_id
        try:
            return cls(color, depth, rig, fid)
        except (ShapeError, DepthError) as exc:
            raise type(exc)(f"{color_path} + {depth_path}: {exc}") from exc

    def save(self, color_path: str | Path, depth_path: str | Path) -> None:
        """Write colour (PNG/any lossless format) and depth (16-bit PNG/TIFF or .npy) losslessly."""
        color_path = Path(color_path)
        if not cv2.imwrite(str(color_path), cv2.cvtColor(self.color, cv2.COLOR_RGB2BGR)):
            raise FileFormatError(f"{color_path}: OpenCV could not write the colour image")
        write_depth(depth_path, self.depth)


@lru_cache(maxsize=1)
def _io_pool() -> ThreadPoolExecutor:
    return ThreadPoolExecutor(max_workers=2, thread_name_prefix="pickpoint-io")


def read_color(path: str | Path) -> np.ndarray:
    """Read a colour image file as (H, W, 3) uint8 RGB.

    The declared size is checked before decoding (:func:`pickpoint.rgbd.images.read_image`).
    """
    path = Path(path)
    img = read_image(path, cv2.IMREAD_UNCHANGED, "colour image")
    if img.dtype != np.uint8:
        raise DTypeError(f"{path}: colour image must be 8-bit, got {img.dtype}")
    if img.ndim == 2 or img.shape[2] != 3:
        raise ShapeError(f"{path}: colour image must have 3 channels, got shape {img.shape}")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_depth(path: str | Path, depth_scale: float = 0.001) -> np.ndarray:
    """Read a depth file as (H, W) uint16 millimetres.

    The declared size (image header, ``.npy`` header) is checked before decoding
    (:func:`pickpoint.rgbd.images.read_image`).

    Args:
        path: 16-bit single-channel PNG/TIFF, or ``.npy`` of uint16 raw units / float metres.
        depth_scale: metres per raw unit for integer files (0.001 = already millimetres).
    """
    path = Path(path)
    if path.suffix.lower() == ".npy":
        depth = _read_npy_depth(path)
    else:
        depth = read_image(path, cv2.IMREAD_UNCHANGED, "depth image")
        if depth.dtype != np.uint16:
            raise DTypeError(
                f"{path}: depth image must be 16-bit (uint16 millimetres), got {depth.dtype}; "
                "8-bit depth has lost its metric values"
            )
    if depth.ndim != 2:
        raise ShapeError(f"{path}: depth must be single-channel (H, W), got shape {depth.shape}")
    if depth.dtype == np.uint16 and depth_scale != 0.001:
        mm = depth.astype(np.float64) * (depth_scale / 0.001)
        if mm.max() > _MAX_MM:
            raise DepthError(f"{path}: depth exceeds 65.535 m after scaling by {depth_scale}")
        return np.rint(mm).astype(np.uint16)
    try:
        return depth_to_mm(depth, name=str(path))
    except DTypeError as exc:
        raise DTypeError(f"{path}: {exc}") from exc


def _read_npy_depth(path: Path) -> np.ndarray:
    if path.is_dir() or not path.is_file():
        raise FileFormatError(f"{path}: depth file not found (or a directory)")
    shape, _ = npy_shape(path)
    if len(shape) != 2:
        raise ShapeError(f"{path}: depth must be single-channel (H, W), got shape {shape}")
    check_pixels(path, shape[1], shape[0], "depth array")
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise FileFormatError(f"{path}: not a readable .npy array ({exc})") from exc


def write_depth(path: str | Path, depth_mm: np.ndarray) -> Path:
    """Write (H, W) uint16 millimetre depth as 16-bit PNG/TIFF or ``.npy`` (by extension)."""
    path = Path(path)
    depth_mm = np.asarray(depth_mm)
    if depth_mm.ndim != 2 or depth_mm.dtype != np.uint16:
        raise ShapeError(f"depth must be (H, W) uint16, got {depth_mm.shape} {depth_mm.dtype}")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        np.save(path, depth_mm, allow_pickle=False)
    elif suffix in (".png", ".tif", ".tiff"):
        if not cv2.imwrite(str(path), depth_mm):
            raise FileFormatError(f"{path}: OpenCV could not write the depth image")
    else:
        raise FileFormatError(f"{path}: depth files must be .png, .tif/.tiff or .npy")
    return path
