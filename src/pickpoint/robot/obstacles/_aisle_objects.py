"""Objects of the synthetic aisle: the dropped things, vines and people, and floor patches.

Builders take the truth quantities directly: ``distance_m`` is the forward (x) position of the
object's nearest point, ``lateral_m`` the y of its centre (AGV frame, metres, y left). The
random draws (``random_drop``, ``random_vine``) keep dropped objects out of the 1.6-2 cm size
band (see :mod:`pickpoint.robot.obstacles.aisle_scene`).
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass

import numpy as np

from pickpoint.robot.obstacles._raycast import Ball, Box, Primitive, Rod, bounds

__all__ = ["AisleObject", "FloorPatch", "box_object", "cylinder_object", "person_object",
           "random_colour", "random_drop", "random_vine", "rgb_tuple", "sphere_object",
           "vine_object"]  # fmt: skip


@dataclass(frozen=True)
class AisleObject:
    """One object on the floor: ``kind``, its primitives (world frame, metres), colour (RGB
    uint8), truth size ``diameter_m`` and ToF reflectivity ``ir_albedo`` (< 0.15: dark, drops
    out)."""

    kind: str
    parts: tuple[Primitive, ...]
    rgb: tuple[int, int, int]
    diameter_m: float
    ir_albedo: float = 0.5

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds ``(lo (3,), hi (3,))`` of the whole object."""
        los, his = zip(*(bounds(p) for p in self.parts), strict=True)
        return np.min(los, axis=0), np.max(his, axis=0)


@dataclass(frozen=True)
class FloorPatch:
    """A flat ellipse on the floor: ``kind`` "mark" (painted, colour ``rgb``) or "shadow"
    (brightness x ``gain``); centre (x, y) and semi-axes in metres, ``yaw`` in rad."""

    kind: str
    center: tuple[float, float]
    semi_axes: tuple[float, float]
    yaw: float = 0.0
    rgb: tuple[int, int, int] = (200, 30, 30)
    gain: float = 0.5


def sphere_object(distance_m: float, lateral_m: float, diameter_m: float,
                  rgb=(200, 40, 40), ir_albedo: float = 0.5) -> AisleObject:  # fmt: skip
    """A ball resting on the floor."""
    r = 0.5 * diameter_m
    return AisleObject("sphere", (Ball((distance_m + r, lateral_m, r), r),), tuple(rgb),
                       diameter_m, ir_albedo)  # fmt: skip


