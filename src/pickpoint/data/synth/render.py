"""Vectorised z-buffer renderer for :class:`~pickpoint.data.synth.scene.Scene`.

Each primitive is ray-cast exactly inside its projected bounding box (rays through pixel centres,
the pinhole model of :func:`pickpoint.rgbd.project`), and wins a pixel when it is nearer than what
is in the z-buffer. The buffers (depth, instance id, normal, texture) are then shaded in one pass:
hemispherical ambient + Lambert sun + a weak camera-mounted fill light, Blinn-Phong specular on
glossy materials (fruit), exposure and white balance, sRGB gamma, optional linear motion blur and
sensor noise. Depth goes through a time-of-flight-like sensor model (:func:`sensor_depth`).

No per-pixel Python loops: the cost is a few NumPy operations per primitive on its bounding box
plus about forty full-frame operations.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from pickpoint.data.synth.scene import BACKGROUND, Scene, SynthParams

_FAR = np.float32(1e4)


@dataclass
class RenderOutput:
    """What :func:`render` returns.

    ``color``: (H, W, 3) uint8 RGB. ``depth_mm``: (H, W) uint16, 0 = no reading (sensor model
    applied). ``depth_true_m``: (H, W) float32 exact z of the visible surface (inf where
    background beyond the scene). ``instances``: (H, W) int32 index into ``scene.instances``
    (0 = background). ``specular``: (H, W) float32 specular term (used for depth holes).
    """

    color: np.ndarray
    depth_mm: np.ndarray
    depth_true_m: np.ndarray
    instances: np.ndarray
    specular: np.ndarray


class _Buffers:
    def __init__(self, scene: Scene) -> None:
        h, w = scene.height, scene.width
        self.h, self.w = h, w
        self.z = np.full((h, w), np.inf, dtype=np.float32)
        self.inst = np.zeros((h, w), dtype=np.int32)
        self.n = np.zeros((3, h, w), dtype=np.float32)
        self.n[2] = -1.0
        self.tex = np.ones((h, w), dtype=np.float32)
        self.dx = ((np.arange(w, dtype=np.float64) - scene.cx) / scene.fx).astype(np.float32)
        self.dy = ((np.arange(h, dtype=np.float64) - scene.cy) / scene.fy).astype(np.float32)
        self.scene = scene

    def _unused_bbox(self, pts: np.ndarray, margin_m: float) -> tuple[int, int, int, int] | None:
        """Pixel box ``(x0, x1, y0, y1)`` (exclusive ends) of 3D points grown by ``margin_m``."""
        z = pts[:, 2]
        if z.min() - margin_m <= 0.02:
            return None
        s = self.scene
        u = s.fx * pts[:, 0] / z + s.cx
        v = s.fy * pts[:, 1] / z + s.cy
        m = margin_m * s.fx / (z.min() - margin_m) + 1.5
        x0 = max(int(np.floor(u.min() - m)), 0)
        x1 = min(int(np.ceil(u.max() + m)) + 1, self.w)
        y0 = max(int(np.floor(v.min() - m)), 0)
        y1 = min(int(np.ceil(v.max() + m)) + 1, self.h)
        if x0 >= x1 or y0 >= y1:
            return None
        return x0, x1, y0, y1

    def write(self, box, z, inst, nx, ny, nz, tex=None) -> None:  # noqa: ANN001
        x0, x1, y0, y1 = box
        zr = self.z[y0:y1, x0:x1]
        m = z < zr
        if not m.any():
            return
        np.copyto(zr, z, where=m)
        np.copyto(self.inst[y0:y1, x0:x1], np.int32(inst), where=m)
        np.copyto(self.n[0, y0:y1, x0:x1], nx, where=m)
        np.copyto(self.n[1, y0:y1, x0:x1], ny, where=m)
        np.copyto(self.n[2, y0:y1, x0:x1], nz, where=m)
        np.copyto(self.tex[y0:y1, x0:x1], np.float32(1.0) if tex is None else tex, where=m)


_CHUNK = 65536


def _project_px(buf: _Buffers, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel coordinates ``u, v`` of 3D points ``(..., 3)`` and a mask of points in front."""
    s = buf.scene
    z = pts[..., 2]
    front = z > 0.02
    zs = np.where(front, z, 1.0)
    return s.fx * pts[..., 0] / zs + s.cx, s.fy * pts[..., 1] / zs + s.cy, front


