"""Obstacles in one forward RGB-D frame: seed 002 §2.2.1 zones from colour and depth.

Steps (docs/obstacles.md):

1. Depth: 3x3 median (removes isolated flying pixels and dropouts, ~halves the noise), the
   organised cloud (:func:`pickpoint.rgbd.geometry.point_cloud`) moved into the AGV frame
   (x forward, y left, z up) by the sensor mount; the floor is the plane z = 0 of that frame,
   refitted per frame to the points near it (:func:`fit_floor`) so that the AGV's pitch and roll
   wobble on its rails does not read as height. ``height`` = distance above that plane.
2. Colour saliency in the style of seed 002 Eq. 1-2 (thresholds on Lab channels and on depth),
   with the thresholds set per frame: the dominant floor/track colours are the k-means centres
   (Lab) of the pixels that depth puts on the floor, and a pixel is salient when its Lab
   distance to every centre exceeds ``colour_threshold``.
3. Combination, safety first: a pixel is an obstacle candidate when it lies in the zone
   (corridor widened by ``lateral_margin_m``, ahead, within ``max_range_m``, below
   ``max_height_m``) and **either** rises ``min_height_m`` above the floor (depth alone: a
   floor-coloured box is still seen) **or** is colour-salient and rises ``colour_min_height_m``
   (colour lowers the height needed; alone it is never enough: a flat mark or a shadow on the
   floor stays below the height and cannot stop the robot).
4. Clean-up (opening with a 3x3 cross, closing with a 3x3 square), connected components
   (``cv2.connectedComponentsWithStats``), then per component, on its candidate points:
   ``width`` across the track (trimmed lateral range + one pixel footprint), ``length`` along
   it (trimmed forward range with the range noise removed in quadrature), ``diameter =
   max(width, length)``, ``distance`` = forward distance of its nearest surface (median of the
   points within 2 sigma of range noise above the 5th percentile), zone from that distance.
   Components whose size is below ``min_diameter_m`` (with ``size_tolerance_px`` pixel
   footprints of allowance) are ignored (seed 002 §2.2.1), as are those not reaching into the
   corridor.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import cv2
import numpy as np

from pickpoint.errors import DTypeError, ShapeError
from pickpoint.rgbd.camera import Intrinsics
from pickpoint.rgbd.geometry import point_cloud
from pickpoint.robot.obstacles.config import ObstacleConfig

__all__ = ["Obstacle", "ObstacleDetection", "check_frame", "detect_obstacles", "fit_floor",
           "floor_colours", "floor_region"]  # fmt: skip

_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
_SQUARE = np.ones((3, 3), np.uint8)


@dataclass(frozen=True)
class Obstacle:
    """One obstacle (a connected component), metres in the AGV frame.

    Attributes:
        bbox: ``(x0, y0, x1, y1)`` pixels, x1/y1 exclusive.
        pixels: candidate pixels with depth in the component.
        diameter_m: ``max(width_m, length_m)``.
        width_m, length_m: extent across (y) and along (x) the track.
        height_m: 95th percentile of its points' height above the floor.
        distance_m: forward distance of its nearest surface from the sensor.
        lateral_m: median lateral offset (y, > 0 left).
        zone: "red" | "yellow" | "green" (:meth:`ObstacleConfig.zone_of`).
        label: its id in :attr:`ObstacleDetection.labels`.
        salient: fraction of its pixels that are colour-salient.
    """

    bbox: tuple[int, int, int, int]
    pixels: int
    diameter_m: float
    width_m: float
    length_m: float
    height_m: float
    distance_m: float
    lateral_m: float
    zone: str
    label: int
    salient: float


@dataclass(frozen=True)
class ObstacleDetection:
    """Result of :func:`detect_obstacles`.

    Attributes:
        obstacles: counted obstacles (size >= ``min_diameter_m``, in the corridor), nearest first.
        ignored: components below the size or outside the corridor, nearest first.
        labels: (H, W) int32 component id per pixel (0 = none), ``Obstacle.label``.
        valid_fraction: fraction of valid depth where the corridor floor up to ``yellow_m``
            should be seen (:func:`floor_region`).
        blind: ``valid_fraction < min_valid_fraction``.
        floor: ``(a, b, c)`` of the refitted floor, height = z - (a + b x + c y).
    """

    obstacles: tuple[Obstacle, ...]
    ignored: tuple[Obstacle, ...]
    labels: np.ndarray = field(repr=False)
    valid_fraction: float = 1.0
    blind: bool = False
    floor: tuple[float, float, float] = (0.0, 0.0, 0.0)


def check_frame(color: np.ndarray, depth_mm: np.ndarray, intrinsics: Intrinsics) -> None:
    """Raise :class:`ShapeError` / :class:`DTypeError` unless ``color`` is (H, W, 3) uint8,
    ``depth_mm`` (H, W) uint16 and both are the intrinsics' size."""
    if not isinstance(color, np.ndarray) or color.ndim != 3 or color.shape[2] != 3:
        raise ShapeError(f"color must be an (H, W, 3) RGB array, got shape {np.shape(color)}")
    if color.dtype != np.uint8:
        raise DTypeError(f"color must be uint8 RGB, got dtype {color.dtype}")
    if not isinstance(depth_mm, np.ndarray) or depth_mm.ndim != 2:
        raise ShapeError(f"depth_mm must be an (H, W) array, got shape {np.shape(depth_mm)}")
    if depth_mm.dtype != np.uint16:
        raise DTypeError(
            f"depth_mm must be uint16 millimetres (0 = no reading), got dtype {depth_mm.dtype}"
        )
    if color.shape[:2] != depth_mm.shape:
        raise ShapeError(
            f"color is {color.shape[1]}x{color.shape[0]} but depth_mm is "
            f"{depth_mm.shape[1]}x{depth_mm.shape[0]} (WxH); register depth to colour first"
        )
    if depth_mm.shape != (intrinsics.height, intrinsics.width):
        raise ShapeError(
            f"frame is {depth_mm.shape[1]}x{depth_mm.shape[0]} (WxH) but the intrinsics are for "
            f"{intrinsics.width}x{intrinsics.height}; pass the sensor's intrinsics at this size"
        )


