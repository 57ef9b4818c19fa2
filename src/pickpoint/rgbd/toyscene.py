"""Analytic toy scenes (a tilted plane and spheres) ray-cast exactly, for the demo and tests.

This is not the greenhouse generator (``pickpoint.data.synth``); it renders a scene whose depth
and normals are known in closed form, so geometry code can be checked against exact values.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pickpoint.rgbd.camera import Intrinsics

__all__ = ["Sphere", "ToyScene", "render_toy_scene", "tilted_plane"]


@dataclass(frozen=True)
class Sphere:
    """A coloured sphere: centre (3,) metres in the scene frame, radius metres, RGB uint8."""

    center: tuple[float, float, float]
    radius: float
    rgb: tuple[int, int, int] = (200, 30, 25)


@dataclass(frozen=True)
class ToyScene:
    """Plane ``n . X = d`` (scene frame, metres) plus spheres; camera at the scene origin."""

    plane_normal: tuple[float, float, float] = (0.0, -0.34202, -0.93969)  # 20 deg tilt about x
    plane_offset: float = -0.8
    plane_rgb: tuple[int, int, int] = (60, 110, 50)
    spheres: tuple[Sphere, ...] = field(
        default=(
            Sphere((0.00, 0.00, 0.55), 0.030),
            Sphere((0.08, 0.03, 0.60), 0.025, (230, 90, 30)),
            Sphere((-0.09, -0.04, 0.50), 0.020, (210, 40, 40)),
        )
    )


def tilted_plane(tilt_deg: float, distance_m: float) -> tuple[tuple[float, float, float], float]:
    """Plane normal (facing the camera) and offset for a plane tilted about the camera x axis.

    The plane passes through ``(0, 0, distance_m)``; its normal makes ``tilt_deg`` with -z.
    """
    t = np.deg2rad(tilt_deg)
    n = np.array([0.0, -np.sin(t), -np.cos(t)])
    return (float(n[0]), float(n[1]), float(n[2])), float(n @ [0.0, 0.0, distance_m])


def render_toy_scene(
    scene: ToyScene, intrinsics: Intrinsics, T_scene_camera: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray-cast the scene from a pinhole camera.

    Args:
        scene: the plane and spheres, in the scene frame.
        intrinsics: the camera.
        T_scene_camera: (4, 4) pose of the camera in the scene frame (identity by default).

    Returns:
        ``color`` (H, W, 3) uint8 RGB with Lambert shading, ``depth`` (H, W) uint16 mm along the
        camera's optical axis (0 where nothing is hit), ``object_id`` (H, W) int32: -1 none,
        0 plane, k >= 1 sphere k - 1.
    """
    T = np.eye(4) if T_scene_camera is None else np.asarray(T_scene_camera, dtype=np.float64)
    h, w = intrinsics.height, intrinsics.width
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays_cam = np.stack(
        [(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy, np.ones_like(u)],
        axis=-1,
    )  # direction with unit z in the camera frame: the hit distance t is the camera depth
    R, o = T[:3, :3], T[:3, 3]
    rays = rays_cam @ R.T
    best_t = np.full((h, w), np.inf)
    obj = np.full((h, w), -1, dtype=np.int32)
    normal = np.zeros((h, w, 3))

    n = np.asarray(scene.plane_normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    denom = rays @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t_plane = (scene.plane_offset - o @ n) / denom
    hit = np.isfinite(t_plane) & (t_plane > 0)
    best_t[hit] = t_plane[hit]
    obj[hit] = 0
    normal[hit] = n if (denom[hit] < 0).mean() >= 0.5 else -n

    for k, s in enumerate(scene.spheres):
        c = np.asarray(s.center, dtype=np.float64) - o
        a = np.einsum("hwc,hwc->hw", rays, rays)
        b = rays @ c
        disc = b * b - a * (c @ c - s.radius**2)
        with np.errstate(invalid="ignore"):
            t_s = (b - np.sqrt(disc)) / a
        hit = (disc >= 0) & (t_s > 0) & (t_s < best_t)
        best_t[hit] = t_s[hit]
        obj[hit] = k + 1
        p = rays[hit] * t_s[hit, None]
        normal[hit] = (p - c) / s.radius

    palette = np.array([scene.plane_rgb] + [s.rgb for s in scene.spheres], dtype=np.float64)
    light = np.array([0.3, -0.5, -0.8])
    light /= np.linalg.norm(light)
    shade = np.clip(0.35 + 0.65 * np.clip(normal @ light, 0, 1), 0, 1)
    color = np.zeros((h, w, 3))
    seen = obj >= 0
    color[seen] = palette[obj[seen]] * shade[seen, None]
    depth = np.where(seen, np.rint(best_t * 1000.0), 0)
    depth = np.clip(depth, 0, 65535).astype(np.uint16)
    return np.clip(np.rint(color), 0, 255).astype(np.uint8), depth, obj
