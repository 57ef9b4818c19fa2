"""Ray casting, shading and the ToF sensor model of the synthetic greenhouse aisle.

Internal to :mod:`pickpoint.robot.obstacles.aisle_scene`, which defines the scene. The image is
cast with ``SUPERSAMPLE`` x ``SUPERSAMPLE`` rays per pixel; colour is their mean (anti-aliased
edges) and depth their ToF mix (below). World frame = AGV frame at ``agv_x = 0``: x along the
track, y left, z up, metres.

ToF model (``ToFNoise``): a pixel whose footprint straddles a depth edge returns the
amplitude-weighted mean of its sub-ray depths (amplitude = IR albedo x cos(incidence) /
range^2), the physical origin of flying pixels; on top, pixels at strong depth edges are
replaced, with probability ``fly_prob``, by a random depth between the edge's near and far sides
(the repository's synthetic ToF rule); Gaussian range noise sigma = ``sigma_rel`` x depth;
isolated and blob dropouts, more on dark objects and on the steel rails; no reading nearer than
``near_m`` and a fading return between ``soft_range_m`` and ``hard_range_m``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from pickpoint.rgbd.camera import Intrinsics
from pickpoint.robot.obstacles._raycast import bounds, intersect

__all__ = ["SUPERSAMPLE", "ToFNoise", "cast_and_shade", "tof_depth"]

SUPERSAMPLE = 2
_TEX_X0, _TEX_X1, _TEX_RES = -2.0, 18.0, 0.01  # texture coverage along the track (m, m/texel)
_CANOPY_RES = 0.02  # canopy texels (m)
TEXTURE_SEEDS = 8  #: scenes draw their floor/canopy texture from this many seeds (cached)
_FAR_M = 60.0
FLOOR, WALL, FAR = -1, -2, -3


@dataclass(frozen=True)
class ToFNoise:
    """Parameters of the simulated ToF depth (see the module docstring). ``sigma_rel`` 1% of
    range is typical of indoor ToF modules; all values are pickpoint's choices."""

    sigma_rel: float = 0.01
    fly_prob: float = 0.3
    dropout: float = 0.01
    blob_dropout: float = 0.03
    dark_dropout: float = 0.3
    rail_dropout: float = 0.1
    near_m: float = 0.2
    soft_range_m: float = 3.0
    hard_range_m: float = 4.0
    colour_sigma: float = 2.0

    @classmethod
    def none(cls) -> ToFNoise:
        """Exact depth (mixing at edges only) and noise-free colour."""
        return cls(sigma_rel=0.0, fly_prob=0.0, dropout=0.0, blob_dropout=0.0, dark_dropout=0.0,
                   rail_dropout=0.0, near_m=0.0, soft_range_m=60.0, hard_range_m=60.0,
                   colour_sigma=0.0)  # fmt: skip