@functools.lru_cache(maxsize=8)
def floor_region(intrinsics: Intrinsics, config: ObstacleConfig) -> np.ndarray:
    """(H, W) bool: pixels whose ray meets the nominal floor inside the corridor up to
    ``yellow_m`` ahead, where a working sensor always returns depth (floor or an obstacle)."""
    h, w = intrinsics.height, intrinsics.width
    un = (np.arange(w) - intrinsics.cx) / intrinsics.fx
    vn = (np.arange(h) - intrinsics.cy) / intrinsics.fy
    R = config.mount.R_agv_camera
    d = [R[i, 0] * un[None, :] + R[i, 1] * vn[:, None] + R[i, 2] for i in range(3)]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d[2] < 0, -config.sensor_height_m / d[2], np.inf)
    x, y = t * d[0], t * d[1]
    region = np.isfinite(t) & (x <= config.yellow_m) & (np.abs(y) <= config.corridor_half_width_m)
    region.flags.writeable = False
    return region


def fit_floor(x: np.ndarray, y: np.ndarray, z: np.ndarray, config: ObstacleConfig):
    """Refit the floor to points near the mount's plane: ``(a, b, c)`` with floor height
    ``a + b x + c y`` (AGV frame, m). Two least-squares passes (points within
    ``floor_tolerance_m``, then within half of it of the first fit) on a 4-pixel grid; the
    mount's plane ``(0, 0, 0)`` when fewer than 200 points are found or the fit moves the floor
    by more than 5 cm or tilts it by more than 3 degrees."""
    xs, ys, zs = x[::4, ::4].ravel(), y[::4, ::4].ravel(), z[::4, ::4].ravel()
    ok = np.isfinite(zs) & (xs > 0) & (xs <= config.max_range_m)
    xs, ys, zs = xs[ok], ys[ok], zs[ok]
    coef = np.zeros(3)
    tol = config.floor_tolerance_m
    for _ in range(2):
        near = np.abs(zs - (coef[0] + coef[1] * xs + coef[2] * ys)) <= tol
        if near.sum() < 200:
            return 0.0, 0.0, 0.0
        A = np.stack([np.ones(near.sum()), xs[near], ys[near]], axis=1).astype(np.float64)
        coef = np.linalg.lstsq(A, zs[near].astype(np.float64), rcond=None)[0]
        tol *= 0.5
    if abs(coef[0]) > 0.05 or max(abs(coef[1]), abs(coef[2])) > np.tan(np.radians(3.0)):
        return 0.0, 0.0, 0.0
    return float(coef[0]), float(coef[1]), float(coef[2])


