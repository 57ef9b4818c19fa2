"""Depth-only geometry of single cherry-tomato targets (seed 002 §2.2.4, Eq. 10, §2.4).

What a seed 002 detection box needs from the depth image: its Classness (Eq. 10,
:func:`classness`) and the fruit's diameter and 3D centre (:func:`fruit_geometry`; §2.4 opens the
fingers about 1 cm wider than the target's diameter). Depth (H, W) in millimetres, 0 = no
reading; boxes (N, 4) ``x0, y0, x1, y1`` in corner-origin pixels, pixel (u, v) covering
``[u, u + 1) x [v, v + 1)`` and belonging to a box when its centre does; ``back_project`` takes
pixel-centre coordinates, ``u = x - 0.5``. 3D in metres, camera optical frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pickpoint.errors import ConfigError, ShapeError
from pickpoint.rgbd.camera import Intrinsics
from pickpoint.rgbd.geometry import back_project

__all__ = [
    "FRUIT_METHODS",
    "ClassnessTerms",
    "FruitGeometry",
    "classness",
    "classness_terms",
    "fruit_geometry",
]

Z_MIN_MM, Z_MAX_MM = 300.0, 1000.0  # seed 002 §2.2.2: d_L, d_H = 30 and 100 cm
PERCENTILE = 25.0  # Z_p: on the fruit's front surface even for a loose box (see classness)
BAND_MM = 15.0  # the largest cherry-tomato radius (seed 000 §2.1: 10-15 mm)
FRUIT_METHODS = ("sphere", "cone", "box")
_CENTRAL = 0.6  # pixels within this fraction of the image radius give the centre depth
_MIN_FIT_POINTS = 20
_RADIUS_M = (0.003, 0.060)  # plausible fitted radius, else the sphere fit falls back
_GN_STEPS = 8
_SILHOUETTE = 1.5  # the fit takes pixels within 1.5 image radii of the cone's sphere ...
_BEHIND_M = 0.005  # ... and at most 5 mm behind its visible rim
_AGREE = 0.3  # a fit whose radius or centre moves more than 30 % of r0 falls back


@dataclass(frozen=True)
class ClassnessTerms:
    """Per-box parts of seed 002 Eq. 10, each (N,), ``score = term_area + term_depth``.

    ``z_p_mm`` (float32, NaN: no reading), ``area_px`` (A_d) and ``box_area_px`` (w h, the box
    clipped to the image; int64), ``term_area = A_d / (2 w h)`` and ``term_depth`` (clipped to
    [0, 1/2]), ``score`` (0 where Z_p is NaN or outside [Z_min, Z_max]); see :func:`classness`.
    """

    z_p_mm: np.ndarray
    area_px: np.ndarray
    box_area_px: np.ndarray
    term_area: np.ndarray
    term_depth: np.ndarray
    score: np.ndarray


@dataclass(frozen=True)
class FruitGeometry:
    """Sphere estimates of N fruits, float64 metres, NaN where unknown (no depth, bad box).

    ``centre_xyz_m`` (N, 3) in the camera optical frame, ``diameter_m`` (N,),
    ``surface_depth_m`` (N,) the depth of the nearest point ``Z_c - r``, ``method_used`` the
    estimator behind each row ("" where unknown; "cone" where the sphere fit fell back).
    """

    centre_xyz_m: np.ndarray
    diameter_m: np.ndarray
    surface_depth_m: np.ndarray
    method_used: tuple[str, ...]


def _depth(depth_mm: np.ndarray) -> np.ndarray:
    d = np.asarray(depth_mm)
    if d.ndim != 2 or d.dtype.kind not in "uif":
        raise ShapeError(f"depth_mm must be a numeric (H, W) array, got {d.shape} {d.dtype}")
    return d


def _boxes(boxes: np.ndarray) -> np.ndarray:
    b = np.asarray(boxes, dtype=np.float64)
    b = b.reshape(0, 4) if b.shape == (0,) else b
    if b.ndim != 2 or b.shape[1] != 4:
        raise ShapeError(f"boxes must have shape (N, 4) x0, y0, x1, y1, got {np.shape(boxes)}")
    bad = np.flatnonzero(~np.isfinite(b).all(1) | (b[:, 2] < b[:, 0]) | (b[:, 3] < b[:, 1]))
    if bad.size:
        raise ShapeError(
            f"boxes must be finite x0, y0, x1, y1 with x1 >= x0 and y1 >= y0 (xyxy, not xywh); "
            f"row {bad[0]} is {b[bad[0]].tolist()}"
        )
    return b


def _params(percentile: float, band_mm: float) -> None:
    if not 0.0 <= float(percentile) <= 100.0:
        raise ConfigError(f"percentile must be in [0, 100], got {percentile!r}")
    if not float(band_mm) > 0.0:
        raise ConfigError(f"band_mm must be > 0 mm, got {band_mm!r}")


def _pixels(depth: np.ndarray, box: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Pixel-centre u, v and depth (mm) of the box's valid readings, and the box's pixel count."""
    h, w = depth.shape
    c0, c1 = (int(np.clip(np.ceil(x - 0.5), 0, w)) for x in (box[0], box[2]))
    r0, r1 = (int(np.clip(np.ceil(y - 0.5), 0, h)) for y in (box[1], box[3]))
    z = depth[r0:r1, c0:c1].astype(np.float64)
    valid = np.isfinite(z) & (z > 0)
    v, u = np.nonzero(valid)
    return u + float(c0), v + float(r0), z[valid], (r1 - r0) * (c1 - c0)


