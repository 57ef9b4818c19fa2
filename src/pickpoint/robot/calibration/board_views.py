"""Synthetic views of the circle board with exact ground truth: the calibration test data.

Seed 002 §2.3 calibrates with about 30 images of a plane circle board taken while the arm
moves the eye-in-hand camera "to different viewing angles and distances". This module makes
such a set where the answer is known exactly:

* :func:`sample_camera_poses` draws ``T_camera_board`` poses the way an arm would place the
  camera: a distance, a tilt away from the board normal, a heading around it, a roll about the
  optical axis, and a place in the image for the board (so the views cover the whole image,
  corners included), keeping the whole board in view;
* :func:`render_view` renders the camera image of the board through the camera's lens
  distortion: every sub-pixel is turned into a ray (``cv2.undistortPoints``), the ray meets the
  board plane, and the board artwork (:func:`~.board.board_coverage`) is sampled there
  (``cv2.remap``); sub-pixels are averaged (the pixel's area), a clutter background fills the
  rest, then optional blur, a linear light gradient and additive Gaussian noise;
* :func:`write_view_set` writes a folder of views with ``truth.json``.

What the renderer does not model (docs/calibration.md, "Synthetic views"): motion blur,
rolling shutter, vignetting, defocus varying with depth, sensor non-linearity, JPEG artefacts,
a board that is not flat, and printer scale errors (the truth is the board as described).
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pickpoint.errors import ConfigError
from pickpoint.files import INCOMPLETE_MARKER, mark_incomplete
from pickpoint.rgbd.camera import Intrinsics
from pickpoint.rgbd.transforms import check_rigid_transform
from pickpoint.robot.calibration.board import CircleBoard, artwork_layout, board_coverage

__all__ = [
    "DEFAULT_TRUE_INTRINSICS",
    "render_view",
    "sample_camera_poses",
    "write_view_set",
]

#: A realistic 640 x 480 RGB-D colour camera (RealSense-D435-like colour stream): the truth
#: of the synthetic views; mild barrel/pincushion mix, small decentering, k3 = 0.
DEFAULT_TRUE_INTRINSICS = Intrinsics(
    615.3, 614.8, 322.4, 238.9, 640, 480, (0.08, -0.15, 0.0012, -0.0009, 0.0)
)

#: Paper and ink reflectance (RGB, 0..1) of the printed board.
_PAPER = np.array([0.86, 0.85, 0.82])
_INK = np.array([0.07, 0.07, 0.08])


def _range(name: str, value: Sequence[float], low: float, high: float) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a (min, max) pair, got {value!r}") from None
    if not (math.isfinite(a) and math.isfinite(b) and low <= a <= b <= high):
        raise ConfigError(f"{name} must satisfy {low:g} <= min <= max <= {high:g}, got {value!r}")
    return a, b


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) smallest rotation taking unit vector ``a`` onto unit vector ``b``."""
    axis = np.cross(a, b)
    s, c = float(np.linalg.norm(axis)), float(np.dot(a, b))
    if s < 1e-12:
        return np.eye(3)
    rvec = axis / s * math.atan2(s, c)
    return cv2.Rodrigues(rvec)[0]


def _board_outline(board: CircleBoard, per_edge: int = 16) -> np.ndarray:
    """(M, 3) points along the printed board's edge, board frame (m)."""
    sw, sh = board.size_m
    ew, eh = board.pattern_extent_m
    x0, y0 = -(sw - ew) / 2.0, -(sh - eh) / 2.0
    t = np.linspace(0.0, 1.0, per_edge, endpoint=False)
    xs, ys = x0 + sw * t, y0 + sh * t
    edges = [
        np.stack([xs, np.full_like(xs, y0)], 1),
        np.stack([np.full_like(ys, x0 + sw), ys], 1),
        np.stack([xs[::-1] + sw / per_edge, np.full_like(xs, y0 + sh)], 1),
        np.stack([np.full_like(ys, x0), ys[::-1] + sh / per_edge], 1),
    ]
    pts = np.concatenate(edges)
    return np.concatenate([pts, np.zeros((len(pts), 1))], 1)