def box_object(distance_m: float, lateral_m: float, size: tuple[float, float, float],
               yaw: float = 0.0, rgb=(40, 90, 200), ir_albedo: float = 0.5,
               kind: str = "box") -> AisleObject:  # fmt: skip
    """A box (length along its heading, width, height) on the floor, nearest point at
    ``distance_m``."""
    half = np.abs(np.array([[math.cos(yaw), math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])) @ (
        0.5 * np.asarray(size[:2])
    )
    centre = (distance_m + float(half[0]), lateral_m, 0.5 * size[2])
    return AisleObject(kind, (Box(centre, tuple(size), yaw),), tuple(rgb),
                       float(math.hypot(size[0], size[1])), ir_albedo)  # fmt: skip


def cylinder_object(distance_m: float, lateral_m: float, diameter_m: float, length_m: float,
                    standing: bool, yaw: float = 0.0, rgb=(220, 200, 40),
                    ir_albedo: float = 0.5) -> AisleObject:  # fmt: skip
    """A cylinder standing on a cap (height ``length_m``) or lying (axis at heading ``yaw``)."""
    r = 0.5 * diameter_m
    if standing:
        p0, p1 = (distance_m + r, lateral_m, 0.0), (distance_m + r, lateral_m, length_m)
        return AisleObject("cylinder", (Rod(p0, p1, r),), tuple(rgb), diameter_m, ir_albedo)
    ax = np.array([math.cos(yaw), math.sin(yaw)]) * 0.5 * length_m
    cx = distance_m + abs(ax[0]) + r * abs(math.sin(yaw))
    p0 = (cx - ax[0], lateral_m - ax[1], r)
    p1 = (cx + ax[0], lateral_m + ax[1], r)
    return AisleObject("cylinder", (Rod(p0, p1, r),), tuple(rgb),
                       math.hypot(diameter_m, length_m), ir_albedo)  # fmt: skip


def vine_object(points_xy: np.ndarray, thickness_m: float, rgb=(80, 110, 45)) -> AisleObject:
    """A strand lying on the floor through ``points_xy`` (N, 2) metres, ``thickness_m`` thick."""
    pts = np.asarray(points_xy, dtype=np.float64)
    r = 0.5 * thickness_m
    parts: list[Primitive] = []
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        parts.append(Rod((a[0], a[1], r), (b[0], b[1], r), r))
    parts += [Ball((p[0], p[1], r), r) for p in pts[1:-1]]
    span = max(float(np.linalg.norm(a - b)) for a in pts for b in pts) + thickness_m
    return AisleObject("vine", tuple(parts), tuple(rgb), span, 0.5)


def person_object(distance_m: float, lateral_m: float, yaw: float = 0.0,
                  rgb=(60, 60, 120)) -> AisleObject:  # fmt: skip
    """A people-sized box, 0.3 m deep x 0.5 m wide x 1.7 m tall."""
    return box_object(distance_m, lateral_m, (0.3, 0.5, 1.7), yaw, rgb, 0.5, kind="person")


def rgb_tuple(values) -> tuple[int, int, int]:
    v = np.clip(np.rint(np.asarray(values, dtype=np.float64)), 0, 255).astype(int)
    return int(v[0]), int(v[1]), int(v[2])


def random_colour(rng: np.random.Generator, floor_rgb) -> tuple[tuple[int, int, int], float]:
    u = rng.random()
    if u < 0.25:  # floor-like: colour saliency cannot see it, depth must
        return rgb_tuple(np.asarray(floor_rgb) + rng.normal(0, 5, 3)), 0.45
    if u < 0.35:  # dark: low IR return, many dropouts
        return rgb_tuple(np.full(3, rng.uniform(15, 45)) + rng.normal(0, 3, 3)), 0.08
    hsv = (rng.random(), rng.uniform(0.2, 1.0), rng.uniform(0.3, 1.0))
    return rgb_tuple(255 * np.array(colorsys.hsv_to_rgb(*hsv))), float(rng.uniform(0.3, 0.7))


def random_drop(rng, x0: float, y0: float, floor_rgb, small: bool) -> AisleObject:
    """A dropped object. ``small``: footprint diameter (max horizontal extent) 0.5-1.6 cm and
    height at most that; otherwise every horizontal width and the height >= 2 cm, with the
    longest side log-uniform in 2-40 cm."""
    rgb, ir = random_colour(rng, floor_rgb)
    kind = rng.choice(["sphere", "box", "cylinder"])
    yaw = float(rng.uniform(0, np.pi))
    standing = bool(rng.random() < 0.5)
    if small:
        size = float(rng.uniform(0.005, 0.016))
        phi = float(rng.uniform(np.radians(25), np.radians(65)))
        a, b = size * math.cos(phi), size * math.sin(phi)  # footprint sides, hypot = size
        tall = size * float(rng.uniform(0.5, 1.0))
        if kind == "sphere":
            return sphere_object(x0, y0, size, rgb, ir)
        if kind == "box":
            return box_object(x0, y0, (max(a, b), min(a, b), min(tall, max(a, b))), yaw, rgb, ir)
        if standing:
            return cylinder_object(x0, y0, size, tall, True, 0.0, rgb, ir)
        return cylinder_object(x0, y0, min(a, b), max(a, b), False, yaw, rgb, ir)
    size = float(np.exp(rng.uniform(np.log(0.02), np.log(0.40))))
    frac = lambda: float(rng.uniform(max(0.02 / size, 0.5), 1.0))  # noqa: E731 - >= 2 cm
    if kind == "sphere":
        return sphere_object(x0, y0, size, rgb, ir)
    if kind == "box":
        return box_object(x0, y0, (size, size * frac(), size * frac()), yaw, rgb, ir)
    if standing:
        return cylinder_object(x0, y0, size, size * frac(), True, 0.0, rgb, ir)
    return cylinder_object(x0, y0, size * frac(), size, False, yaw, rgb, ir)


def random_vine(rng, x0: float, y0: float) -> AisleObject:
    n, length = 8, float(rng.uniform(0.3, 0.9))
    heading = float(rng.uniform(0, np.pi))
    pts = [np.array([x0, y0])]
    for _ in range(n):
        heading += float(rng.normal(0, 0.3))
        pts.append(pts[-1] + length / n * np.array([math.cos(heading), math.sin(heading)]))
    pts_a = np.array(pts)
    pts_a[:, 0] += x0 - pts_a[:, 0].min()  # nearest point at x0
    mix = rng.random()
    rgb = rgb_tuple((1 - mix) * np.array([70, 110, 40]) + mix * np.array([115, 95, 55]))
    return vine_object(pts_a, float(rng.uniform(0.012, 0.020)), rgb)