def classness_terms(
    depth_mm: np.ndarray,
    boxes: np.ndarray,
    z_min_mm: float = Z_MIN_MM,
    z_max_mm: float = Z_MAX_MM,
    percentile: float = PERCENTILE,
    band_mm: float = BAND_MM,
) -> ClassnessTerms:
    """The parts of seed 002 Eq. 10 per box; see :func:`classness` for the reading."""
    depth, b = _depth(depth_mm), _boxes(boxes)
    _params(percentile, band_mm)
    if not float(z_min_mm) < float(z_max_mm):
        raise ConfigError(f"z_min_mm must be < z_max_mm, got {z_min_mm!r} and {z_max_mm!r}")
    n = b.shape[0]
    z_p, area, box_area = np.full(n, np.nan), np.zeros(n, np.int64), np.zeros(n, np.int64)
    for i in range(n):
        _, _, z, box_area[i] = _pixels(depth, b[i])
        if z.size:
            z_p[i] = np.percentile(z, percentile)
            area[i] = np.count_nonzero(np.abs(z - z_p[i]) <= band_mm)
    term_area = area / (2.0 * np.maximum(box_area, 1))
    term_depth = 0.5 * np.clip(1.0 - (z_p - z_min_mm) / (z_max_mm - z_min_mm), 0.0, 1.0)
    score = np.where((z_p >= z_min_mm) & (z_p <= z_max_mm), term_area + term_depth, 0.0)
    f32 = [a.astype(np.float32) for a in (z_p, term_area, term_depth, score)]
    return ClassnessTerms(f32[0], area, box_area, f32[1], f32[2], f32[3])


def classness(
    depth_mm: np.ndarray,
    boxes: np.ndarray,
    z_min_mm: float = Z_MIN_MM,
    z_max_mm: float = Z_MAX_MM,
    percentile: float = PERCENTILE,
    band_mm: float = BAND_MM,
) -> np.ndarray:
    """Classness of detection boxes from depth alone, seed 002 §2.2.5 (3) Eq. 10.

    ``P_class = A_d / (2 w h) + (1 - (Z_top - A_d) / (Z_max - Z_min)) / 2`` leaves Z_top
    undefined and subtracts an area from a depth. Our reading, term by term:

    * Z_p (seed 002 §2.2.4, Fig. 7): the ``percentile``-th percentile of the valid depths in
      the box. Default 25: a fruit fills pi/4 = 79 % of its tight box (65 % of one 10 % larger
      each way) in front of the background, so the lowest quarter of the depths is on its front
      surface, where a sphere's depth histogram peaks; a 10th percentile follows noise and
      flying pixels towards the camera.
    * A_d, "the area with depth d = Z_p": the box pixels with ``|d - Z_p| <= band_mm``. Equal
      integer millimetres would count a few noisy pixels; the band (default 15 mm, one large
      cherry-tomato radius) counts the object at Z_p, so ``A_d / (2 w h)`` is half the fraction
      of the box it fills, in [0, 1/2] (pi/8 for a whole sphere in its tight box).
    * "Z_top - A_d" is read as ``Z_p - Z_min``, the depth of the top of the CDF at p within the
      working range: ``(1 - (Z_p - Z_min) / (Z_max - Z_min)) / 2`` in [0, 1/2], so nearer fruit
      (the robot picks the closest one, §2.4) score higher. Z_top as the box's deepest reading
      would penalise a fruit standing out from its background, the opposite of a class score.

    w h is the box clipped to the image. A box with no pixel in the image, no valid reading
    (0 = none) or Z_p outside ``[z_min_mm, z_max_mm]`` scores 0: it cannot be a target in the
    working range. :func:`classness_terms` returns the parts.

    Args: depth_mm (H, W); boxes (N, 4); z_min_mm, z_max_mm: Z_min, Z_max, by default seed 002
    §2.2.2's d_L, d_H (300, 1000 mm). Returns (N,) float32 in [0, 1].

    Example: a 4 x 4 box, 12 fruit pixels at 500 mm, 2 at 505, 2 background at 900. Z_p (25th
    percentile) = 500; A_d = 14 pixels within 15 mm; 14 / 32 + (1 - 200 / 700) / 2
    = 0.4375 + 0.3571 = 0.7946:

        >>> d = np.array([[500] * 4] * 3 + [[505, 505, 900, 900]], np.uint16)
        >>> round(float(classness(d, [[0, 0, 4, 4]], 300, 1000)[0]), 4)
        0.7946
    """
    return classness_terms(depth_mm, boxes, z_min_mm, z_max_mm, percentile, band_mm).score