def _lab(pixels_rgb: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 RGB -> (N, 3) float32 CIE Lab (``pickpoint.rgbd.roi.rgb_to_lab`` scaling)."""
    lab = cv2.cvtColor(pixels_rgb.reshape(-1, 1, 3), cv2.COLOR_RGB2Lab).reshape(-1, 3)
    lab = lab.astype(np.float32)
    lab[:, 0] *= np.float32(100.0 / 255.0)
    lab[:, 1:] -= np.float32(128.0)
    return lab


def floor_colours(lab: np.ndarray, k: int, iterations: int = 8) -> np.ndarray:
    """Dominant colours of floor pixels: (k, 3) Lab k-means centres of ``lab`` (N, 3).

    Deterministic (no random restarts): centres start at the L quantiles (i + 0.5) / k and
    follow Lloyd's iterations; an emptied centre keeps its place.
    """
    if len(lab) == 0:
        return np.zeros((0, 3), np.float32)
    order = np.argsort(lab[:, 0], kind="stable")
    centres = lab[order[((np.arange(k) + 0.5) / k * len(lab)).astype(int)]].copy()
    for _ in range(iterations):
        dist = ((lab[:, None, :] - centres[None]) ** 2).sum(axis=2)
        nearest = dist.argmin(axis=1)
        for j in range(k):
            members = lab[nearest == j]
            if len(members):
                centres[j] = members.mean(axis=0)
    return centres


def _salient(lab: np.ndarray, centres: np.ndarray, config: ObstacleConfig) -> np.ndarray:
    if len(centres) == 0:
        return np.ones(len(lab), bool)
    w = np.array([config.colour_l_weight, 1.0, 1.0], np.float32)
    dist2 = (((lab[:, None, :] - centres[None]) * w) ** 2).sum(axis=2).min(axis=1)
    return dist2 > config.colour_threshold**2


def _trimmed(values: np.ndarray, frac: float) -> tuple[float, float]:
    v = np.sort(values)
    k = int(frac * len(v))
    return float(v[k]), float(v[len(v) - 1 - k])


def detect_obstacles(
    color: np.ndarray,
    depth_mm: np.ndarray,
    intrinsics: Intrinsics,
    config: ObstacleConfig | None = None,
) -> ObstacleDetection:
    """Find obstacles ahead in one registered frame (module docstring).

    Args:
        color: (H, W, 3) uint8 RGB.
        depth_mm: (H, W) uint16 depth in millimetres along the optical axis, 0 = no reading,
            registered to ``color``.
        intrinsics: the sensor's pinhole intrinsics at (W, H).
        config: thresholds and mount (:class:`ObstacleConfig`; defaults from seed 002 §2.2.1).

    Returns:
        :class:`ObstacleDetection`; ``obstacles`` sorted by distance (nearest first).

    Example:
        >>> from pickpoint.robot.obstacles import render_aisle, tof30_intrinsics
        >>> color, depth, truth = render_aisle(np.random.default_rng(0))
        >>> det = detect_obstacles(color, depth, tof30_intrinsics())
        >>> det.labels.shape
        (480, 640)
    """
    cfg = config or ObstacleConfig()
    check_frame(color, depth_mm, intrinsics)
    region = floor_region(intrinsics, cfg)
    n_region = int(region.sum())
    valid_fraction = float((depth_mm[region] > 0).sum() / n_region) if n_region else 0.0
    blind = valid_fraction < cfg.min_valid_fraction
    labels = np.zeros(depth_mm.shape, np.int32)
    if blind:
        return ObstacleDetection((), (), labels, valid_fraction, True)
    depth = cv2.medianBlur(depth_mm, 3)
    cloud = point_cloud(depth, intrinsics)
    R = cfg.mount.R_agv_camera.astype(np.float32)
    X, Y, Z = cloud[..., 0], cloud[..., 1], cloud[..., 2]
    x = R[0, 0] * X + R[0, 1] * Y + R[0, 2] * Z
    y = R[1, 0] * X + R[1, 1] * Y + R[1, 2] * Z
    z = R[2, 0] * X + R[2, 1] * Y + R[2, 2] * Z + np.float32(cfg.sensor_height_m)
    floor = fit_floor(x, y, z, cfg) if cfg.refine_floor else (0.0, 0.0, 0.0)
    with np.errstate(invalid="ignore"):
        h = z - np.float32(floor[0]) - np.float32(floor[1]) * x - np.float32(floor[2]) * y
        zone = (x > 0) & (x <= cfg.max_range_m) & (h <= cfg.max_height_m)
        zone &= np.abs(y) <= cfg.corridor_half_width_m + cfg.lateral_margin_m
        strong = zone & (h >= cfg.min_height_m)
        weak = zone & (h >= cfg.colour_min_height_m) & ~strong
        on_floor = zone & (np.abs(h) <= cfg.floor_tolerance_m)
    on_floor &= np.abs(y) <= cfg.corridor_half_width_m
    sample = np.zeros_like(on_floor)
    sample[::3, ::3] = on_floor[::3, ::3]
    centres = floor_colours(_lab(color[sample]), cfg.n_floor_colours)
    salient = np.zeros(depth.shape, bool)
    if weak.any():
        salient[weak] = _salient(_lab(color[weak]), centres, cfg)
    cand = strong | (weak & salient)
    mask = cv2.morphologyEx(cand.view(np.uint8), cv2.MORPH_OPEN, _CROSS)
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, _SQUARE)
    n, comp, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    counted, ignored = [], []
    for i in range(1, n):
        x0, y0, bw, bh, _area = (int(v) for v in stats[i])
        win = (slice(y0, y0 + bh), slice(x0, x0 + bw))
        pix = (comp[win] == i) & cand[win]
        if int(pix.sum()) < cfg.min_pixels:
            continue
        labels[win][comp[win] == i] = i
        obs, inside = _measure(i, (x0, y0, x0 + bw, y0 + bh), pix, x[win], y[win], h[win],
                               Z[win], intrinsics, salient[win], cfg)  # fmt: skip
        footprint = float(np.median(Z[win][pix])) / intrinsics.fx
        big = obs.diameter_m + cfg.size_tolerance_px * footprint >= cfg.min_diameter_m
        (counted if big and inside else ignored).append(obs)
    counted.sort(key=lambda o: o.distance_m)
    ignored.sort(key=lambda o: o.distance_m)
    return ObstacleDetection(tuple(counted), tuple(ignored), labels, valid_fraction, False, floor)


def _measure(label, bbox, pix, x, y, h, zc, intr, salient, cfg) -> tuple[Obstacle, bool]:
    """Size, distance and zone of one component from its candidate points (module docstring)."""
    xs, ys, hs, zs = x[pix], y[pix], h[pix], zc[pix]
    n = len(xs)
    z_med = float(np.median(zs))
    footprint = z_med / intr.fx
    y_lo, y_hi = _trimmed(ys, 0.02)
    width = y_hi - y_lo + footprint
    x_lo, x_hi = _trimmed(xs, 0.05)
    sigma = cfg.depth_noise_rel * 0.5 * z_med  # after the 3x3 median, ~half the sensor's sigma
    length = float(np.sqrt(max((x_hi - x_lo) ** 2 - (3.29 * sigma) ** 2, 0.0)))
    x5 = float(np.percentile(xs, 5))
    near = xs[xs <= x5 + 4.0 * sigma]
    distance = float(np.median(near)) if len(near) else x5
    inside = y_lo <= cfg.corridor_half_width_m and y_hi >= -cfg.corridor_half_width_m
    obs = Obstacle(
        bbox=tuple(int(v) for v in bbox),
        pixels=int(n),
        diameter_m=float(max(width, length)),
        width_m=float(width),
        length_m=length,
        height_m=float(np.percentile(hs, 95)),
        distance_m=distance,
        lateral_m=float(np.median(ys)),
        zone=cfg.zone_of(distance),
        label=int(label),
        salient=float(salient[pix].mean()),
    )
    return obs, inside