def _in_view(
    T: np.ndarray, outline: np.ndarray, intr: Intrinsics, border_px: float, max_r2: float
) -> bool:
    """True when every outline point is in front of the camera and projects inside the image."""
    cam = outline @ T[:3, :3].T + T[:3, 3]
    if np.any(cam[:, 2] <= 0.05):
        return False
    xy = cam[:, :2] / cam[:, 2:]
    if np.any(np.sum(xy**2, 1) > max_r2):  # beyond the image's field: distortion may fold back
        return False
    rvec = cv2.Rodrigues(T[:3, :3])[0]
    uv = cv2.projectPoints(outline, rvec, T[:3, 3], intr.K, np.array(intr.distortion))[0]
    uv = uv.reshape(-1, 2)
    lo, hi = border_px, np.array([intr.width - 1 - border_px, intr.height - 1 - border_px])
    return bool(np.all(uv >= lo) and np.all(uv <= hi))


def sample_camera_poses(
    board: CircleBoard,
    n: int,
    rng: np.random.Generator,
    distance_m: Sequence[float] = (0.25, 0.6),
    tilt_deg: Sequence[float] = (0.0, 40.0),
    roll_deg: Sequence[float] = (-180.0, 180.0),
    intrinsics: Intrinsics = DEFAULT_TRUE_INTRINSICS,
    border_px: float = 8.0,
    max_tries: int = 500,
) -> list[np.ndarray]:
    """``n`` camera poses around ``board`` as an arm would take them, whole board in view.

    Each pose: an aim point on the pattern and a pixel where the camera sees it; a distance
    from the camera to the aim point and a tilt of that viewing ray away from the board normal,
    uniform in their ranges; a heading around the normal, uniform in [0°, 360°); a roll about
    the optical axis, uniform in ``roll_deg`` (0 = board rows along image x). The pixels visit
    the 3 x 3 cells of the image in a shuffled cycle, uniform within a cell; in a corner cell
    the pixel is in the cell's outer quarter and the aim point is a corner of the pattern, so
    that the corners of the image, where distortion is largest, are covered. Elsewhere the
    aim point is uniform over the pattern. The camera is turned to put the aim point on its
    pixel. Poses whose board outline (printed edge, through the lens distortion) comes
    closer than ``border_px`` to the image border are drawn again.

    Args:
        board: the board.
        n: number of poses.
        rng: the only source of randomness (same state, same poses).
        distance_m: (min, max) distance from the camera to the aim point, metres.
        tilt_deg: (min, max) angle between the viewing ray and the board normal, degrees.
        roll_deg: (min, max) roll about the optical axis, degrees.
        intrinsics: the camera whose image must hold the board.
        border_px: free pixels between the board's edge and the image border.
        max_tries: draws per pose before giving up.

    Returns:
        ``n`` (4, 4) float64 ``T_camera_board`` (board frame -> camera optical frame, metres).

    Raises:
        ConfigError: bad ranges, or no pose with the board in view after ``max_tries`` draws
            (board too large for ``distance_m``).
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise ConfigError(f"n must be a non-negative integer, got {n!r}")
    dist = _range("distance_m", distance_m, 0.05, 5.0)
    tilt = _range("tilt_deg", tilt_deg, 0.0, 80.0)
    roll = _range("roll_deg", roll_deg, -360.0, 360.0)
    outline = _board_outline(board)
    ew, eh = board.pattern_extent_m
    kinv = np.linalg.inv(intrinsics.K)
    corners = np.array([[0, 0, 1], [intrinsics.width - 1, intrinsics.height - 1, 1.0]])
    max_r2 = 1.2 * float(np.max(np.sum((corners @ kinv.T)[:, :2] ** 2, 1)))
    ex = np.array([1.0, 0.0, 0.0])
    cells = [(i % 3, i // 3) for i in rng.permutation(9)]  # 3x3 image cells, visited in turn
    poses = []
    for k in range(n):
        for _ in range(max_tries):
            d = rng.uniform(*dist)
            theta = math.radians(rng.uniform(*tilt))
            phi = rng.uniform(0.0, 2.0 * math.pi)
            psi = math.radians(rng.uniform(*roll))
            cu, cv = cells[k % len(cells)]
            fu, fv = (cu + rng.uniform()) / 3.0, (cv + rng.uniform()) / 3.0
            if cu != 1 and cv != 1:  # an image corner: a pattern corner near the image corner
                aim = np.array([ew * rng.integers(0, 2), eh * rng.integers(0, 2), 0.0])
                fu, fv = (fu + cu // 2) / 2.0, (fv + cv // 2) / 2.0
            else:
                aim = np.array([ew * rng.uniform(0.0, 1.0), eh * rng.uniform(0.0, 1.0), 0.0])
            u, v = fu * (intrinsics.width - 1), fv * (intrinsics.height - 1)
            # the viewer is on the printed side, i.e. along -z of the board frame
            back = np.array(
                [math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), -math.cos(theta)]
            )
            centre = aim + d * back
            z = -back
            x = ex - np.dot(ex, z) * z
            x /= np.linalg.norm(x)
            R_bc = np.stack([x, np.cross(z, x), z], 1)  # camera axes in the board frame
            R_bc = R_bc @ cv2.Rodrigues(np.array([0.0, 0.0, psi]))[0]
            ray = kinv @ np.array([u, v, 1.0])
            Q = _rotation_between(np.array([0.0, 0.0, 1.0]), ray / np.linalg.norm(ray))
            R_bc = R_bc @ Q.T
            T = np.eye(4)
            T[:3, :3] = R_bc.T
            T[:3, 3] = -R_bc.T @ centre
            if _in_view(T, outline, intrinsics, border_px, max_r2):
                poses.append(check_rigid_transform(T, f"sampled pose {k}"))
                break
        else:
            raise ConfigError(
                f"no camera pose with the whole {board.size_m[0]:.3f} x {board.size_m[1]:.3f} m "
                f"board in the {intrinsics.width}x{intrinsics.height} image after {max_tries} "
                f"draws (distance_m={dist}, tilt_deg={tilt}); use larger distances"
            )
    return poses


@functools.lru_cache(maxsize=2)  # 44 MB per 640x480 camera at s = 3
def _pixel_rays(intrinsics: Intrinsics, supersample: int) -> np.ndarray:
    """(H*s, W*s, 2) float64 undistorted normalised coordinates of every sub-pixel centre.

    Sub-pixel ``k`` of pixel ``j`` is at ``j + (k + 1/2)/s - 1/2``. The inverse distortion is
    iterated and checked against ``cv2.projectPoints``.
    """
    s = supersample
    w, h = intrinsics.width, intrinsics.height
    us = (np.arange(w * s) + 0.5) / s - 0.5
    vs = (np.arange(h * s) + 0.5) / s - 0.5
    uu, vv = np.meshgrid(us, vs)
    pix = np.stack([uu, vv], -1).reshape(-1, 1, 2)
    K, dist = intrinsics.K, np.array(intrinsics.distortion, dtype=np.float64)
    grid = np.arange(len(pix)).reshape(h * s, w * s)
    check = np.concatenate([grid[0], grid[-1], grid[:, 0], grid[:, -1], grid[::7, ::7].ravel()])
    for iterations in (10, 60):  # mild lenses converge to ~1e-12 px in 10 fixed-point steps
        crit = (cv2.TERM_CRITERIA_COUNT, iterations, 0.0)
        xy = cv2.undistortPointsIter(pix, K, dist, None, None, crit).reshape(-1, 2)
        xyz = np.concatenate([xy[check], np.ones((len(check), 1))], 1)
        back = cv2.projectPoints(xyz, np.zeros(3), np.zeros(3), K, dist)[0].reshape(-1, 2)
        err = float(np.max(np.abs(back - pix[check, 0])))  # the border and every 7th sub-pixel
        if err <= 1e-6:
            break
    if err > 1e-3:
        raise ConfigError(
            f"the lens distortion {intrinsics.distortion} cannot be inverted over the image "
            f"(round-trip error {err:.3g} px); the synthetic renderer needs a monotonic lens"
        )
    out = xy.reshape(h * s, w * s, 2)
    out.setflags(write=False)
    return out


def _clutter(w: int, h: int, rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) float RGB 0..1 background: smooth colour field, rectangles and bars."""
    grey = rng.uniform(0.2, 0.7, size=(5, 7, 1))
    field = (grey + rng.uniform(-0.12, 0.12, size=(5, 7, 3))).astype(np.float32)
    bg = cv2.resize(field, (w, h), interpolation=cv2.INTER_CUBIC)
    for _ in range(int(rng.integers(4, 9))):
        colour = tuple(float(c) for c in rng.uniform(0.05, 0.9, 3))
        x0, y0 = int(rng.integers(0, w)), int(rng.integers(0, h))
        bw, bh = int(rng.integers(40, 220)), int(rng.integers(40, 220))
        if rng.random() < 0.5:
            cv2.rectangle(bg, (x0, y0), (x0 + bw, y0 + bh), colour, -1, cv2.LINE_AA)
        else:
            cv2.line(bg, (x0, y0), (x0 + bw, y0 - bh), colour, int(rng.integers(6, 20)))
    return np.clip(bg, 0.0, 1.0)


