"""The shared 3D stage of every method: robust depth at named points, duplicates.

Used by :class:`pickpoint.pipeline.HarvestPerception` for the points of every method, so the
depth rules below live once (docs/decisions.md, "Depth of a picking point"):

* a point's depth is the ``depth_percentile`` of the valid depths in a (2 w + 1)^2 window around
  it (seed 002 §2.2.4), or with ``surface_margin_mm`` the median of the depths within that margin
  of the percentile (:func:`pickpoint.rgbd.surface_depth`); when the window has no reading (a
  thin stalk: ToF edge and flying-pixel dropout), it is widened to 2 w and 4 w first;
* a target without its primary point gets the ``box_depth_percentile`` of its box, for the
  working-distance filter;
* a pickable target whose primary point lies within ``merge_radius_mm`` (3D) of a more confident
  pickable target's is the same object detected twice.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from pickpoint.rgbd.geometry import box_depth, surface_depth

if TYPE_CHECKING:
    from pickpoint.pipeline.config import PerceptionConfig

__all__ = ["duplicates", "point_depth_m", "box_depth_m"]


def point_depth_m(depth_mm: np.ndarray, xy: np.ndarray, cfg: PerceptionConfig) -> float:
    """Robust depth (metres, NaN without reading) at one corner-origin pixel ``xy`` (2,)."""
    u, v = np.asarray(xy, np.float64) - 0.5  # corner-origin -> pixel-centre coordinates
    w = cfg.depth_window_px
    z = float("nan")
    for r in (w, 2 * w, 4 * w)[: cfg.depth_window_growth]:
        win = [u - r, v - r, u + r + 1, v + r + 1]
        if cfg.surface_margin_mm is None:
            z = box_depth(depth_mm, win, cfg.depth_percentile, near_mm=1)
        else:
            z = surface_depth(depth_mm, win, cfg.depth_percentile, cfg.surface_margin_mm)
        if np.isfinite(z):
            break
    return z / 1000.0


def box_depth_m(depth_mm: np.ndarray, xyxy: np.ndarray, cfg: PerceptionConfig) -> float:
    """Robust depth (metres, NaN without reading) of a box (4,) xyxy pixels."""
    return box_depth(depth_mm, xyxy, cfg.box_depth_percentile, near_mm=1) / 1000.0


def duplicates(
    xyz: np.ndarray, conf: np.ndarray, pickable: np.ndarray, radius_mm: float | None
) -> np.ndarray:
    """(N,) bool: pickable targets whose point ``xyz`` (N, 3) lies within ``radius_mm`` of a
    more confident pickable target's - the same object detected twice with boxes that NMS
    (IoU 0.7) kept apart. Only targets with a 3D point take part."""
    dup = np.zeros(xyz.shape[0], dtype=bool)
    if radius_mm is None:
        return dup
    idx = np.flatnonzero(pickable & np.isfinite(xyz[:, 0]))
    idx = idx[np.argsort(-conf[idx], kind="stable")]
    kept: list[int] = []
    for i in idx:  # a handful of targets per frame
        if kept and np.min(np.linalg.norm(xyz[kept] - xyz[i], axis=1)) * 1000.0 < radius_mm:
            dup[i] = True
        else:
            kept.append(i)
    return dup
