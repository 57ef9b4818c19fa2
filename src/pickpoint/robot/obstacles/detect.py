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
4. Clean-up (opening with a 3x3 cross, closing with a 3x3 square), seams cut where depth
   jumps between objects (:func:`_depth_edges`), connected components
   (``cv2.connectedComponentsWithStats``), the silhouette completed by colour over ToF holes
   (:func:`_with_colour_holes`, for components depth alone sees). Per component: ``width``
   across the line of sight (widest image row of the silhouette x pixel footprint),
   ``length`` along the track (trimmed forward range of the vertically eroded points, range
   noise removed in quadrature), ``diameter = max(width, length)``, ``distance`` = forward
   distance of its nearest surface inside the corridor (2nd percentile of the 5x5-smoothed
   forward coordinate), zone from that distance. Components below ``min_diameter_m`` (with
   ``size_tolerance_px`` pixel footprints of allowance) are ignored (seed 002 §2.2.1), as are
   those not reaching into the corridor.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import cv2
import numpy as np

from pickpoint.errors import DTypeError, ShapeError
from pickpoint.rgbd.camera import Intrinsics
from pickpoint.rgbd.geometry import point_cloud
from pickpoint.rgbd.roi import rgb_to_lab
from pickpoint.robot.obstacles.config import ObstacleConfig

__all__ = ["Obstacle", "ObstacleDetection", "check_frame", "detect_obstacles", "fit_floor",
           "floor_colours", "floor_region"]  # fmt: skip

_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
_SQUARE = np.ones((3, 3), np.uint8)
_VERTICAL = np.ones((5, 1), np.uint8)
_GROW_PX = 6  # colour completion of depth holes: at most this many pixels beyond the component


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
    """(N, 3) uint8 RGB -> (N, 3) float32 CIE Lab (:func:`pickpoint.rgbd.roi.rgb_to_lab`)."""
    if len(pixels_rgb) == 0:
        return np.zeros((0, 3), np.float32)
    return rgb_to_lab(np.ascontiguousarray(pixels_rgb).reshape(-1, 1, 3)).reshape(-1, 3)


def floor_colours(lab: np.ndarray, k: int, iterations: int = 8) -> np.ndarray:
    """Dominant colours of floor pixels: (k, 3) Lab k-means centres of ``lab`` (N, 3).

    Deterministic (no random restarts): centres start at the L quantiles (i + 0.5) / k and
    follow Lloyd's iterations; an emptied centre keeps its place.
    """
    if len(lab) == 0:
        return np.zeros((0, 3), np.float32)
    order = np.argsort(lab[:, 0], kind="stable")
    centres = lab[order[((np.arange(k) + 0.5) / k * len(lab)).astype(int)]].astype(np.float64)
    for _ in range(iterations):
        dist = ((lab[:, None, :] - centres[None].astype(np.float32)) ** 2).sum(axis=2)
        nearest = dist.argmin(axis=1)
        count = np.bincount(nearest, minlength=k)
        for c in range(3):
            sums = np.bincount(nearest, weights=lab[:, c], minlength=k)
            centres[:, c] = np.where(count > 0, sums / np.maximum(count, 1), centres[:, c])
    return centres.astype(np.float32)


def _salient(lab: np.ndarray, centres: np.ndarray, config: ObstacleConfig) -> np.ndarray:
    if len(centres) == 0:
        return np.ones(len(lab), bool)
    w = np.array([config.colour_l_weight, 1.0, 1.0], np.float32)
    dist2 = (((lab[:, None, :] - centres[None]) * w) ** 2).sum(axis=2).min(axis=1)
    return dist2 > config.colour_threshold**2