Arr = np.ndarray
Fit = tuple[np.ndarray, float] | None  # (centre (3,) m, radius m); u, v pixel centres, z metres


def _rays(u: np.ndarray, v: np.ndarray, k: Intrinsics) -> np.ndarray:
    e = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], axis=1)
    return e / np.linalg.norm(e, axis=1, keepdims=True)


def _box_fit(u: Arr, v: Arr, z: Arr, box: Arr, k: Intrinsics) -> Fit:
    """'box': larger side s, small-angle disc ``s = 2 r f / Z_c``, centre on the box centre."""
    w, h = box[2] - box[0], box[3] - box[1]
    s, f = (w, k.fx) if w >= h else (h, k.fy)
    uc, vc = (box[0] + box[2]) / 2 - 0.5, (box[1] + box[3]) / 2 - 0.5
    if s <= 0:
        return None
    t = s / (2.0 * f)  # r = t Z_c
    rho2 = ((u - uc) ** 2 + (v - vc) ** 2) / (s / 2) ** 2
    sel = rho2 <= _CENTRAL**2
    if not sel.any():
        return None
    zc = float(np.median(z[sel] / (1.0 - t * np.sqrt(1.0 - rho2[sel]))))
    return back_project([[uc, vc]], [zc], k)[0], t * zc


def _cone_fit(u: Arr, v: Arr, z: Arr, box: Arr, k: Intrinsics) -> Fit:
    """'cone': the box edges as planes tangent to the sphere, the depth fixes the scale."""
    rows = []
    for x, c, fl, sign, lim, col in (
        (box[0], k.cx, k.fx, -1, 0, 0), (box[2], k.cx, k.fx, 1, k.width, 0),
        (box[1], k.cy, k.fy, -1, 0, 1), (box[3], k.cy, k.fy, 1, k.height, 1),
    ):  # fmt: skip
        if x == lim:
            continue  # an edge on the image border is not a tangent
        m = (x - 0.5 - c) / fl  # the plane through the camera and this box edge: a = m z
        q = np.hypot(1.0, m)
        row = [0.0, 0.0, -m / q, sign]
        row[col] = 1.0 / q
        rows.append(row)  # signed distance of the centre from the plane = -sign r
    if len(rows) < 3:
        return None
    x = np.linalg.svd(np.asarray(rows))[2][-1]
    x = -x if x[2] < 0 else x
    cdir, sinb = x[:3] / np.linalg.norm(x[:3]), x[3] / np.linalg.norm(x[:3])
    if not 0.0 < sinb < 0.5:
        return None
    e = _rays(u, v, k)
    cosg = e @ cdir
    sin2g = 1.0 - cosg**2
    sel = sin2g <= (_CENTRAL * sinb) ** 2
    if not sel.any():
        return None
    g = e[sel, 2] * (cosg[sel] - np.sqrt(sinb**2 - sin2g[sel]))  # Z_i / D on the sphere
    dist = float(np.median(z[sel] / g))
    return dist * cdir, dist * sinb


