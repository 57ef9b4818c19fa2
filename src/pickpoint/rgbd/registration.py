"""Depth-to-colour registration through the rig (seed 002 Eq. 3, the map f[.]).

Back-project every valid depth pixel with the depth intrinsics, move it into the colour optical
frame with ``T_color_depth``, project it with the colour intrinsics and keep, per colour pixel,
the nearest point (z-buffer). Forward mapping leaves one-pixel holes where the colour camera
samples more densely than the depth camera; those stay 0 (no reading) rather than being guessed.
"""

from __future__ import annotations

import numpy as np

from pickpoint.errors import ShapeError
from pickpoint.rgbd.camera import CameraRig
from pickpoint.rgbd.geometry import point_cloud

__all__ = ["register_depth"]


def register_depth(depth_mm: np.ndarray, rig: CameraRig) -> np.ndarray:
    """Map a depth image into the colour camera.

    Args:
        depth_mm: (Hd, Wd) uint16 depth in millimetres in the depth camera, 0 = no reading.
        rig: sensor rig; ``rig.depth_intrinsics`` must match the depth image size.

    Returns:
        (Hc, Wc) uint16 depth in millimetres in the colour camera; the input itself (no copy)
        when the rig is already registered.
    """
    depth_mm = np.asarray(depth_mm)
    if depth_mm.ndim != 2 or depth_mm.dtype != np.uint16:
        raise ShapeError(
            f"depth must be (H, W) uint16 millimetres, got {depth_mm.shape} {depth_mm.dtype}"
        )
    src = rig.depth_intrinsics
    src.check_image(depth_mm.shape, "depth image")
    if rig.is_registered:
        return depth_mm
    dst = rig.color
    cloud = point_cloud(depth_mm, src).reshape(-1, 3)
    cloud = cloud[np.isfinite(cloud[:, 2])].astype(np.float64)
    T = rig.T_color_depth
    pts = cloud @ T[:3, :3].T + T[:3, 3]
    z = pts[:, 2]
    front = z > 0
    pts, z = pts[front], z[front]
    u = np.rint(dst.fx * pts[:, 0] / z + dst.cx).astype(np.int64)
    v = np.rint(dst.fy * pts[:, 1] / z + dst.cy).astype(np.int64)
    inside = (u >= 0) & (u < dst.width) & (v >= 0) & (v < dst.height)
    idx = v[inside] * dst.width + u[inside]
    z_mm = np.rint(z[inside] * 1000.0)
    # z-buffer: sort by (pixel, depth) and keep the first, i.e. nearest, sample of every pixel.
    order = np.lexsort((z_mm, idx))
    idx, z_mm = idx[order], z_mm[order]
    first = np.ones(idx.shape[0], dtype=bool)
    first[1:] = idx[1:] != idx[:-1]
    out = np.zeros(dst.height * dst.width, dtype=np.uint16)
    out[idx[first]] = np.clip(z_mm[first], 1, 65535).astype(np.uint16)
    return out.reshape(dst.height, dst.width)
