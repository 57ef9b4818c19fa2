"""Analytic ray casting of the synthetic aisle's primitives: boxes, balls and capped rods.

Vectorised over rays in the style of ``pickpoint.rgbd.toyscene``: one origin ``o`` (3,) and
directions ``d`` (N, 3) in the AGV/world frame (x forward, y left, z up, metres), scaled so that
the ray parameter ``t`` is the camera depth (z in the optical frame). Each ``intersect`` returns
``t`` (N,) float64 with ``inf`` for a miss and unit outward normals (N, 3). ``bounds`` is the
exact axis-aligned box of a primitive, from which the truth (nearest forward point, lateral
extent, height) of ``aisle_scene`` is taken.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Ball", "Box", "Rod", "Primitive", "bounds", "intersect", "nearest_x_in_band"]

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Box:
    """Box with its centre, full size (length along its heading, width, height) in metres and
    heading ``yaw`` (rad about +z, 0 = length along +x)."""

    center: Vec3
    size: Vec3
    yaw: float = 0.0


@dataclass(frozen=True)
class Ball:
    """Sphere: centre (m) and radius (m)."""

    center: Vec3
    radius: float


@dataclass(frozen=True)
class Rod:
    """Cylinder with flat caps from ``p0`` to ``p1`` (m), radius (m)."""

    p0: Vec3
    p1: Vec3
    radius: float


Primitive = Box | Ball | Rod


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def bounds(p: Primitive) -> tuple[np.ndarray, np.ndarray]:
    """Exact axis-aligned bounds ``(lo (3,), hi (3,))`` of a primitive, metres."""
    if isinstance(p, Ball):
        c = np.asarray(p.center, dtype=np.float64)
        return c - p.radius, c + p.radius
    if isinstance(p, Box):
        half = np.abs(_yaw_matrix(p.yaw)) @ (0.5 * np.asarray(p.size, dtype=np.float64))
        c = np.asarray(p.center, dtype=np.float64)
        return c - half, c + half
    p0, p1 = np.asarray(p.p0, dtype=np.float64), np.asarray(p.p1, dtype=np.float64)
    axis = (p1 - p0) / np.linalg.norm(p1 - p0)
    disc = p.radius * np.sqrt(np.clip(1.0 - axis**2, 0.0, 1.0))  # cap disc extent per axis
    return np.minimum(p0, p1) - disc, np.maximum(p0, p1) + disc


def nearest_x_in_band(p: Primitive, half_width: float) -> float:
    """Smallest x of the primitive's points with ``|y| <= half_width`` (``inf`` if none):
    exact for balls and boxes, for rods from ~15k surface samples (error well under 1 mm)."""
    if isinstance(p, Ball):
        cx, cy, _ = p.center
        off = max(abs(cy) - half_width, 0.0)
        return cx - math.sqrt(p.radius**2 - off**2) if off < p.radius else math.inf
    if isinstance(p, Box):
        R = _yaw_matrix(p.yaw)[:2, :2]
        hl, hw = 0.5 * p.size[0], 0.5 * p.size[1]
        corners = ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))
        poly = [np.asarray(p.center[:2]) + R @ np.array(c) for c in corners]
        for sign in (1.0, -1.0):  # clip the footprint to sign * y <= half_width
            out = []
            for a, b in zip(poly, poly[1:] + poly[:1], strict=True):
                ina, inb = sign * a[1] <= half_width, sign * b[1] <= half_width
                if ina:
                    out.append(a)
                if ina != inb:
                    t = (sign * half_width - a[1]) / (b[1] - a[1])
                    out.append(a + t * (b - a))
            poly = out
            if not poly:
                return math.inf
        return float(min(q[0] for q in poly))
    p0, p1 = np.asarray(p.p0), np.asarray(p.p1)
    axis = (p1 - p0) / np.linalg.norm(p1 - p0)
    u = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    s = np.linspace(0.0, 1.0, 200)[:, None, None]
    th = np.linspace(0.0, 2 * np.pi, 73)[None, :, None]
    ring = np.cos(th) * u + np.sin(th) * v
    side = p0 + s * (p1 - p0) + p.radius * ring
    rho = np.linspace(0.0, 1.0, 20)[:, None, None]
    caps = np.concatenate([c + p.radius * rho * ring for c in (p0, p1)])
    pts = np.concatenate([side.reshape(-1, 3), caps.reshape(-1, 3)])
    inside = np.abs(pts[:, 1]) <= half_width
    return float(pts[inside, 0].min()) if inside.any() else math.inf


def bounding_sphere(p: Primitive) -> tuple[np.ndarray, float]:
    """Centre (3,) and radius of a sphere enclosing the primitive (for image windows)."""
    lo, hi = bounds(p)
    return 0.5 * (lo + hi), float(0.5 * np.linalg.norm(hi - lo))


def intersect(p: Primitive, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit ``t`` (N,) (``inf`` = miss) and unit normals (N, 3) of rays ``o + t d``."""
    o = np.asarray(o, dtype=np.float64)
    d = np.asarray(d, dtype=np.float64)
    if isinstance(p, Ball):
        return _ball(p, o, d)
    if isinstance(p, Box):
        return _box(p, o, d)
    return _rod(p, o, d)