def _sphere_fit(u: Arr, v: Arr, z: Arr, k: Intrinsics, prior: Fit, z_p: float, band: float) -> Fit:
    """'sphere': algebraic (Kasa) start, then robust Gauss-Newton on the depth residuals."""
    if prior is None:
        return None
    c0, r0 = prior
    d0 = np.linalg.norm(c0)
    cos_max = np.sqrt(1.0 - min((_SILHOUETTE * r0 / d0) ** 2, 1.0))
    z_back = c0[2] + r0 * np.hypot(c0[0], c0[1]) / d0 + _BEHIND_M  # the visible rim's deepest
    sel = (_rays(u, v, k) @ (c0 / d0) >= cos_max) & (z <= z_back) & (np.abs(z * 1e3 - z_p) <= band)
    if np.count_nonzero(sel) < _MIN_FIT_POINTS:
        return None
    e = np.stack([(u[sel] - k.cx) / k.fx, (v[sel] - k.cy) / k.fy, np.ones(sel.sum())], axis=1)
    z, p = z[sel], e * z[sel, None]  # rays with e_z = 1: a hit at distance t has depth t
    a = np.hstack([2.0 * p, np.ones((len(p), 1))])
    sol = np.linalg.lstsq(a, np.sum(p**2, axis=1), rcond=None)[0]
    c, r = sol[:3], np.sqrt(max(sol[3] + sol[:3] @ sol[:3], 0.0))
    ee = np.sum(e * e, axis=1)
    for _ in range(_GN_STEPS):
        ec = e @ c
        disc = ec**2 - ee * (c @ c - r * r)
        hit = disc > 0  # rays that meet the current sphere
        if np.count_nonzero(hit) < _MIN_FIT_POINTS:
            return None
        sq = np.sqrt(np.maximum(disc[hit], (0.2 * r) ** 2 * ee[hit]))  # tame grazing rays
        eh, ech, eeh = e[hit], ec[hit, None], ee[hit, None]
        res = z[hit] - (ec[hit] - sq) / eeh[:, 0]
        jac = np.hstack([(eh - (ech * eh - eeh * c) / sq[:, None]) / eeh, -r / sq[:, None]])
        scale = 1.4826 * np.median(np.abs(res)) + 1e-4  # Huber weights at 2 robust sigma
        w = np.sqrt(np.minimum(1.0, 2.0 * scale / np.maximum(np.abs(res), 1e-12)))
        step = np.linalg.lstsq(jac * w[:, None], res * w, rcond=None)[0]
        c, r = c + step[:3], r + step[3]
    if not (np.isfinite(r) and _RADIUS_M[0] <= r <= _RADIUS_M[1] and c[2] > r):
        return None
    if abs(r / r0 - 1.0) > _AGREE or np.linalg.norm(c - c0) > _AGREE * r0:
        return None
    return c, float(r)


