"""Offline augmentation applied consistently to colour, depth and labels.

* seed 000 §2.1.2 (x5): original, horizontal flip (keypoints flipped through ``flip_idx``),
  random brightness, Gaussian noise, brightness + noise. Geometry (the flip) is applied to colour
  *and* depth; photometric changes only to colour; depth may get its own noise
  (``depth_sigma_mm``).
* seed 001 §2.3 (x7): original, affine (camera position / angle), Gaussian blur + noise, random
  occlusion masks, brightness, and two random combinations of these four.

Keypoints move exactly with the pixels: labels are in corner-origin coordinates, OpenCV warps in
pixel-centre coordinates, so a label point ``p`` maps to ``M (p - 0.5) + 0.5``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from pickpoint.data.formats.common import ImageAnn, ObjectAnn
from pickpoint.errors import DTypeError, ShapeError


@dataclass
class Sample:
    """``color`` (H, W, 3) uint8 RGB, ``depth`` (H, W) uint16 mm, ``ann`` in pixel coordinates."""

    color: np.ndarray
    depth: np.ndarray
    ann: ImageAnn

    def __post_init__(self) -> None:
        if self.color.ndim != 3 or self.color.shape[2] != 3:
            raise ShapeError(f"Sample.color: expected (H, W, 3), got {self.color.shape}")
        if self.color.dtype != np.uint8:
            raise DTypeError(f"Sample.color: expected uint8, got {self.color.dtype}")
        if self.depth.shape != self.color.shape[:2]:
            raise ShapeError(
                f"Sample.depth: expected {self.color.shape[:2]}, got {self.depth.shape}"
            )
        if self.depth.dtype != np.uint16:
            raise DTypeError(f"Sample.depth: expected uint16 millimetres, got {self.depth.dtype}")


def _with(sample: Sample, color=None, depth=None, objects=None) -> Sample:  # noqa: ANN001
    ann = replace(sample.ann, objects=sample.ann.objects if objects is None else objects)
    return Sample(
        sample.color if color is None else color, sample.depth if depth is None else depth, ann
    )


def hflip(sample: Sample, flip_idx: Sequence[int] | None = None) -> Sample:
    """Mirror colour and depth left-right; ``x -> W - x``; keypoints permuted by ``flip_idx``."""
    w = sample.color.shape[1]
    objs = []
    for o in sample.ann.objects:
        kp = o.keypoints.copy()
        lab = kp[:, 2] > 0
        kp[lab, 0] = w - kp[lab, 0]
        if flip_idx is not None:
            kp = kp[list(flip_idx)]
        x0, y0, x1, y1 = o.box
        objs.append(ObjectAnn(o.cls, (w - x1, y0, w - x0, y1), kp))
    return _with(
        sample,
        np.ascontiguousarray(sample.color[:, ::-1]),
        np.ascontiguousarray(sample.depth[:, ::-1]),
        objs,
    )


def brightness(sample: Sample, factor: float) -> Sample:
    """Scale colour by ``factor`` (depth untouched)."""
    col = np.clip(sample.color.astype(np.float32) * np.float32(factor) + 0.5, 0, 255)
    return _with(sample, col.astype(np.uint8))


def gaussian_noise(
    sample: Sample, rng: np.random.Generator, sigma: float = 8.0, depth_sigma_mm: float = 0.0
) -> Sample:
    """Add N(0, sigma) to colour; optionally N(0, depth_sigma_mm) to valid depth pixels."""
    col = sample.color.astype(np.float32) + rng.normal(0.0, sigma, sample.color.shape).astype(
        np.float32
    )
    depth = sample.depth
    if depth_sigma_mm > 0:
        d = depth.astype(np.float32) + rng.normal(0.0, depth_sigma_mm, depth.shape).astype(
            np.float32
        )
        depth = np.where(depth > 0, np.clip(np.rint(d), 1, 65535), 0).astype(np.uint16)
    return _with(sample, np.clip(col + 0.5, 0, 255).astype(np.uint8), depth)


def blur_noise(
    sample: Sample, rng: np.random.Generator, ksize: int = 5, sigma: float = 6.0
) -> Sample:
    """Gaussian blur then Gaussian noise on colour (seed 001 §2.3: noise and motion blur)."""
    k = int(ksize) | 1
    blurred = cv2.GaussianBlur(sample.color, (k, k), 0)
    return gaussian_noise(_with(sample, blurred), rng, sigma)


def affine(sample: Sample, matrix: np.ndarray, min_visible: float = 0.3) -> Sample:
    """Warp by the 2x3 pixel-centre ``matrix`` (as ``cv2.warpAffine``): colour bilinear, depth
    nearest (no invented depths), borders 0. Boxes become the envelope of their warped corners,
    clipped to the image; boxes keeping less than ``min_visible`` of their area are dropped;
    keypoints leaving the image become unlabelled (v = 0).
    """
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (2, 3):
        raise ShapeError(f"affine: matrix must be 2x3, got {m.shape}")
    h, w = sample.color.shape[:2]
    col = cv2.warpAffine(
        sample.color,
        m,
        (w, h),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    dep = cv2.warpAffine(
        sample.depth,
        m,
        (w, h),
        flags=cv2.INTER_NEAREST,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )

    def tf(xy: np.ndarray) -> np.ndarray:
        return (xy - 0.5) @ m[:, :2].T + m[:, 2] + 0.5

    objs = []
    for o in sample.ann.objects:
        x0, y0, x1, y1 = o.box
        c = tf(np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]]))
        bx0, by0 = c.min(axis=0)
        bx1, by1 = c.max(axis=0)
        full = max((bx1 - bx0) * (by1 - by0), 1e-9)
        cx0, cy0, cx1, cy1 = max(bx0, 0), max(by0, 0), min(bx1, w), min(by1, h)
        if cx1 <= cx0 or cy1 <= cy0 or (cx1 - cx0) * (cy1 - cy0) < min_visible * full:
            continue
        kp = o.keypoints.copy()
        lab = kp[:, 2] > 0
        if lab.any():
            kp[lab, :2] = tf(kp[lab, :2])
        out = lab & ~((kp[:, 0] >= cx0) & (kp[:, 0] <= cx1) & (kp[:, 1] >= cy0) & (kp[:, 1] <= cy1))
        kp[out] = 0.0
        objs.append(ObjectAnn(o.cls, (cx0, cy0, cx1, cy1), kp))
    return _with(sample, col, dep, objs)


def random_affine(
    sample: Sample,
    rng: np.random.Generator,
    max_deg: float = 10.0,
    scale: tuple[float, float] = (0.85, 1.15),
    max_shift: float = 0.08,
) -> Sample:
    """Rotation, scale and shift about the image centre (seed 001 §2.3 camera pose change)."""
    h, w = sample.color.shape[:2]
    m = cv2.getRotationMatrix2D(
        ((w - 1) / 2, (h - 1) / 2), rng.uniform(-max_deg, max_deg), rng.uniform(*scale)
    )
    m[:, 2] += rng.uniform(-max_shift, max_shift, 2) * (w, h)
    return affine(sample, m)


def occlusion(
    sample: Sample,
    rng: np.random.Generator,
    n: tuple[int, int] = (1, 4),
    size: tuple[float, float] = (0.05, 0.2),
) -> Sample:
    """Random filled rectangles on colour (seed 001 §2.3 occlusion masks). Visible keypoints
    under a mask become occluded (v 2 -> 1). Depth is not changed (a paint-over, not an object).
    """
    h, w = sample.color.shape[:2]
    col = sample.color.copy()
    masks = []
    for _ in range(int(rng.integers(n[0], n[1] + 1))):
        bw, bh = (rng.uniform(*size, 2) * (w, h)).astype(int) + 1
        x0, y0 = int(rng.integers(0, max(w - bw, 1))), int(rng.integers(0, max(h - bh, 1)))
        col[y0 : y0 + bh, x0 : x0 + bw] = rng.integers(0, 256, 3, dtype=np.uint8)
        masks.append((x0, y0, x0 + bw, y0 + bh))
    objs = []
    for o in sample.ann.objects:
        kp = o.keypoints.copy()
        for x0, y0, x1, y1 in masks:
            hit = (
                (kp[:, 2] == 2)
                & (kp[:, 0] >= x0)
                & (kp[:, 0] < x1)
                & (kp[:, 1] >= y0)
                & (kp[:, 1] < y1)
            )
            kp[hit, 2] = 1
        objs.append(ObjectAnn(o.cls, o.box, kp))
    return _with(sample, col, None, objs)


def augment_x5(
    sample: Sample,
    rng: np.random.Generator,
    flip_idx: Sequence[int] | None = None,
    depth_sigma_mm: float = 0.0,
) -> list[tuple[str, Sample]]:
    """Seed 000 §2.1.2: original + flip + brightness + noise + brightness & noise (x5)."""
    b = rng.uniform(0.6, 1.4)
    b2 = rng.uniform(0.6, 1.4)
    return [
        ("orig", sample),
        ("flip", hflip(sample, flip_idx)),
        ("bright", brightness(sample, b)),
        ("noise", gaussian_noise(sample, rng, rng.uniform(5, 15), depth_sigma_mm)),
        (
            "bright_noise",
            gaussian_noise(brightness(sample, b2), rng, rng.uniform(5, 15), depth_sigma_mm),
        ),
    ]


_X7_OPS = ("affine", "blur_noise", "occlusion", "bright")


def _apply(name: str, s: Sample, rng: np.random.Generator) -> Sample:
    if name == "affine":
        return random_affine(s, rng)
    if name == "blur_noise":
        return blur_noise(s, rng, int(rng.choice([3, 5, 7])), rng.uniform(3, 10))
    if name == "occlusion":
        return occlusion(s, rng)
    return brightness(s, rng.uniform(0.6, 1.4))


def enforce_pickability(
    sample: Sample, rule: tuple[int, int] = (0, 1), keep_occluded: bool = False
) -> Sample:
    """Keep the seed 000 §2.1.3 class rule after an augmentation hid a picking point.

    ``rule = (pickable, non_pickable)``: an object of class ``pickable`` whose keypoint is no
    longer visible (v < 2: painted over by an occlusion mask or moved out of the image by an
    affine warp) becomes ``non_pickable``; its hidden keypoint is kept with v = 1 when
    ``keep_occluded`` (seed 001 ``pi_NO``), else cleared to ``0 0 0`` (the dataset's default).
    """
    pick, non_pick = rule
    objs = []
    for o in sample.ann.objects:
        if o.cls == pick and (o.keypoints[:, 2] < 2).any():
            kp = o.keypoints.copy()
            if not keep_occluded:
                kp[kp[:, 2] < 2] = 0.0
            o = ObjectAnn(non_pick, o.box, kp)
        objs.append(o)
    return _with(sample, objects=objs)


def augment_x7(
    sample: Sample,
    rng: np.random.Generator,
    pickable_rule: tuple[int, int] | None = None,
    keep_occluded: bool = False,
) -> list[tuple[str, Sample]]:
    """Seed 001 §2.3: original + the four single operations + two random combinations (x7).

    With ``pickable_rule`` (e.g. ``(0, 1)`` for pickpoint's classes), bunches whose picking
    point an augmentation hid are relabelled (:func:`enforce_pickability`).
    """
    out = [("orig", sample)] + [(op, _apply(op, sample, rng)) for op in _X7_OPS]
    for c in range(2):
        k = int(rng.integers(2, 5))
        ops = [_X7_OPS[i] for i in sorted(rng.choice(4, size=k, replace=False))]
        s = sample
        for op in ops:
            s = _apply(op, s, rng)
        out.append((f"combo{c + 1}", s))
    if pickable_rule is not None:
        out = [(n, enforce_pickability(s, pickable_rule, keep_occluded)) for n, s in out]
    return out