def _radius_px(
    buf: _Buffers, u: np.ndarray, v: np.ndarray, z: np.ndarray, r: np.ndarray
) -> np.ndarray:
    """Conservative projected radius (px) of a sphere of radius ``r`` at depth ``z``.

    Off-axis spheres project to ellipses stretched by up to 1 / cos^2 of the viewing angle.
    """
    s = buf.scene
    off2 = ((u - s.cx) ** 2 + (v - s.cy) ** 2) / (s.fx * s.fx)
    return r * s.fx / np.maximum(z - r, 1e-3) * (1.0 + off2) + 0.5


def _sphere_polys(buf: _Buffers, c: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Octagons (K, 8, 2) circumscribing the projected discs of spheres."""
    u, v, front = _project_px(buf, c)
    m = _radius_px(buf, u, v, c[:, 2], r) * 1.0824  # circumradius of the octagon
    ang = np.arange(8) * (np.pi / 4)
    polys = np.stack(
        [u[:, None] + m[:, None] * np.cos(ang), v[:, None] + m[:, None] * np.sin(ang)], -1
    )
    return polys, front & (c[:, 2] - r > 0.02)


def _capsule_polys(
    buf: _Buffers, a: np.ndarray, b: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Rectangles (K, 4, 2) around the projected axis, grown by the projected radius.

    Straight lines project to straight lines and each cross-section projects within the
    projected radius of the axis point, so the rectangle contains the capsule's silhouette.
    """
    ua, va, fa = _project_px(buf, a)
    ub, vb, fb = _project_px(buf, b)
    m = np.maximum(_radius_px(buf, ua, va, a[:, 2], r), _radius_px(buf, ub, vb, b[:, 2], r))
    tx, ty = ub - ua, vb - va
    ln = np.hypot(tx, ty)
    good = ln > 1e-9
    tx = np.where(good, tx / np.maximum(ln, 1e-9), 1.0)
    ty = np.where(good, ty / np.maximum(ln, 1e-9), 0.0)
    nx, ny = -ty * m, tx * m
    tx, ty = tx * m, ty * m
    polys = np.stack(
        [
            np.stack([ua - tx + nx, va - ty + ny], -1),
            np.stack([ub + tx + nx, vb + ty + ny], -1),
            np.stack([ub + tx - nx, vb + ty - ny], -1),
            np.stack([ua - tx - nx, va - ty - ny], -1),
        ],
        axis=1,
    )
    ok = fa & fb & (np.minimum(a[:, 2], b[:, 2]) - r > 0.02)
    return polys, ok


def _rasterize_ragged(
    buf: _Buffers,
    polys: np.ndarray,
    ok: np.ndarray,
    kernel,
    params: dict,
    circle=None,  # noqa: ANN001
    margin: float = 1.0,
) -> None:
    """Run ``kernel`` once on the candidate pixels of all primitives and z-test into ``buf``.

    Each primitive comes with a simple polygon ``polys[k]`` (P, 2) in pixel coordinates that
    contains its silhouette; per image row, the pixels between the polygon's leftmost and
    rightmost edge crossing (+- ``margin`` px) are candidates (a scanline rasteriser;
    ``circle = (u, v, r)`` arrays give discs instead, whose rows are solved exactly). The
    candidates of all
    primitives are concatenated into flat (ragged) arrays: ``pid`` (N,) says which primitive a
    candidate belongs to, ``dx``, ``dy`` (N,) are its ray slopes. ``kernel(dx, dy, pid, params)``
    returns the depth ``z`` (N,) (``inf`` where the ray misses) and ``attrs(sel)``, a function
    giving ``(nx, ny, nz, tex)`` for the candidates ``sel`` that won the z-test (``tex`` may be
    None), so that normals and textures are only computed for visible pixels. One call per
    primitive type: no Python loop over primitives.
    """
    h, w = buf.h, buf.w
    vy = polys[..., 1]
    vx = polys[..., 0]
    y0 = np.maximum(np.floor(vy.min(axis=1)) - 1, 0)
    y1 = np.minimum(np.ceil(vy.max(axis=1)) + 2, h)
    ok = ok & (y1 > y0) & (vx.max(axis=1) >= -1) & (vx.min(axis=1) <= w)
    ks = np.flatnonzero(ok)
    if ks.size == 0:
        return
    y0, y1 = y0[ks].astype(np.int32), y1[ks].astype(np.int32)
    bh = y1 - y0
    r_k = np.repeat(np.arange(ks.size, dtype=np.int32), bh)
    r_first = np.repeat(np.cumsum(bh, dtype=np.int32) - bh, bh)
    r_y = y0[r_k] + np.arange(r_k.size, dtype=np.int32) - r_first
    if circle is not None:
        # discs: the row's interval follows from the circle equation
        cu, cv, cm = (np.asarray(x, dtype=np.float32)[ks][r_k] for x in circle)
        dyc = r_y.astype(np.float32) - cv
        half = np.sqrt(np.maximum(cm * cm - dyc * dyc, 0.0))
        inside_row = np.abs(dyc) <= cm + 1.0
        xmin = np.where(inside_row, cu - half, np.inf)
        xmax = np.where(inside_row, cu + half, -np.inf)
    else:
        # scanline: leftmost / rightmost crossing of the row with the polygon's edges; the
        # per-edge constants are computed once per polygon, then gathered per row (float32)
        pk = polys[ks].astype(np.float32)
        ex, ey = pk[..., 0], pk[..., 1]
        fy = np.roll(ey, -1, axis=1)
        dy_e = fy - ey
        flat_e = dy_e == 0
        slope = np.where(flat_e, 0.0, (np.roll(ex, -1, axis=1) - ex) / np.where(flat_e, 1.0, dy_e))
        ey = np.where(flat_e, np.float32(np.nan), ey)  # horizontal edges never cross a row
        yy = r_y.astype(np.float32)[:, None]
        e_y0, e_y1 = ey[r_k], fy[r_k]
        cross = (e_y0 - yy) * (e_y1 - yy) <= 0
        xc = ex[r_k] + (yy - e_y0) * slope[r_k]
        xmin = np.where(cross, xc, np.inf).min(axis=1)
        xmax = np.where(cross, xc, -np.inf).max(axis=1)
    has = np.isfinite(xmin)
    xa = np.clip(np.ceil(np.where(has, xmin, 0) - margin), 0, w).astype(np.int32)
    xb = np.clip(np.floor(np.where(has, xmax, -2) + margin) + 1, 0, w).astype(np.int32)
    r_w = np.maximum(xb - xa, 0) * has
    keep = r_w > 0
    r_k, r_y, xa, r_w = r_k[keep], r_y[keep], xa[keep], r_w[keep]
    if r_w.size == 0:
        return
    r_start = np.cumsum(r_w, dtype=np.int64) - r_w
    n_pix = int(r_start[-1] + r_w[-1])
    # pixel coordinates and primitive ids as intp: np.take converts any other index type to
    # intp on every call, and the kernels gather a dozen per-primitive constants by ``pid``
    px = np.arange(n_pix, dtype=np.intp) - np.repeat(r_start - xa, r_w)
    py = np.repeat(r_y.astype(np.intp), r_w)
    pid = np.repeat(ks[r_k], r_w)
    bz = buf.z.reshape(-1)
    # chunks of ~16k candidates keep the kernel's temporaries in the CPU cache
    for c0 in range(0, n_pix, _CHUNK):
        cx_, cy_, cp = px[c0 : c0 + _CHUNK], py[c0 : c0 + _CHUNK], pid[c0 : c0 + _CHUNK]
        dx = np.take(buf.dx, cx_)
        dy = np.take(buf.dy, cy_)
        z, attrs = kernel(dx, dy, cp, params)
        valid = np.flatnonzero(np.isfinite(z))
        if valid.size == 0:
            continue
        idx = cy_[valid] * buf.w + cx_[valid]
        zf = z[valid]
        np.minimum.at(bz, idx, zf)
        win = zf == bz[idx]
        sel = valid[win]
        iw = idx[win]
        nx, ny, nz, tex = attrs(sel)
        buf.inst.reshape(-1)[iw] = np.take(params["inst"], cp[sel])
        buf.n[0].reshape(-1)[iw] = nx
        buf.n[1].reshape(-1)[iw] = ny
        buf.n[2].reshape(-1)[iw] = nz
        buf.tex.reshape(-1)[iw] = 1.0 if tex is None else tex


def _sphere_kernel(dx, dy, pid, p):  # noqa: ANN001, ANN202
    cx, cy, cz = np.take(p["cx"], pid), np.take(p["cy"], pid), np.take(p["cz"], pid)
    a = dx * dx + dy * dy + 1.0
    b = dx * cx + dy * cy + cz
    disc = b * b - a * np.take(p["cc"], pid)
    t = (b - np.sqrt(np.maximum(disc, 0))) / a
    z = np.where(disc > 0, t, np.inf).astype(np.float32)

    def attrs(sel):  # noqa: ANN001, ANN202
        ps, ts = pid[sel], z[sel]
        inv_r = 1.0 / np.take(p["r"], ps)
        return (
            (ts * dx[sel] - cx[sel]) * inv_r,
            (ts * dy[sel] - cy[sel]) * inv_r,
            (ts - cz[sel]) * inv_r,
            None,
        )

    return z, attrs


def _capsule_kernel(dx, dy, pid, p):  # noqa: ANN001, ANN202
    def g(k):  # noqa: ANN001, ANN202
        return np.take(p[k], pid)

    bax, bay, baz = g("bax"), g("bay"), g("baz")
    ax, ay, az = g("ax"), g("ay"), g("az")
    baba, baoa = g("baba"), g("baoa")
    dd = dx * dx + dy * dy + 1.0
    bard = dx * bax + dy * bay + baz
    rdoa = -(dx * ax + dy * ay + az)
    qa = baba * dd - bard * bard
    qb = baba * rdoa - baoa * bard
    h = qb * qb - qa * g("qc")
    t_body = (-qb - np.sqrt(np.maximum(h, 0))) / np.maximum(qa, 1e-12)
    y = baoa + t_body * bard
    hit = h > 0
    body = hit & (y > 0) & (y < baba)
    z = np.where(body, t_body, np.inf).astype(np.float32)
    # hemispherical caps: only where the infinite cylinder is hit outside the slab (a sphere of
    # the same radius lies inside the cylinder, so elsewhere the caps cannot be hit either)
    cand = np.flatnonzero(hit & ~body)
    if cand.size:
        pc = pid[cand]
        use_b = y[cand] >= baba[cand]
        ccx = ax[cand] + np.where(use_b, bax[cand], 0.0)
        ccy = ay[cand] + np.where(use_b, bay[cand], 0.0)
        ccz = az[cand] + np.where(use_b, baz[cand], 0.0)
        bb = dx[cand] * ccx + dy[cand] * ccy + ccz
        cc = ccx * ccx + ccy * ccy + ccz * ccz - np.take(p["r2"], pc)
        hc = bb * bb - dd[cand] * cc
        capped = hc > 0
        z[cand[capped]] = ((bb - np.sqrt(np.maximum(hc, 0))) / dd[cand])[capped]

    def attrs(sel):  # noqa: ANN001, ANN202
        ts = z[sel]
        px, py = ts * dx[sel], ts * dy[sel]
        gax, gay, gaz = ax[sel], ay[sel], az[sel]
        gbx, gby, gbz = bax[sel], bay[sel], baz[sel]
        # nearest point of the segment (body: on the axis, cap: its end), then (p - it) / r
        kk = ((px - gax) * gbx + (py - gay) * gby + (ts - gaz) * gbz) / baba[sel]
        kk = np.clip(kk, 0.0, 1.0)
        inv_r = 1.0 / np.take(p["r"], pid[sel])
        nx = (px - gax - kk * gbx) * inv_r
        ny = (py - gay - kk * gby) * inv_r
        nz = (ts - gaz - kk * gbz) * inv_r
        return nx, ny, nz, None

    return z, attrs


def _outline(s: np.ndarray, phase: np.ndarray, serr: np.ndarray) -> np.ndarray:
    """Leaflet half-width (fraction of W) at s: ovate, widest at ~35 %, serrated margin."""
    sc = np.clip(s, 0.0, 1.0)
    om = 1.0 - sc
    saw = np.abs((sc * 7.0 + phase) % 1.0 - 0.5)
    return (4.1 * sc * om * (om + 0.25)) * (1.0 - serr + 2.0 * serr * saw)


def _leaflet_kernel(dx, dy, pid, p):  # noqa: ANN001, ANN202
    def g(k, idx=pid):  # noqa: ANN001, ANN202
        return np.take(p[k], idx)

    nd = dx * g("nx") + dy * g("ny") + g("nz")
    nd[np.abs(nd) < 1e-6] = 1e-6
    t = g("no") / nd
    # s = ((t*d - o) . u) / L and v = ((t*d - o) . e_v) / W with per-leaflet constants
    s = t * (dx * g("sux") + dy * g("suy") + g("suz")) - g("so")
    v = t * (dx * g("svx") + dy * g("svy") + g("svz")) - g("sov")
    # cheap rejection first (most of the box is outside the blade), outline only on the rest
    z = np.full(t.shape, np.inf, dtype=np.float32)
    cand = np.flatnonzero((s >= g("s0")) & (s < g("s1")) & (np.abs(v) <= 1.1) & (t > 0.02))
    if cand.size:
        pc = pid[cand]
        sv, vv, tv = s[cand], v[cand], t[cand]
        ok = np.abs(vv) <= _outline(sv, g("phase", pc), g("serr", pc))
        cand, pc, sv, vv, tv = cand[ok], pc[ok], sv[ok], vv[ok], tv[ok]
        bend = g("curlw2", pc) * vv * vv + g("droopl2", pc) * sv * sv
        z[cand] = tv + bend * g("nz", pc)

    def attrs(sel):  # noqa: ANN001, ANN202
        ps = pid[sel]
        vs, ss = v[sel], s[sel]
        ols = _outline(ss, g("phase", ps), g("serr", ps))
        gv, gu = 2 * g("curlw", ps) * vs, 2 * g("droopl", ps) * ss
        nx = g("nx", ps) - gv * g("vx", ps) - gu * g("ux", ps)
        ny = g("ny", ps) - gv * g("vy", ps) - gu * g("uy", ps)
        nz = g("nz", ps) - gv * g("vz", ps) - gu * g("uz", ps)
        inv = 1.0 / np.sqrt(nx * nx + ny * ny + nz * nz)
        inv = np.where(nx * dx[sel] + ny * dy[sel] + nz > 0, -inv, inv)  # two-sided
        # texture: pale midrib, lateral veins, darker margins, paler underside
        avs = np.abs(vs)
        mid = np.maximum(1.0 - avs * 12.0, 0.0)
        tex = 1.0 + 0.55 * mid * mid
        veins = np.abs(((ss * 7.0 - avs * 1.6 + g("phase", ps)) % 1.0) - 0.5) < 0.06
        tex = tex + 0.25 * (veins & (avs < ols * 0.85))
        rim = avs / np.maximum(ols, 1e-3)
        rim *= rim
        tex = tex * (1.0 - 0.25 * rim * rim)
        tex = np.where(inv < 0, tex, tex * 1.35)
        return nx * inv, ny * inv, nz * inv, tex

    return z, attrs


def _background(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Greenhouse backdrop: dark mottled foliage of farther rows with bright roof/glass gaps.

    Computed at a quarter of the resolution and up-sampled (it is out of focus anyway).
    Returns linear RGB (H, W, 3) float32 and depth (H, W) float32 (inf in the gaps).
    """
    h, w = scene.height, scene.width
    sh, sw = max(h // 4, 2), max(w // 4, 2)
    rng = np.random.default_rng(scene.background_seed)

    def smooth(gh: int, gw: int) -> np.ndarray:
        small = rng.random((gh, gw), dtype=np.float32)
        return cv2.resize(small, (sw, sh), interpolation=cv2.INTER_CUBIC)

    coarse = smooth(5, 7)
    mid = smooth(18, 24)
    fine = rng.random((sh, sw), dtype=np.float32)
    yy = np.linspace(0.0, 1.0, sh, dtype=np.float32)[:, None]
    gap = (coarse * 0.7 + mid * 0.3 - yy * 0.35) > 0.68
    foliage = 0.5 + 0.9 * mid * (0.6 + 0.4 * fine)
    tint = rng.uniform(0.8, 1.2, 3).astype(np.float32)
    base = np.array([0.025, 0.06, 0.014], dtype=np.float32) * tint
    col = foliage[..., None] * base
    sky = np.array([0.55, 0.6, 0.62], dtype=np.float32) * np.float32(rng.uniform(0.6, 1.3))
    np.copyto(col, (1.05 - 0.3 * yy)[..., None] * sky, where=gap[..., None])
    depth = np.where(gap, np.float32(1e4), scene.background_depth_m + (mid - 0.5) * 0.6)
    col = cv2.resize(col, (w, h), interpolation=cv2.INTER_LINEAR)
    depth = cv2.resize(depth.astype(np.float32), (w, h), interpolation=cv2.INTER_NEAREST)
    depth[depth >= 1e4] = np.inf
    return col, depth


@functools.lru_cache(maxsize=4)
def _noise_bank(h: int, w: int) -> np.ndarray:
    """A fixed (seeded) bank of standard-normal float32 noise, bigger than the frame."""
    return np.random.default_rng(0x5EED).standard_normal((h + 61, w + 67), dtype=np.float32)


def _gaussian(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Standard-normal (H, W) noise: a random window of the bank, randomly flipped.

    Drawing 300k normals per frame costs more than the rest of the shading; a window into a
    fixed bank at a per-frame random offset (from ``rng``) is deterministic and as good for
    sensor noise.
    """
    h, w = shape
    bank = _noise_bank(h, w)
    oy, ox, flip = (int(v) for v in rng.integers(0, (62, 68, 4)))
    win = bank[oy : oy + h, ox : ox + w]
    if flip & 1:
        win = win[::-1]
    if flip & 2:
        win = win[:, ::-1]
    return win


def _motion_kernel(length: int, angle_deg: float) -> np.ndarray:
    k = np.zeros((length, length), dtype=np.float32)
    k[length // 2, :] = 1.0
    rot = cv2.getRotationMatrix2D(((length - 1) / 2, (length - 1) / 2), angle_deg, 1.0)
    k = cv2.warpAffine(k, rot, (length, length))
    return k / k.sum()


def rasterize(scene: Scene) -> _Buffers:
    """Fill the z-buffer, instance, normal and texture buffers for all primitives."""
    buf = _Buffers(scene)
    f32 = np.float32
    if scene.spheres:
        c = np.array([s.center for s in scene.spheres], dtype=np.float64)
        r = np.array([s.radius for s in scene.spheres], dtype=np.float64)
        prm = {"cx": c[:, 0], "cy": c[:, 1], "cz": c[:, 2], "r": r, "cc": (c * c).sum(1) - r * r}
        prm = {k: v.astype(f32) for k, v in prm.items()}
        prm["inst"] = np.array([s.inst for s in scene.spheres], dtype=np.int32)
        polys, ok = _sphere_polys(buf, c, r)
        u, v, _ = _project_px(buf, c)
        m = _radius_px(buf, u, v, c[:, 2], r)
        _rasterize_ragged(buf, polys, ok, _sphere_kernel, prm, circle=(u, v, m), margin=0.5)
    if scene.capsules:
        a = np.array([c.a for c in scene.capsules], dtype=np.float64)
        b = np.array([c.b for c in scene.capsules], dtype=np.float64)
        r = np.array([c.radius for c in scene.capsules], dtype=np.float64)
        inst = np.array([c.inst for c in scene.capsules], dtype=np.int32)
        ba = b - a
        baba = (ba * ba).sum(1)
        baoa = -(ba * a).sum(1)
        prm = {"ax": a[:, 0], "ay": a[:, 1], "az": a[:, 2], "bax": ba[:, 0], "bay": ba[:, 1],
               "baz": ba[:, 2], "baba": baba, "baoa": baoa, "r": r, "r2": r * r,
               "qc": baba * (a * a).sum(1) - baoa * baoa - r * r * baba}  # fmt: skip
        prm = {k: v.astype(f32) for k, v in prm.items()}
        prm["inst"] = inst
        _rasterize_ragged(buf, *_capsule_polys(buf, a, b, r), _capsule_kernel, prm, margin=0.5)
    if scene.leaflets:
        lf = scene.leaflets
        o = np.array([x.origin for x in lf])
        eu = np.array([x.e_u for x in lf])
        ev = np.array([x.e_v for x in lf])
        n = np.cross(eu, ev)
        L = np.array([x.length for x in lf])
        W = np.array([x.half_width for x in lf])
        curl = np.array([x.curl for x in lf])
        droop = np.array([x.droop for x in lf])
        # polygon: the outline (grown by the serration) sampled along the midrib, both sides;
        # the bend only shifts depth (s, v come from the flat plane), so it needs no margin.
        # Chords cut the concave part of the outline by < 0.025 W: covered by the +0.02 W and
        # the serration growth.
        npc = 1
        serr = np.array([x.serration for x in lf])
        s_smp = np.array(
            [0.0, 0.03, 0.08, 0.15, 0.25, 0.35, 0.45, 0.55, 0.65, 0.75, 0.85, 0.93, 1.0]
        )
        f_smp = 4.1 * s_smp * (1 - s_smp) * (1.25 - s_smp) + 0.02
        side = f_smp[None, :] * (1.0 + serr)[:, None] * W[:, None]  # (K, S) metres
        along = s_smp[None, :] * L[:, None]
        right = o[:, None] + along[..., None] * eu[:, None] + side[..., None] * ev[:, None]
        left = o[:, None] + along[..., None] * eu[:, None] - side[..., None] * ev[:, None]
        outline = np.concatenate([right, left[:, ::-1]], axis=1)  # (K, 2S, 3)
        u, v, front = _project_px(buf, outline)
        polys = np.stack([u, v], axis=-1)
        ok = front.all(axis=1)
        s0, s1 = np.zeros(len(lf)), np.ones(len(lf))
        prm = {"nx": n[:, 0], "ny": n[:, 1], "nz": n[:, 2], "no": (n * o).sum(1),
               "sux": eu[:, 0] / L, "suy": eu[:, 1] / L, "suz": eu[:, 2] / L,
               "so": (o * eu).sum(1) / L, "svx": ev[:, 0] / W, "svy": ev[:, 1] / W,
               "svz": ev[:, 2] / W, "sov": (o * ev).sum(1) / W, "s0": s0, "s1": s1,
               "ux": eu[:, 0], "uy": eu[:, 1], "uz": eu[:, 2], "vx": ev[:, 0], "vy": ev[:, 1],
               "vz": ev[:, 2], "curlw": curl * W, "droopl": droop * L,
               "curlw2": curl * W * W, "droopl2": droop * L * L, "serr": serr,
               "phase": np.tile(np.array([x.phase for x in lf]), npc)}  # fmt: skip
        prm = {k: v.astype(f32) for k, v in prm.items()}
        prm["inst"] = np.tile(np.array([x.inst for x in lf], dtype=np.int32), npc)
        _rasterize_ragged(buf, polys, ok, _leaflet_kernel, prm)
    return buf


def sensor_depth(
    z_m: np.ndarray,
    luma: np.ndarray,
    specular: np.ndarray,
    params: SynthParams,
    rng: np.random.Generator,
) -> np.ndarray:
    """Time-of-flight-like depth from exact z (metres) -> uint16 mm, 0 = no reading.

    Noise sigma grows with distance (``depth_sigma_mm + depth_sigma_mm_per_m2 * z^2``); flying
    pixels at depth edges (values mixed between foreground and background); blob-shaped holes on
    dark or specular surfaces; zero outside ``depth_range_m``.
    """
    h, w = z_m.shape
    z = np.minimum(np.asarray(z_m, dtype=np.float32), _FAR)  # inf (nothing hit) -> far away
    kernel = np.ones((3, 3), np.uint8)
    zmax = cv2.dilate(z, kernel)
    zmin = cv2.erode(z, kernel)
    if params.flying_pixel_prob > 0:
        jump = cv2.subtract(zmax, zmin)
        ei = np.flatnonzero(jump > cv2.addWeighted(zmin, 0.03, zmin, 0.0, 0.02))
        fly = ei[rng.random(ei.size) < params.flying_pixel_prob]
        mix = rng.random(fly.size).astype(np.float32)
        lo_, hi_ = zmin.reshape(-1)[fly], zmax.reshape(-1)[fly]
        z.reshape(-1)[fly] = lo_ + mix * (np.minimum(hi_, lo_ + 1.5) - lo_)
    # noise: z + N(0, 1) * (a + b z^2)   (OpenCV's SIMD element-wise ops, no big temporaries)
    a_m, b_m = params.depth_sigma_mm * 1e-3, params.depth_sigma_mm_per_m2 * 1e-3
    sigma = cv2.addWeighted(cv2.multiply(z, z), b_m, z, 0.0, a_m)
    z = cv2.add(z, cv2.multiply(_gaussian(rng, (h, w)), sigma))
    lo, hi = params.depth_range_m
    keep = cv2.inRange(z, lo, hi)  # uint8 255 = valid
    if params.hole_prob > 0:
        small = rng.random((max(h // 6, 1), max(w // 6, 1)), dtype=np.float32)
        blob = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
        risky = cv2.bitwise_or(
            cv2.compare(luma.astype(np.float32, copy=False), params.hole_dark_luma, cv2.CMP_LT),
            cv2.compare(specular.astype(np.float32, copy=False), params.hole_specular, cv2.CMP_GT),
        )
        holes = cv2.bitwise_and(risky, cv2.compare(blob, params.hole_prob, cv2.CMP_LT))
        keep = cv2.bitwise_and(keep, cv2.bitwise_not(holes))
    mm = cv2.addWeighted(z, 1000.0, z, 0.0, 0.5)
    out = np.zeros((h, w), np.uint16)
    np.copyto(out, mm.astype(np.uint16), where=keep > 0)
    return out


def render(scene: Scene, params: SynthParams, rng: np.random.Generator) -> RenderOutput:
    """Render colour, sensor depth, exact depth and the instance buffer of ``scene``."""
    buf = rasterize(scene)
    lut = scene.lookup_tables()
    light = scene.lighting
    inst = buf.inst
    bg = inst == BACKGROUND
    bg_col, bg_z = _background(scene)
    z_true = np.where(bg, bg_z, buf.z)

    sd = light.sun_dir.astype(np.float32)
    hv = sd + np.array([0.0, 0.0, -1.0], dtype=np.float32)
    hv /= np.linalg.norm(hv)
    gain = (light.exposure * light.wb_gains).astype(np.float32)
    glossy = lut["specular"] > 0.2
    alb = [np.ascontiguousarray(lut["albedo"][:, c]) for c in range(3)]
    h, w = inst.shape
    inst_i = inst.astype(np.intp)  # one index conversion for the four full-frame gathers
    nx, ny, nz = buf.n[0], buf.n[1], buf.n[2]
    # shading with OpenCV's SIMD element-wise ops (single pass each, no NumPy temporaries)
    lam = cv2.max(
        cv2.scaleAdd(nz, float(sd[2]), cv2.addWeighted(nx, float(sd[0]), ny, float(sd[1]), 0.0)),
        0.0,
    )
    fill = cv2.max(cv2.multiply(nz, -0.25), 0.0)
    shade = cv2.add(
        cv2.addWeighted(ny, -0.35 * light.ambient, lam, light.sun, 0.75 * light.ambient), fill
    )
    lit = cv2.multiply(shade, buf.tex)
    # Blinn-Phong on glossy materials only (view direction ~ -z)
    spec = np.zeros((h, w), np.float32)
    gi = np.flatnonzero(np.take(glossy, inst_i))
    if gi.size:
        ig = inst.reshape(-1)[gi]
        gz = nz.reshape(-1)[gi]
        nh = np.maximum(nx.reshape(-1)[gi] * hv[0] + ny.reshape(-1)[gi] * hv[1] + gz * hv[2], 0)
        sh = np.take(lut["shininess"], ig)
        nf = np.maximum(-gz, 0.0) ** sh
        spec.reshape(-1)[gi] = np.take(lut["specular"], ig) * (light.sun * nh**sh + 0.35 * nf * nf)
    bg_u8 = bg.view(np.uint8)
    luma = np.zeros((h, w), np.float32)
    planes = []
    bg_planes = cv2.split(bg_col)
    for c, wl in enumerate((0.3, 0.59, 0.11)):
        ch = cv2.add(cv2.multiply(np.take(alb[c], inst_i), lit), spec)
        cv2.copyTo(bg_planes[c], bg_u8, ch)
        luma = cv2.scaleAdd(ch, wl, luma)
        # display gamma 2.0 (sqrt): the look of sRGB's 2.2 at a third of the cost
        ch = cv2.sqrt(cv2.min(cv2.multiply(ch, float(gain[c])), 1.0))
        planes.append(cv2.convertScaleAbs(ch, alpha=255.0))
    img = cv2.merge(planes)
    if light.blur_px > 1:
        img = cv2.filter2D(img, -1, _motion_kernel(light.blur_px, light.blur_angle_deg))
    if light.color_noise > 0:
        noise = (_gaussian(rng, img.shape[:2]) * light.color_noise).astype(np.int16)
        img = cv2.add(img, cv2.merge([noise, noise, noise]), dtype=cv2.CV_8U)
    depth = sensor_depth(z_true, luma * light.exposure, spec, params, rng)
    return RenderOutput(np.ascontiguousarray(img), depth, z_true.astype(np.float32), inst, spec)
