"""Grasp points of a tomato from its skeleton by angle bisectors (seed 001 §3.5, Fig. 13).

Seed 001 §3.5 (last paragraph) turns the three fruit keypoints of §2.2 - p2 the calyx-fruit
union (top), p3 the fruit centre, p4 the bottom - into grasp points: the skeleton is converted
into unit vectors, their angle bisector (sum, normalised) is drawn from the centre with a length
"combined with the limitations of the tomato detection frame" (keypoints 5 and 6); a second
bisector step gives keypoints 7 and 8; keypoints 4, 7 and 8 are the grasp points and keypoint 1
(the pedicel) the cutting point. The paper gives no formula; our reading, value by value:

* u = (p2 - p3) / |p2 - p3| and v = (p4 - p3) / |p4 - p3|, pixels (corner origin, y down).
* b = :func:`angle_bisector` (u, v), the interior bisector; k5 = p3 + L b and k6 = p3 - L (b),
  i.e. k6 on the exterior bisector -b. A straight fruit (u = -v) has no interior bisector: b is
  then u rotated by +90 deg (documented side, see :func:`angle_bisector`), so k5 and k6 are the
  fruit's two flanks. For a bent fruit k5 lies on the concave side; as a fruit's bend changes
  side, the labels k5 / k6 (and k7 / k8) swap, the set of points does not jump.
* Length: ``L(d) = inset * min(ray_box_distance(p3, d, box), r)`` with the fruit radius
  ``r = (|p2 - p3| + |p4 - p3|) / 2`` - bounded by the tomato's box as the paper says, and by the
  fruit itself where the box is loose. ``inset`` < 1 (default :data:`DEFAULT_INSET` = 0.85, our
  choice; the paper gives none) puts the fingertips on the fruit, not on its silhouette edge,
  where the depth of an RGB-D camera mixes fruit and background.
* Second step: k7 = p3 + L(d7) d7 with d7 = bisector(b, v) (between the directions to k5 and to
  the bottom), k8 likewise with d8 = bisector(-b, v): at 45 deg below the flanks of an upright
  fruit.
* Grasp points: ``grasp_1`` = keypoint 4, the bottom moved by the same inset towards the centre
  (``p3 + inset (p4 - p3)``), ``grasp_2`` = k7, ``grasp_3`` = k8. The cut point is p1, not
  computed here (:mod:`pickpoint.pipeline.methods.tmppd`).

Keypoints outside the box: seed 001 §2.2 constrains every labelled keypoint to its box, so p2
and p4 are first clipped into the box (a top or bottom predicted a few pixels past the box edge
is regression noise). The centre p3 is not moved: a centre outside (or on the edge of) its box
means the skeleton is wrong, and no grasp points are given. Missing (NaN) or degenerate input
(an arm ``|p2 - p3|`` or ``|p4 - p3|`` shorter than ``min_arm_px`` after clipping) also gives
none: ``None`` from :func:`grasp_points`, NaN rows from :func:`grasp_points_batch`; a NaN never
leaks out of a returned :class:`GraspPoints`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pickpoint.errors import ConfigError, ShapeError

__all__ = [
    "DEFAULT_INSET",
    "GRASP_FIELDS",
    "GraspPoints",
    "angle_bisector",
    "clip_to_box",
    "grasp_points",
    "grasp_points_batch",
    "ray_box_distance",
]

#: Fraction of the bounded length at which the points are placed (our choice, see the module).
DEFAULT_INSET = 0.85
#: Shortest skeleton arm (pixels) that still gives a direction.
MIN_ARM_PX = 1.0
#: Tolerance on |u^ + v^| (about the angle in radians from anti-parallel) of :func:`angle_bisector`.
COLLINEAR_TOL = 1e-6
#: Order of the points in :meth:`GraspPoints.as_array` and :func:`grasp_points_batch`.
GRASP_FIELDS = ("k5", "k6", "k7", "k8", "grasp_1", "grasp_2", "grasp_3")


def _vectors(name: str, value, width: int = 2) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim < 1 or arr.shape[-1] != width:
        raise ShapeError(f"{name} must have shape (..., {width}), got {arr.shape}")
    return arr


def _unit(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 2) -> unit vectors (NaN for zero or non-finite rows) and their norms (...,)."""
    n = np.linalg.norm(a, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = a / n[..., None]
    u[~(np.isfinite(n) & (n > 0))] = np.nan
    return u, n


def _rot90(u: np.ndarray) -> np.ndarray:
    """(x, y) -> (-y, x): +90 deg in the image's own axes (x right, y down), clockwise on screen."""
    return np.stack([-u[..., 1], u[..., 0]], axis=-1)


def angle_bisector(u, v, tol: float = COLLINEAR_TOL) -> np.ndarray:
    """Unit bisector of the angle between 2D directions ``u`` and ``v`` (seed 001 §3.5).

    Each is normalised, the two are summed and the sum normalised. When ``u`` and ``v`` are
    anti-parallel within ``tol`` (``|u^ + v^| < tol``, about the angle in radians from
    anti-parallel) the sum has no direction: the result is then ``u^`` rotated by +90 deg,
    ``(x, y) -> (-y, x)`` in the image axes (x right, y down), i.e. clockwise as seen on screen -
    for a fruit whose top is straight up it points right. Parallel ``u``, ``v`` give ``u^``.

    Args:
        u, v: (..., 2) directions (any length, broadcastable).
        tol: anti-parallel tolerance.

    Returns:
        (..., 2) float64 unit vectors; NaN where ``u`` or ``v`` is zero or not finite.

    Example:
        >>> angle_bisector([0, -1], [2, 0]).round(4).tolist()  # up and right: up-right
        [0.7071, -0.7071]
        >>> angle_bisector([0, -1], [0, 3]).tolist()  # anti-parallel: up rotated by +90 deg
        [1.0, 0.0]
        >>> angle_bisector([1, 1], [2, 2]).round(4).tolist()  # parallel: u
        [0.7071, 0.7071]
    """
    uh, _ = _unit(_vectors("u", u))
    vh, _ = _unit(_vectors("v", v))
    s, ns = _unit(uh + vh)
    anti = np.isfinite(ns) & (ns < tol)
    return np.where(anti[..., None], _rot90(uh), s)


def ray_box_distance(origin, direction, xyxy) -> np.ndarray:
    """Distance (pixels) from a point inside a box along a direction to the box's edge.

    Args:
        origin: (..., 2) points ``x, y`` inside or on the box (corner-origin pixels).
        direction: (..., 2) directions; normalised here, so the result is a Euclidean length.
        xyxy: (..., 4) boxes ``x0, y0, x1, y1``.

    Returns:
        (...,) float64 distance >= 0; 0 for a point on the edge looking out; NaN for an origin
        outside the box, a zero direction or non-finite input.

    Example:
        >>> float(ray_box_distance([100, 100], [1, 0], [70, 70, 130, 130]))
        30.0
        >>> round(float(ray_box_distance([100, 100], [1, 1], [70, 70, 130, 130])), 3)  # 30 sqrt 2
        42.426
        >>> float(ray_box_distance([100, 100], [-3, 0], [70, 70, 130, 130]))
        30.0
    """
    o = _vectors("origin", origin)
    d, _ = _unit(_vectors("direction", direction))
    b = _vectors("xyxy", xyxy, 4)
    lo, hi = b[..., :2], b[..., 2:]
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(d > 0, (hi - o) / d, np.where(d < 0, (lo - o) / d, np.inf))
    dist = np.min(t, axis=-1)
    inside = np.all((o >= lo) & (o <= hi), axis=-1)
    ok = inside & np.all(np.isfinite(d), axis=-1) & np.all(np.isfinite(b), axis=-1)
    return np.where(ok, dist, np.nan)


def clip_to_box(points, xyxy) -> np.ndarray:
    """Points clipped into their boxes (seed 001 §2.2: keypoints lie within their box).

    Args: points (..., 2); xyxy (..., 4) broadcastable. Returns (..., 2) float64 (NaN stays NaN).

    Example:
        >>> clip_to_box([[100, 140], [60, 100]], [70, 70, 130, 130]).tolist()
        [[100.0, 130.0], [70.0, 100.0]]
    """
    p = _vectors("points", points)
    b = _vectors("xyxy", xyxy, 4)
    return np.clip(p, b[..., :2], b[..., 2:])


@dataclass(frozen=True)
class GraspPoints:
    """The constructed points of one tomato (seed 001 Fig. 13), each (2,) float64 pixels,
    corner origin, read-only: k5, k6 (first bisector step), k7, k8 (second step), and the
    grasp points ``grasp_1`` (keypoint 4, the inset bottom), ``grasp_2`` (= k7), ``grasp_3``
    (= k8)."""

    k5: np.ndarray
    k6: np.ndarray
    k7: np.ndarray
    k8: np.ndarray
    grasp_1: np.ndarray
    grasp_2: np.ndarray
    grasp_3: np.ndarray

    def __post_init__(self) -> None:
        for name in GRASP_FIELDS:
            arr = np.array(getattr(self, name), dtype=np.float64).reshape(2)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    def as_array(self) -> np.ndarray:
        """(7, 2) float64 in :data:`GRASP_FIELDS` order."""
        return np.stack([getattr(self, name) for name in GRASP_FIELDS])


def _check_params(inset: float, min_arm_px: float) -> None:
    if isinstance(inset, bool) or not isinstance(inset, int | float) or not 0 < inset <= 1:
        raise ConfigError(f"grasp points: inset must be in (0, 1], got {inset!r}")
    if isinstance(min_arm_px, bool) or not isinstance(min_arm_px, int | float) or min_arm_px <= 0:
        raise ConfigError(f"grasp points: min_arm_px must be > 0 pixels, got {min_arm_px!r}")


def grasp_points_batch(
    p2, p3, p4, boxes, inset: float = DEFAULT_INSET, min_arm_px: float = MIN_ARM_PX
) -> np.ndarray:
    """:func:`grasp_points` for N tomatoes at once (the rule of the module docstring).

    Args:
        p2, p3, p4: (N, 2) top (calyx), centre and bottom keypoints, pixels; NaN where missing.
        boxes: (N, 4) tomato boxes ``x0, y0, x1, y1`` (NaN rows: missing).
        inset: fraction in (0, 1] of the bounded length.
        min_arm_px: shortest usable skeleton arm, pixels.

    Returns:
        (N, 7, 2) float64 points in :data:`GRASP_FIELDS` order; a row is all NaN where its
        tomato has missing or degenerate input (or its centre lies outside its box).

    Raises:
        ShapeError: wrong shapes or an inverted box (x1 < x0 or y1 < y0).
        ConfigError: ``inset`` or ``min_arm_px`` out of range.

    Example:
        >>> pts = grasp_points_batch([[100, 70], [np.nan, np.nan]], [[100, 100]] * 2,
        ...                          [[100, 130]] * 2, [[70, 70, 130, 130]] * 2)
        >>> pts.shape, pts[0, :2].tolist(), bool(np.isnan(pts[1]).all())
        ((2, 7, 2), [[125.5, 100.0], [74.5, 100.0]], True)
    """
    _check_params(inset, min_arm_px)
    p2, p3, p4 = (_vectors(n, p) for n, p in (("p2", p2), ("p3", p3), ("p4", p4)))
    b = _vectors("boxes", boxes, 4)
    if b.ndim != 2 or not p2.shape == p3.shape == p4.shape == (b.shape[0], 2):
        raise ShapeError(
            f"grasp_points_batch: p2, p3, p4 must be (N, 2) and boxes (N, 4), got {p2.shape}, "
            f"{p3.shape}, {p4.shape} and {b.shape}"
        )
    inverted = (b[:, 2] < b[:, 0]) | (b[:, 3] < b[:, 1])
    if inverted.any():
        i = int(np.argmax(inverted))
        raise ShapeError(f"grasp_points_batch: boxes[{i}] = {b[i].tolist()} must have x0 <= x1 "
                         "and y0 <= y1")  # fmt: skip
    lo, hi = b[:, :2], b[:, 2:]
    finite = np.all(np.isfinite(np.hstack([p2, p3, p4, b])), axis=1)
    centre_inside = np.all((p3 > lo) & (p3 < hi), axis=1)
    c2, c4 = clip_to_box(p2, b), clip_to_box(p4, b)
    u, l2 = _unit(c2 - p3)
    v, l4 = _unit(c4 - p3)
    valid = finite & centre_inside & (l2 >= min_arm_px) & (l4 >= min_arm_px)
    radius = (l2 + l4) / 2.0

    def along(d: np.ndarray) -> np.ndarray:
        length = inset * np.minimum(ray_box_distance(p3, d, b), radius)
        return p3 + length[:, None] * d

    bis = angle_bisector(u, v)
    k7 = along(angle_bisector(bis, v))
    k8 = along(angle_bisector(-bis, v))
    g1 = p3 + inset * (c4 - p3)
    out = np.stack([along(bis), along(-bis), k7, k8, g1, k7, k8], axis=1)
    valid &= np.all(np.isfinite(out), axis=(1, 2))
    out[~valid] = np.nan
    return out


def grasp_points(
    p2, p3, p4, box_xyxy, inset: float = DEFAULT_INSET, min_arm_px: float = MIN_ARM_PX
) -> GraspPoints | None:
    """Keypoints 5-8 and the three grasp points of one tomato (seed 001 §3.5, Fig. 13).

    Args:
        p2, p3, p4: (2,) top (calyx-fruit union), centre and bottom keypoints, pixels.
        box_xyxy: (4,) the tomato's box.
        inset: fraction in (0, 1] of the bounded length (default 0.85, see the module).
        min_arm_px: shortest usable skeleton arm, pixels.

    Returns:
        :class:`GraspPoints`, or ``None`` when a keypoint is missing (NaN), an arm is shorter
        than ``min_arm_px`` (p2 or p4 on the centre) or the centre lies outside the box.

    Example: an upright fruit, centre (100, 100), radius 30 px in a tight box; the flanks lie at
    0.85 x 30 = 25.5 px, the second-step points at 45 deg below them, the bottom grasp point at
    0.85 x 30 below the centre:

        >>> g = grasp_points([100, 70], [100, 100], [100, 130], [70, 70, 130, 130])
        >>> g.k5.tolist(), g.k6.tolist(), g.grasp_1.tolist()
        ([125.5, 100.0], [74.5, 100.0], [100.0, 125.5])
        >>> g.grasp_2.round(3).tolist(), g.grasp_3.round(3).tolist()  # 100 +- 25.5 / sqrt 2
        ([118.031, 118.031], [81.969, 118.031])
        >>> grasp_points([100, 100], [100, 100], [100, 130], [70, 70, 130, 130]) is None
        True
    """
    rows = [np.asarray(p, np.float64) for p in (p2, p3, p4)]
    box = np.asarray(box_xyxy, np.float64)
    if any(r.shape != (2,) for r in rows) or box.shape != (4,):
        raise ShapeError(
            f"grasp_points: p2, p3, p4 must be (2,) and box_xyxy (4,), got "
            f"{[r.shape for r in rows]} and {box.shape}"
        )
    out = grasp_points_batch(*(r[None] for r in rows), box[None], inset, min_arm_px)[0]
    if not np.isfinite(out).all():
        return None
    return GraspPoints(*out)