def _depth_edges(zc: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Seams between objects at different depths (a box in front of a person): mask pixels
    with depth whose 3x3 neighbourhood holds mask depths differing by more than 6% + 4 cm (a
    flying pixel bridging the two surfaces is cut too). Removed before the connected
    components so that each object keeps its own distance."""
    z = np.nan_to_num(zc, nan=0.0).astype(np.float32)
    has = mask & (z > 0)  # depth holes inside the mask (closed over) take no part
    zmax = cv2.dilate(np.where(has, z, 0.0).astype(np.float32), _SQUARE)
    zmin = cv2.erode(np.where(has, z, 1e4).astype(np.float32), _SQUARE)
    return has & (zmax - zmin > 0.06 * zmin + 0.04)


def _footprint(bbox, z: float, intr: Intrinsics) -> float:
    """Metres across the line of sight spanned by one pixel column at depth ``z`` (m) at the
    horizontal centre of ``bbox``: z cos(azimuth) / fx."""
    u = 0.5 * (bbox[0] + bbox[2] - 1) - intr.cx
    return z * float(np.cos(np.arctan2(u, intr.fx))) / intr.fx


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
    sample[::6, ::6] = on_floor[::6, ::6]
    centres = floor_colours(_lab(color[sample]), cfg.n_floor_colours)
    salient = np.zeros(depth.shape, bool)
    if weak.any():
        salient[weak] = _salient(_lab(color[weak]), centres, cfg)
    cand = strong | (weak & salient)
    mask = cv2.morphologyEx(cand.view(np.uint8), cv2.MORPH_OPEN, _CROSS)
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, _SQUARE)
    mask &= ~_depth_edges(Z, mask.view(bool)).view(np.uint8)
    n, comp, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    counted, ignored = [], []
    hh, ww = depth.shape
    for i in range(1, n):
        x0, y0, bw, bh, _area = (int(v) for v in stats[i])
        g = _GROW_PX
        wy0, wx0 = max(y0 - g, 0), max(x0 - g, 0)
        win = (slice(wy0, min(y0 + bh + g, hh)), slice(wx0, min(x0 + bw + g, ww)))
        own = comp[win] == i
        pix = own & cand[win]
        if int(pix.sum()) < cfg.min_pixels:
            continue
        labels[win][own] = i
        shape = pix
        if int((pix & strong[win]).sum()) >= cfg.min_pixels:  # depth alone sees it standing
            shape = _with_colour_holes(pix, depth[win] == 0, color[win], centres, cfg)
        bbox = (x0, y0, x0 + bw, y0 + bh)
        sal = float(_salient(_lab(color[win][pix]), centres, cfg).mean())
        obs, inside = _measure(i, bbox, pix, shape, x[win], y[win], h[win], Z[win],
                               intrinsics, sal, cfg)  # fmt: skip
        footprint = _footprint(bbox, float(np.median(Z[win][pix])), intrinsics)
        big = obs.diameter_m + cfg.size_tolerance_px * footprint >= cfg.min_diameter_m
        (counted if big and inside else ignored).append(obs)
    counted.sort(key=lambda o: o.distance_m)
    ignored.sort(key=lambda o: o.distance_m)
    return ObstacleDetection(tuple(counted), tuple(ignored), labels, valid_fraction, False, floor)


def _with_colour_holes(pix, invalid, color, centres, cfg) -> np.ndarray:
    """The component's silhouette completed by colour where depth has holes: colour-salient
    pixels without a depth reading, connected to the component (geodesic growth, at most
    ``_GROW_PX`` steps). ToF returns drop out on dark surfaces; the colour image still shows
    them. Pixels with a depth reading are never added (a flat mark stays out), and only
    components with ``min_pixels`` points above ``min_height_m`` are completed (not a speckle
    of noise on a shadow with dropouts)."""
    near = cv2.dilate(pix.view(np.uint8), _SQUARE).view(bool) & invalid
    if not near.any():
        return pix
    allowed = np.zeros_like(pix)
    allowed[invalid] = _salient(_lab(color[invalid]), centres, cfg)
    allowed |= pix
    grown = pix.view(np.uint8)
    for _ in range(_GROW_PX):
        nxt = cv2.dilate(grown, _SQUARE) & allowed.view(np.uint8)
        if np.array_equal(nxt, grown):
            break
        grown = nxt
    return grown.view(bool)


def _measure(label, bbox, pix, shape, x, y, h, zc, intr, salient: float, cfg):
    """Size, distance and zone of one component: ``pix`` its candidate points (with depth),
    ``shape`` its silhouette (``pix`` plus colour-completed depth holes), both in a window
    around ``bbox`` (the component's own box, pixels); ``salient`` the fraction of ``pix`` that
    is colour-salient. Returns ``(Obstacle, reaches into the corridor)``."""
    ys, hs, zs = y[pix], h[pix], zc[pix]
    n = len(zs)
    z_med = float(np.median(zs))
    footprint = _footprint(bbox, z_med, intr)
    # width across the line of sight from the image: the widest row's pixel span of the
    # silhouette (not from the points' y, which range noise and flying pixels smear sideways
    # off-axis: y moves by tan(azimuth) x the depth error)
    rows = shape.any(axis=1)
    first = shape[rows].argmax(axis=1)
    last = shape.shape[1] - 1 - shape[rows, ::-1].argmax(axis=1)
    width = float(np.max(last - first + 1)) * footprint
    sigma = cfg.depth_noise_rel * 0.5 * z_med  # after the 3x3 median, ~half the sensor's sigma
    core = cv2.erode(pix.view(np.uint8), _VERTICAL, borderValue=0).view(bool)
    length = 0.0
    if core.sum() >= 3:  # flying pixels trail above/below an object in its own columns
        x_lo, x_hi = _trimmed(x[core], 0.05)
        length = float(np.sqrt(max((x_hi - x_lo) ** 2 - (3.29 * sigma) ** 2, 0.0)))
    # nearest surface: x averaged over k x k in-component neighbours (noise / k), 2nd percentile
    # of the points inside the corridor (the AGV meets the object where it enters the corridor)
    k = 5 if n >= 25 else 3
    den = cv2.blur(pix.astype(np.float32), (k, k), borderType=cv2.BORDER_CONSTANT)
    num = cv2.blur(np.where(pix, x, 0.0).astype(np.float32), (k, k),
                   borderType=cv2.BORDER_CONSTANT)  # fmt: skip
    in_corr = pix & (np.abs(y) <= cfg.corridor_half_width_m)
    n_in = int(in_corr.sum())
    smooth = in_corr & (den >= 0.5)
    if smooth.any():
        xs_near = num[smooth] / den[smooth]
    else:
        xs_near = x[in_corr if n_in else pix]
    distance = float(np.percentile(xs_near, 2)) if len(xs_near) >= 10 else float(xs_near.min())
    inside = n_in >= min(3, n)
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
        salient=salient,
    )
    return obs, inside