def fruit_geometry(
    depth_mm: np.ndarray,
    boxes: np.ndarray,
    intrinsics: Intrinsics,
    method: str = "sphere",
    percentile: float = PERCENTILE,
    band_mm: float = BAND_MM,
) -> FruitGeometry:
    """Diameter and centre of spherical fruits from their boxes and the depth (seed 002 §2.4).

    Boxes are clipped to the image. "box" and "cone" take the scale as the median of per-pixel
    estimates over the central pixels (within 0.6 of the fruit's image radius): robust to holes,
    a leaf over part of the fruit, and free of the noise bias of a low percentile.

    * ``"box"``: on the optical axis a sphere's image is a disc of diameter
      ``s = 2 f tan(beta)``, ``sin(beta) = r / Z_c``; with ``tan ~ sin`` (small angle)
      ``s = 2 r f / Z_c``, i.e. ``r = s Z_f / (2 f - s)`` with ``Z_f = Z_c - r``. s is the box's
      larger side (robust to one truncated side). A central pixel ``rho`` image radii from the
      box centre lies ``r sqrt(1 - rho^2)`` in front of the centre, so each gives
      ``Z_c = z / (1 - t sqrt(1 - rho^2))``, ``t = s / (2 f)``; the centre is the box centre
      back-projected at Z_c. The small-angle error is ``1 / cos(beta) - 1`` of r: 0.13 %
      (0.04 mm in diameter) for a 30 mm fruit at 0.3 m. Off-axis the image is an ellipse
      stretched away from the principal point, and the larger side overestimates the diameter
      by up to ``1 / cos(alpha)`` at ``alpha`` off-axis (+12 % at 27 deg).
    * ``"cone"``: the exact version anywhere in the image. Each box edge and the camera centre
      span a plane tangent to the sphere, ``n_j . C = -+ r`` (unit normal n_j); the four edges
      (three when one lies on the image border) give the viewing cone, unit axis c and
      ``sin(beta) = r / |C|``, as the SVD null vector of that linear system. A pixel's unit ray
      at angle gamma to c meets the sphere at distance
      ``|C| (cos(gamma) - sqrt(sin^2(beta) - sin^2(gamma)))``, so each central pixel's depth
      gives |C|; ``C = |C| c``, ``r = |C| sin(beta)``. A 1 px box error costs ``Z / f`` (0.8 mm
      at 0.5 m) in diameter.
    * ``"sphere"`` (default): a least-squares sphere through the back-projected pixels that
      the "cone" estimate says can be the fruit (rays within 1.5 of its image radius, depth
      within ``band_mm`` of the ``percentile``-th depth and no deeper than its visible rim
      + 5 mm). Start: the algebraic fit ``|p|^2 = 2 c . p + r^2 - |c|^2`` (Kasa, IEEE Trans.
      Instrum. Meas. 25(1), 1976); then 8 Gauss-Newton steps on the depth residual along each
      pixel's ray with Huber weights. The sensor's noise is along the ray: fitting the
      geometric distance ``|p - c| - r`` instead shrinks a 24 mm sphere by 0.6 mm at 1 mm depth
      noise and 2 mm at 2 mm. Falls back to "cone" (``method_used``) with fewer than 20
      points, a radius outside 3-60 mm, or a radius or centre more than 30 % of r from the
      cone's (a neighbour fruit or leaf among the pixels: 1 in 5 fruits in our study).

    The default comes from ``scripts/fruit_geometry_study.py`` on pickpoint's synthetic scenes
    (docs/decisions.md): with boxes 1 px off, as a detector's are, "sphere" has 2-5x lower
    median diameter error than "cone" (0.3-0.4 mm against 0.6-2 mm) and the lowest
    90th-percentile centre error; with pixel-exact boxes "cone" has the lighter tail.

    Args: depth_mm (H, W) of the intrinsics' size; boxes (N, 4); method in ``FRUIT_METHODS``;
    percentile, band_mm: the fruit-surface band of the sphere fit (as in :func:`classness`).

    Example: a 25 mm fruit 0.5 m ahead (orthographic depth, enough for an example):

        >>> K = Intrinsics(600, 600, 319.5, 239.5, 640, 480)
        >>> v, u = np.mgrid[:480, :640]
        >>> q = 1 - ((u - K.cx) ** 2 + (v - K.cy) ** 2) / 15**2  # 15 px image radius
        >>> d = np.where(q > 0, 500 - 12.5 * np.sqrt(q.clip(0)), 900).round().astype(np.uint16)
        >>> g = fruit_geometry(d, [[305, 225, 335, 255]], K)
        >>> round(float(g.centre_xyz_m[0, 2]), 3), round(float(g.diameter_m[0]), 3), g.method_used
        (0.5, 0.025, ('sphere',))
    """
    depth, b = _depth(depth_mm), _boxes(boxes)
    intrinsics.check_image(depth.shape, "depth_mm")
    _params(percentile, band_mm)
    if method not in FRUIT_METHODS:
        raise ConfigError(f"method must be one of {FRUIT_METHODS}, got {method!r}")
    n = b.shape[0]
    centre, radius, used = np.full((n, 3), np.nan), np.full(n, np.nan), [""] * n
    lim = np.array([intrinsics.width, intrinsics.height] * 2, np.float64)
    for i in range(n):
        box = np.clip(b[i], 0.0, lim)
        u, v, z_mm, _ = _pixels(depth, box)
        z = z_mm * 1e-3
        if not z.size:
            continue
        name = "box" if method == "box" else "cone"
        out = (_box_fit if name == "box" else _cone_fit)(u, v, z, box, intrinsics)
        if method == "sphere":
            zp = np.percentile(z_mm, percentile)
            fit = _sphere_fit(u, v, z, intrinsics, out, zp, band_mm)
            out, name = (out, name) if fit is None else (fit, "sphere")
        if out is not None:
            centre[i], radius[i], used[i] = out[0], out[1], name
    return FruitGeometry(centre, 2.0 * radius, centre[:, 2] - radius, tuple(used))