def render_view(
    board: CircleBoard,
    intrinsics: Intrinsics,
    T_camera_board: np.ndarray,
    rng: np.random.Generator | None = None,
    noise_sigma: float = 2.0,
    blur_sigma_px: float = 0.0,
    light_gradient: float = 0.0,
    supersample: int = 3,
    brightness: float = 1.0,
) -> np.ndarray:
    """(H, W, 3) uint8 RGB image of ``board`` seen by ``intrinsics`` at ``T_camera_board``.

    Args:
        board: the board (its artwork: :func:`~.board.board_coverage`).
        intrinsics: the camera, lens distortion included (OpenCV k1, k2, p1, p2[, k3]).
        T_camera_board: (4, 4) board frame -> camera optical frame, metres.
        rng: source of the clutter, light direction and noise; ``None`` = ``default_rng(0)``.
        noise_sigma: standard deviation of the additive Gaussian noise, grey levels (0..255).
        blur_sigma_px: Gaussian blur (defocus) standard deviation, pixels; 0 = none.
        light_gradient: relative illumination change from the image centre to its edge along
            a random direction (0.3 = 70 % .. 130 %); 0 = uniform.
        supersample: sub-pixels per pixel side; each pixel is the mean of ``s * s`` samples.
        brightness: illumination scale (1.0 puts the paper at about 219 grey levels).

    Returns:
        RGB uint8, clipped to 0..255 after noise.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    if isinstance(supersample, bool) or not isinstance(supersample, int) or supersample < 1:
        raise ConfigError(f"supersample must be an integer >= 1, got {supersample!r}")
    for name, value, high in (
        ("noise_sigma", noise_sigma, 64.0),
        ("blur_sigma_px", blur_sigma_px, 20.0),
        ("light_gradient", light_gradient, 0.9),
        ("brightness", brightness, 4.0),
    ):
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if not (ok and math.isfinite(value) and 0.0 <= value <= high):
            raise ConfigError(f"{name} must be a number in [0, {high:g}], got {value!r}")
    T = check_rigid_transform(T_camera_board, "T_camera_board")
    w, h, s = intrinsics.width, intrinsics.height, supersample
    # ray of every sub-pixel -> board plane: [X, Y, 1] ~ [r1 r2 t]^-1 [x, y, 1]
    rays = _pixel_rays(intrinsics, s)
    M_inv = np.linalg.inv(np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]]))
    q = rays @ M_inv[:, :2].T + M_inv[:, 2]
    front = q[..., 2] > 1e-9
    qz = np.where(front, q[..., 2], 1.0)
    # artwork resolution: ~1.5 artwork px per sub-pixel where the board is nearest, capped so
    # that the artwork stays under 4096 px a side
    near = float(np.min((_board_outline(board, 2) @ T[:3, :3].T + T[:3, 3])[:, 2]))
    cap = 4096.0 / max(board.size_m)
    px_per_m = float(np.clip(1.5 * intrinsics.fx * s / max(near, 1e-3), min(1000.0, cap), cap))
    _, _, u0, v0 = artwork_layout(board, px_per_m)
    map_u = np.where(front, u0 + px_per_m * q[..., 0] / qz, -1e6).astype(np.float32)
    map_v = np.where(front, v0 + px_per_m * q[..., 1] / qz, -1e6).astype(np.float32)
    cover = board_coverage(board, px_per_m)
    art = np.stack([cover, np.ones_like(cover)], -1)
    sampled = cv2.remap(art, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    sampled = sampled.reshape(h, s, w, s, 2).mean(axis=(1, 3))
    ink, mask = sampled[..., 0:1], sampled[..., 1:2]
    bg = _clutter(w, h, rng)
    img = _PAPER * mask + (_INK - _PAPER) * ink + (1.0 - mask) * bg
    if light_gradient > 0:
        a = rng.uniform(0.0, 2.0 * math.pi)
        uu, vv = np.meshgrid(np.arange(w) - (w - 1) / 2.0, np.arange(h) - (h - 1) / 2.0)
        ramp = (uu * math.cos(a) + vv * math.sin(a)) / (0.5 * math.hypot(w, h))
        img = img * (1.0 + light_gradient * ramp)[..., None]
    img = img * (255.0 * brightness)
    if blur_sigma_px > 0:
        img = cv2.GaussianBlur(img.astype(np.float32), (0, 0), blur_sigma_px)
    if noise_sigma > 0:
        img = img + rng.normal(0.0, noise_sigma, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def write_view_set(
    folder: str | Path,
    board: CircleBoard,
    intrinsics: Intrinsics = DEFAULT_TRUE_INTRINSICS,
    n: int = 30,
    seed: int = 0,
    pose_kw: dict[str, Any] | None = None,
    **render_kw: Any,
) -> Path:
    """Write ``n`` synthetic views of ``board`` with their exact ground truth.

    Layout of ``folder``: ``images/view_000.png`` ... (BGR on disk, ``cv2.imwrite``),
    ``board.yaml`` (:meth:`~.board.CircleBoard.save`) and ``truth.json``::

        {"intrinsics": {...Intrinsics.to_dict()...},
         "views": {"view_000": {"T_camera_board": [[4 x 4]]}, ...},
         "render": {"seed": 0, "n": 30, "noise_sigma": 2.0, ..., "poses": {...}}}

    Args:
        folder: output folder (created; views of the same names are overwritten, other files
            in ``images/`` are refused so that a set never mixes two runs).
        board, intrinsics: the truth.
        n: number of views; seed: seeds the one ``numpy`` generator (same seed, same bytes).
        pose_kw: keyword arguments of :func:`sample_camera_poses` (distance_m, tilt_deg, ...).
        render_kw: keyword arguments of :func:`render_view` (noise_sigma, blur_sigma_px, ...).

    Returns:
        ``folder`` as a :class:`~pathlib.Path`.
    """
    folder = Path(folder)
    pose_kw = dict(pose_kw or {})
    names = [f"view_{i:03d}.png" for i in range(n)] if isinstance(n, int) else []
    if (folder / "images").is_dir():
        extra = sorted({p.name for p in (folder / "images").iterdir()} - set(names))
        if extra:
            shown = ", ".join(extra[:3]) + (", ..." if len(extra) > 3 else "")
            raise ConfigError(
                f"{folder / 'images'} already holds {len(extra)} other files ({shown}); write "
                "the view set into a new folder"
            )
    mark_incomplete(folder, f"pickpoint synthetic board views, seed {seed}")
    rng = np.random.default_rng(seed)
    poses = sample_camera_poses(board, n, rng, intrinsics=intrinsics, **pose_kw)
    (folder / "images").mkdir(parents=True, exist_ok=True)
    views = {}
    for i, T in enumerate(poses):
        name = f"view_{i:03d}"
        img = render_view(board, intrinsics, T, rng=rng, **render_kw)
        cv2.imwrite(str(folder / "images" / f"{name}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        views[name] = {"T_camera_board": T.tolist()}
    board.save(folder / "board.yaml")
    defaults = {"noise_sigma": 2.0, "blur_sigma_px": 0.0, "light_gradient": 0.0, "supersample": 3}
    render = {"seed": seed, "n": n, **defaults, **render_kw, "poses": pose_kw}
    truth = {"intrinsics": intrinsics.to_dict(), "views": views, "render": render}
    (folder / "truth.json").write_text(json.dumps(truth, indent=2) + "\n", encoding="utf-8")
    (folder / INCOMPLETE_MARKER).unlink()
    return folder