def _ball(p: Ball, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = np.asarray(p.center)
    oc = o - c
    a = np.einsum("ij,ij->i", d, d)
    b = d @ oc
    disc = b * b - a * (oc @ oc - p.radius**2)
    hit = disc >= 0
    t = np.full(len(d), np.inf)
    t[hit] = (-b[hit] - np.sqrt(disc[hit])) / a[hit]
    t[t <= 0] = np.inf
    n = (o + t[:, None] * d - c) / p.radius
    n[~np.isfinite(t)] = 0.0
    return t, n


def _box(p: Box, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    R = _yaw_matrix(p.yaw)
    ol = R.T @ (o - np.asarray(p.center))
    dl = d @ R  # rows: R^T d
    half = 0.5 * np.asarray(p.size)
    n = len(d)
    t0 = np.full(n, -np.inf)
    t_exit = np.full(n, np.inf)
    axis = np.zeros(n, np.int8)
    with np.errstate(divide="ignore", invalid="ignore"):
        for i in range(3):
            di = dl[:, i]
            t1 = (-half[i] - ol[i]) / di
            t2 = (half[i] - ol[i]) / di
            lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
            if abs(ol[i]) <= half[i]:  # rays parallel to this slab and inside it: no limit
                lo = np.where(di == 0, -np.inf, lo)
                hi = np.where(di == 0, np.inf, hi)
            nearer = lo > t0
            t0 = np.where(nearer, lo, t0)
            axis[nearer] = i
            t_exit = np.minimum(t_exit, hi)
    hit = (t0 <= t_exit) & (t0 > 0)
    t = np.where(hit, t0, np.inf)
    rows = np.arange(n)
    nl = np.zeros_like(d)
    nl[rows, axis] = -np.sign(dl[rows, axis])
    normal = nl @ R.T
    normal[~hit] = 0.0
    return t, normal


def _rod(p: Rod, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p0, p1 = np.asarray(p.p0), np.asarray(p.p1)
    length = float(np.linalg.norm(p1 - p0))
    a = (p1 - p0) / length
    oc = o - 0.5 * (p0 + p1)
    da = d @ a
    oa = float(oc @ a)
    d_perp = d - da[:, None] * a
    o_perp = oc - oa * a
    A = np.einsum("ij,ij->i", d_perp, d_perp)
    B = d_perp @ o_perp
    C = float(o_perp @ o_perp) - p.radius**2
    disc = B * B - A * C
    t_side = np.full(len(d), np.inf)
    ok = (disc >= 0) & (A > 1e-12)
    t_side[ok] = (-B[ok] - np.sqrt(disc[ok])) / A[ok]
    s = oa + t_side * da
    t_side[(np.abs(s) > 0.5 * length) | (t_side <= 0)] = np.inf
    t_cap = np.full(len(d), np.inf)
    cap_sign = np.zeros(len(d))
    with np.errstate(divide="ignore", invalid="ignore"):
        for sign in (-1.0, 1.0):
            tc = (sign * 0.5 * length - oa) / da
            q = o_perp + tc[:, None] * d_perp
            good = np.isfinite(tc) & (tc > 0) & (np.einsum("ij,ij->i", q, q) <= p.radius**2)
            better = good & (tc < t_cap)
            t_cap[better] = tc[better]
            cap_sign[better] = sign
    side = t_side <= t_cap
    t = np.where(side, t_side, t_cap)
    n = np.where(
        side[:, None],
        (o_perp + np.where(np.isfinite(t_side), t_side, 0.0)[:, None] * d_perp) / p.radius,
        cap_sign[:, None] * a,
    )
    n[~np.isfinite(t)] = 0.0
    return t, n