def _noise_texture(rng: np.random.Generator, shape: tuple[int, int], octaves) -> np.ndarray:
    out = np.zeros(shape, np.float32)
    for cell, amp in octaves:
        small = rng.standard_normal((max(shape[0] // cell, 2), max(shape[1] // cell, 2)))
        out += amp * cv2.resize(
            small.astype(np.float32), shape[::-1], interpolation=cv2.INTER_CUBIC
        )
    return out


@functools.lru_cache(maxsize=TEXTURE_SEEDS)
def textures(seed: int) -> dict[str, np.ndarray]:
    """World-fixed textures of one aisle (same seed, same arrays): concrete grain ``floor``
    (y rows x x cols, ~1), canopy ``shadow`` stripes (0..1), and per wall side the leafy
    ``canopy`` colour (z rows x x cols x 3) and its ``bump`` (m towards the aisle)."""
    rng = np.random.default_rng([seed, 77])
    nx = int(round((_TEX_X1 - _TEX_X0) / _TEX_RES))
    floor = 1.0 + _noise_texture(rng, (200, nx), [(40, 0.05), (8, 0.04), (1, 0.05)])
    shadow = _noise_texture(rng, (200, nx), [(60, 1.0), (25, 0.5)])
    shadow = 1.0 / (1.0 + np.exp(-4.0 * shadow))
    out = {"floor": floor, "shadow": shadow.astype(np.float32)}
    for side in ("left", "right"):
        leaf = _noise_texture(rng, (150, nx // 2), [(6, 1.0), (2, 0.7), (1, 0.3)])
        green = np.stack([0.25 + 0.08 * leaf, 0.45 + 0.15 * leaf, 0.18 + 0.05 * leaf], axis=-1)
        out[f"canopy_{side}"] = np.clip(green, 0.02, 1.0).astype(np.float32)
        out[f"bump_{side}"] = np.clip(0.04 + 0.03 * leaf, 0.0, 0.1).astype(np.float32)
    for arr in out.values():
        arr.flags.writeable = False
    return out


def _sample(tex: np.ndarray, a: np.ndarray, b: np.ndarray, a0: float, b0: float,
            res: float = _TEX_RES) -> np.ndarray:  # fmt: skip
    """Bilinear lookup of ``tex`` (rows = b, cols = a) at world coordinates (``res`` m texels)."""
    with np.errstate(invalid="ignore"):
        col = np.nan_to_num((a - a0) / res, posinf=0.0, neginf=0.0).astype(np.float32)
        col = np.mod(col, tex.shape[1] - 1, dtype=np.float32)  # wrap past the track's far end
        row = np.nan_to_num((b - b0) / res, posinf=0.0, neginf=0.0).astype(np.float32)
    return cv2.remap(tex, col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def _window(part, R: np.ndarray, o: np.ndarray, intr: Intrinsics, s: int, shape) -> tuple:
    """Sub-ray index window (r0, r1, c0, c1) holding the projection of a primitive."""
    lo, hi = bounds(part)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])  # fmt: skip
    cam = (corners - o) @ R  # rows: R^T (p - o)
    if np.any(cam[:, 2] <= 0.02):
        return 0, shape[0], 0, shape[1]
    u = intr.fx * cam[:, 0] / cam[:, 2] + intr.cx
    v = intr.fy * cam[:, 1] / cam[:, 2] + intr.cy
    c0 = int(np.clip(np.floor((u.min() + 0.5) * s) - 1, 0, shape[1]))
    c1 = int(np.clip(np.ceil((u.max() + 0.5) * s) + 1, 0, shape[1]))
    r0 = int(np.clip(np.floor((v.min() + 0.5) * s) - 1, 0, shape[0]))
    r1 = int(np.clip(np.ceil((v.max() + 0.5) * s) + 1, 0, shape[0]))
    return r0, r1, c0, c1


def _directions(intr: Intrinsics, R: np.ndarray, s: int, win=None) -> list[np.ndarray]:
    """World ray directions (3 arrays) with unit camera z on the grid of ``s`` x ``s`` rays per
    pixel, rows r0:r1 and columns c0:c1 of that grid (``win``, default all)."""
    r0, r1, c0, c1 = win or (0, intr.height * s, 0, intr.width * s)
    un = ((np.arange(c0, c1, dtype=np.float32) + 0.5) / s - 0.5 - intr.cx) / intr.fx
    vn = ((np.arange(r0, r1, dtype=np.float32) + 0.5) / s - 0.5 - intr.cy) / intr.fy
    Rf = R.astype(np.float32)
    return [Rf[i, 0] * un[None, :] + Rf[i, 1] * vn[:, None] + Rf[i, 2] for i in range(3)]


def _background(scene, intr: Intrinsics, R: np.ndarray, o: np.ndarray) -> dict:
    """Floor, rails, patches, canopy walls and the far end, one ray per pixel centre."""
    d = _directions(intr, R, 1)
    ox, oy, oz = (float(c) for c in o)
    tex = textures(scene.texture_seed)
    wy = scene.row_half_width_m
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(d[2] < 0, -oz / d[2], np.inf)
        left = d[1] > 0
        t_wall = np.where(left, (wy - oy) / d[1], (-wy - oy) / d[1])
        xw, zw = ox + t_wall * d[0], oz + t_wall * d[2]
        bump = np.where(left, _sample(tex["bump_left"], xw, zw, _TEX_X0, 0.0, _CANOPY_RES),
                        _sample(tex["bump_right"], xw, zw, _TEX_X0, 0.0, _CANOPY_RES))  # fmt: skip
        t_wall = np.where(left, (wy - bump - oy) / d[1], (-wy + bump - oy) / d[1])
        t_wall = np.where((t_wall > 0) & (oz + t_wall * d[2] <= 3.0), t_wall, np.inf)
        t_end = np.where(d[0] > 0, 25.0 / d[0], np.inf)  # greenhouse end wall, 25 m ahead
    z = np.minimum(np.minimum(t_floor, t_wall), t_end).astype(np.float32)
    surf = np.where(t_floor <= z, FLOOR, np.where(t_wall <= z, WALL, FAR)).astype(np.int16)
    zc = np.where(np.isfinite(z), z, _FAR_M)
    px, py, pz = ox + zc * d[0], oy + zc * d[1], oz + zc * d[2]
    floor, wall = surf == FLOOR, surf == WALL
    rgb = _floor_colour(scene, px, py, tex)
    leaf_l = _sample(tex["canopy_left"], px, pz, _TEX_X0, 0.0, _CANOPY_RES)
    leaf_r = _sample(tex["canopy_right"], px, pz, _TEX_X0, 0.0, _CANOPY_RES)
    canopy = np.where(left[..., None], leaf_l, leaf_r)
    rgb = np.where(floor[..., None], rgb, canopy * np.float32(scene.light_gain * 0.9))
    haze = np.asarray((0.78, 0.80, 0.76), np.float32) * np.float32(scene.light_gain)
    rgb = np.where((surf == FAR)[..., None], haze, rgb).astype(np.float32)
    dnorm = np.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    cos_inc = np.where(floor, np.abs(d[2]), np.abs(d[1])) / dnorm
    ir = np.where(floor, 0.45, np.where(wall, 0.55, 0.0))
    amp = ir * np.maximum(cos_inc, 0.05) / np.maximum(zc * dnorm, 0.05) ** 2
    gauge, half_w = 0.5 * scene.rail_gauge_m, 0.5 * scene.rail_width_m
    rail = floor & (np.abs(np.abs(py) - gauge) <= half_w)
    z[surf == FAR] = np.inf
    return {"z": z, "amp": amp.astype(np.float32), "rgb": rgb, "rail": rail}


def _floor_colour(scene, px: np.ndarray, py: np.ndarray, tex) -> np.ndarray:
    grain = _sample(tex["floor"], px, py, _TEX_X0, -1.0)[..., None]
    col = np.asarray(scene.floor_rgb, np.float32) / 255.0 * grain
    gauge, half_w = 0.5 * scene.rail_gauge_m, 0.5 * scene.rail_width_m
    on_rail = (np.abs(np.abs(py) - gauge) <= half_w)[..., None]
    rail_col = np.asarray(scene.rail_rgb, np.float32) / 255.0
    col = np.where(on_rail, rail_col * (0.9 + 0.1 * grain), col).astype(np.float32)
    for patch in scene.patches:
        reach = max(patch.semi_axes) * (1.2 if patch.kind == "shadow" else 1.0)
        near = (np.abs(px - patch.center[0]) <= reach) & (np.abs(py - patch.center[1]) <= reach)
        if not near.any():
            continue
        c, sn = np.cos(patch.yaw), np.sin(patch.yaw)
        dx, dy = px[near] - patch.center[0], py[near] - patch.center[1]
        a = (c * dx + sn * dy) / patch.semi_axes[0]
        b = (-sn * dx + c * dy) / patch.semi_axes[1]
        r2 = a * a + b * b
        sub = col[near]
        if patch.kind == "mark":
            mark = np.asarray(patch.rgb, np.float32) / 255.0 * grain[near]
            col[near] = np.where((r2 <= 1.0)[:, None], mark, sub)
        else:  # soft-edged shadow: brightness x gain inside, penumbra over 40% of the radius
            w = np.clip((1.2 - np.sqrt(r2)) / 0.4, 0.0, 1.0)
            col[near] = sub * (1.0 - w * (1.0 - patch.gain))[:, None]
    if scene.canopy_shadow > 0:
        stripes = _sample(tex["shadow"], px, py, _TEX_X0, -1.0)
        col = col * (1.0 - scene.canopy_shadow * stripes)[..., None]
    light = np.asarray(scene.light_dir, np.float64)
    lz = light[2] / np.linalg.norm(light)
    return (col * np.float32(scene.light_gain * (0.45 + 0.55 * lz))).astype(np.float32)


def _block_mean(a: np.ndarray) -> np.ndarray:
    s = SUPERSAMPLE
    h, w = a.shape[0] // s, a.shape[1] // s
    return a.reshape(h, s, w, s, *a.shape[2:]).mean(axis=(1, 3), dtype=np.float32)


def cast_and_shade(scene, intr: Intrinsics, R: np.ndarray, o: np.ndarray) -> dict[str, np.ndarray]:
    """Cast the scene from camera pose ``(R, o)`` (R = R_world_camera).

    The background (floor, walls, far end) is cast once per pixel centre; objects on the
    ``SUPERSAMPLE`` grid inside the window that holds them, where each pixel mixes its sub-rays
    (object hits, else the pixel's background). Returns per pixel (H, W): ``z`` (camera depth,
    m, amplitude-weighted mix, inf = nothing), ``amp`` (mean ToF amplitude), ``rgb`` (linear
    colour in [0, 1], (H, W, 3)), ``rail``, ``dark`` (bool: mostly steel rail / dark object);
    ``hits`` (H, W, n_objects) uint8 sub-rays on each object; ``alone`` (n_objects,) sub-rays
    hitting each object when cast alone (for the truth's visible fraction).
    """
    s = SUPERSAMPLE
    out = _background(scene, intr, R, o)
    n_obj = len(scene.objects)
    H, W = intr.height, intr.width
    out["dark"] = np.zeros((H, W), bool)
    out["hits"] = np.zeros((H, W, n_obj), np.uint8)
    out["alone"] = np.zeros(n_obj, np.int64)
    wins = [[_window(p, R, o, intr, s, (H * s, W * s)) for p in obj.parts] for obj in scene.objects]
    flat = [w for ws in wins for w in ws if w[1] > w[0] and w[3] > w[2]]
    if not flat:
        return out
    r0, c0 = min(w[0] for w in flat) // s * s, min(w[2] for w in flat) // s * s
    r1, c1 = -(-max(w[1] for w in flat) // s) * s, -(-max(w[3] for w in flat) // s) * s
    d = _directions(intr, R, s, (r0, r1, c0, c1))
    shape = (r1 - r0, c1 - c0)
    z = np.full(shape, np.inf, np.float32)
    k_of = np.full(shape, -1, np.int16)
    normal = np.zeros(shape + (3,), np.float32)
    for k, obj in enumerate(scene.objects):
        union = np.zeros(shape, bool)
        for part, (a0, a1, b0, b1) in zip(obj.parts, wins[k], strict=True):
            if a1 <= a0 or b1 <= b0:
                continue
            sl = (slice(a0 - r0, a1 - r0), slice(b0 - c0, b1 - c0))
            dd = np.stack([a[sl].reshape(-1) for a in d], axis=1).astype(np.float64)
            t, n = intersect(part, o, dd)
            t = t.reshape(a1 - a0, b1 - b0)
            union[sl] |= np.isfinite(t)
            better = t < z[sl]
            z[sl][better] = t[better]
            k_of[sl][better] = k
            normal[sl][better] = n.reshape(a1 - a0, b1 - b0, 3)[better]
        out["alone"][k] = int(union.sum())
    hit = k_of >= 0
    kk = np.maximum(k_of, 0)
    obj_rgb = np.array([ob.rgb for ob in scene.objects], np.float32)[kk] / 255.0
    obj_ir = np.array([ob.ir_albedo for ob in scene.objects], np.float32)[kk]
    light = np.asarray(scene.light_dir, np.float32)
    lam = np.clip(normal @ (light / np.linalg.norm(light)), 0.0, 1.0)
    obj_rgb *= (scene.light_gain * (0.45 + 0.55 * lam))[..., None]
    dnorm = np.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    cos_inc = np.abs(normal[..., 0] * d[0] + normal[..., 1] * d[1] + normal[..., 2] * d[2])
    zc = np.where(hit, z, 1.0)
    obj_amp = obj_ir * np.maximum(cos_inc / dnorm, 0.05) / np.maximum(zc * dnorm, 0.05) ** 2
    win = (slice(r0 // s, r1 // s), slice(c0 // s, c1 // s))

    def up(a: np.ndarray) -> np.ndarray:
        return np.repeat(np.repeat(a[win], s, 0), s, 1)

    sub_z = np.where(hit, z, up(out["z"]))
    sub_amp = np.where(hit, obj_amp, up(out["amp"]))
    w = np.where(np.isfinite(sub_z), sub_amp, 0.0).astype(np.float32)
    wsum = _block_mean(w)
    with np.errstate(divide="ignore", invalid="ignore"):
        zmix = _block_mean(np.where(w > 0, sub_z, 0.0) * w) / wsum
    out["z"][win] = np.where(wsum > 0, zmix, np.inf)
    out["amp"][win] = wsum
    out["rgb"][win] = _block_mean(np.where(hit[..., None], obj_rgb, up(out["rgb"])))
    out["dark"][win] = _block_mean((hit & (obj_ir < 0.15)).astype(np.float32)) > 0.5
    out["rail"][win] &= _block_mean(hit.astype(np.float32)) < 0.5
    for k in range(n_obj):
        out["hits"][win + (k,)] = np.rint(_block_mean((k_of == k).astype(np.float32)) * s * s)
    return out


def tof_depth(cast: dict, noise: ToFNoise, rng: np.random.Generator) -> tuple:
    """Colour (H, W, 3) uint8 and ToF depth (H, W) uint16 mm from :func:`cast_and_shade`."""
    z = cast["z"]
    h_img, w_img = z.shape
    colour = cast["rgb"] * np.float32(255.0)
    if noise.colour_sigma > 0:
        colour += noise.colour_sigma * rng.standard_normal(colour.shape, dtype=np.float32)
    vignette_v = np.linspace(-1, 1, h_img, dtype=np.float32)[:, None] ** 2
    vignette_u = np.linspace(-1, 1, w_img, dtype=np.float32)[None, :] ** 2
    colour *= (1.0 - 0.09 * (vignette_u + vignette_v))[..., None]
    color = np.clip(np.rint(colour), 0, 255).astype(np.uint8)
    zf = np.where(np.isfinite(z), z, _FAR_M).astype(np.float32)
    if noise.fly_prob > 0:
        kernel = np.ones((3, 3), np.uint8)
        zmax, zmin = cv2.dilate(zf, kernel), cv2.erode(zf, kernel)
        edge = (zmax - zmin) > 0.03 * zmin + 0.02
        fly = edge & (rng.random(zf.shape, dtype=np.float32) < noise.fly_prob)
        far = np.minimum(zmax, zmin + 1.5)
        mix = rng.random(zf.shape, dtype=np.float32)
        zf = np.where(fly, zmin + mix * (far - zmin), zf)
    if noise.sigma_rel > 0:
        zf = zf * (1.0 + noise.sigma_rel * rng.standard_normal(zf.shape, dtype=np.float32))
    keep = np.isfinite(z) & (zf >= noise.near_m) & (zf <= noise.hard_range_m)
    span = max(noise.hard_range_m - noise.soft_range_m, 1e-6)
    p_drop = np.clip((zf - noise.soft_range_m) / span, 0.0, 1.0) + noise.dropout
    p_drop += noise.dark_dropout * cast["dark"] + noise.rail_dropout * cast["rail"]
    if noise.blob_dropout > 0:
        small = rng.random((max(h_img // 8, 1), max(w_img // 8, 1)), dtype=np.float32)
        blob = cv2.resize(small, (w_img, h_img), interpolation=cv2.INTER_LINEAR)
        p_drop += (blob < noise.blob_dropout * 4.0) * 0.5
    keep &= rng.random(zf.shape, dtype=np.float32) >= p_drop
    depth = np.zeros((h_img, w_img), np.uint16)
    np.copyto(depth, np.rint(zf * 1000.0).astype(np.uint16), where=keep)
    return color, depth
