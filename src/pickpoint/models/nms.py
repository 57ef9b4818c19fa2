"""Non-maximum suppression variants of seed 002 Table 1, and CWD-NMS (seed 002 §2.2.5 (4), Eq. 11).

Seed 002 compares, in Table 1, regular NMS with Weighted NMS [22], DIoU-NMS [23] and CIoU-NMS
[24], and proposes CWD-NMS, which clusters by CIoU and fuses each cluster by weights:

    M = sum_i W_i B_i / sum_i W_i,   B_i in {B | CIoU(M, B) > T},   W_i = S_i * CIoU(M, B_i)

with M the box of current highest score, S_i the scores and T the threshold. The four
hand-crafted rows of Table 1 (learning-based NMS [25] is not implemented), Gaussian Soft-NMS
(Bodla et al. 2017, not in Table 1, as a further baseline) and CWD-NMS sit behind
:func:`suppress`. The overlap formulas are torchvision's (``box_iou``, ``distance_box_iou``,
``complete_box_iou``, ``nms``); this module only writes the greedy clustering / fusion loop,
class by class, one row of overlaps against M per output: up to :data:`VECTOR_MAX` candidates
per class, ``_BLOCK`` rows at a time from the formulas op for op in NumPy (the same bits); above,
row-wise, one torchvision call (~0.3-0.6 ms of call overhead) per output.

Choices where the sources leave room (see the :func:`suppress` docstring for each variant):
Eq. 11 uses M on both sides; we read it as one pass - the cluster and weights are taken against
the seed box M, then M is replaced by the fused box (no re-clustering around the fused box).
Eq. 11's "CIUO(M, B)" in W_i is read as CIoU(M, B_i). The output score of a fused box is S_M.
Every hard variant suppresses on a strict ``>`` like torchvision's ``nms`` (DIoU-NMS as written
by its authors suppresses on ``>=``). Classes are kept apart by offsetting each class by
(max - min + 1) coordinates, not torchvision's (max + 1), which lets boxes with negative
coordinates cross into the next class.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torchvision import ops

from pickpoint.errors import ConfigError, DTypeError, ShapeError

__all__ = ["NMS_METHODS", "VECTOR_MAX", "Suppressed", "suppress"]

#: The variants of seed 002 Table 1 (less learning-based NMS), Soft-NMS, and CWD-NMS (Eq. 11).
NMS_METHODS: tuple[str, ...] = ("regular", "weighted", "diou", "ciou", "soft", "cwd")

#: Largest class (candidates after class separation) for the vectorised path, above it row-wise.
#: Memory: a block is ``_BLOCK`` x N float64 with ~10 temporaries (32 x 4096 x 8 B = 1 MiB each);
#: Soft-NMS keeps rows computed for boxes not yet taken, at worst N^2 float64 (128 MiB at 4096).
VECTOR_MAX = 4096
_BLOCK = 32
_EPS = 1e-7  # torchvision's eps of distance_box_iou / complete_box_iou
_OVERLAP = {"iou": ops.box_iou, "diou": ops.distance_box_iou, "ciou": ops.complete_box_iou}


@dataclass(frozen=True)
class Suppressed:
    """What survives suppression, sorted by descending score.

    Attributes:
        boxes: (M, 4) float32 xyxy pixels; for ``weighted`` and ``cwd`` the fused box of each
            cluster, otherwise the input box.
        scores: (M,) float32; for ``soft`` the decayed score at the moment the box was taken,
            for ``weighted`` / ``cwd`` the score S_M of the seed box, otherwise the input score.
        classes: (M,) int64 class labels.
        index: (M,) int64 index into the input of the box that seeded each output (the highest
            scoring member of its cluster).
    """

    boxes: np.ndarray
    scores: np.ndarray
    classes: np.ndarray
    index: np.ndarray

    def __post_init__(self) -> None:
        m = len(self.index)
        if self.boxes.shape != (m, 4) or self.scores.shape != (m,) or self.classes.shape != (m,):
            raise ShapeError(
                f"Suppressed fields disagree: boxes {self.boxes.shape}, scores "
                f"{self.scores.shape}, classes {self.classes.shape}, index {self.index.shape}"
            )

    def __len__(self) -> int:
        return len(self.index)


def _numpy(x: Any) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    return np.asarray(x)


def _check_config(method: str, iou: float, sigma: float, score_floor: float, max_det: int) -> None:
    if method not in NMS_METHODS:
        raise ConfigError(f"unknown NMS method {method!r}; known: {', '.join(NMS_METHODS)}")
    if method == "cwd" and iou < 0:
        raise ConfigError(
            f"cwd (seed 002 Eq. 11) needs the threshold T = iou >= 0 so that the weights "
            f"W_i = S_i * CIoU(M, B_i) of the cluster members are positive; got iou={iou}"
        )
    if not 0.0 <= iou <= 1.0:  # also rejects NaN
        raise ConfigError(f"iou must be in [0, 1], got {iou}")
    if method == "soft" and not (sigma > 0 and math.isfinite(sigma)):
        raise ConfigError(f"sigma (Gaussian Soft-NMS) must be finite and > 0, got {sigma}")
    if method == "soft" and not (score_floor >= 0 and math.isfinite(score_floor)):
        raise ConfigError(f"score_floor must be finite and >= 0, got {score_floor}")
    if isinstance(max_det, bool) or not isinstance(max_det, int | np.integer) or max_det < 1:
        raise ConfigError(f"max_det must be an integer >= 1, got {max_det!r}")


def _check_inputs(boxes: Any, scores: Any, classes: Any) -> tuple[np.ndarray, ...]:
    b, s = _numpy(boxes), _numpy(scores)
    if b.ndim != 2 or b.shape[1] != 4:
        raise ShapeError(f"boxes must be (N, 4) xyxy pixels, got shape {b.shape}")
    n = b.shape[0]
    if s.shape != (n,):
        raise ShapeError(f"scores must be (N,) = ({n},) to match boxes {b.shape}, got {s.shape}")
    c = np.zeros(n, np.int64) if classes is None else _numpy(classes)
    if c.shape != (n,):
        raise ShapeError(f"classes must be (N,) = ({n},) to match boxes {b.shape}, got {c.shape}")
    b, s = b.astype(np.float64), s.astype(np.float64)
    if not np.isfinite(b).all():
        row = int(np.nonzero(~np.isfinite(b).all(axis=1))[0][0])
        raise ShapeError(f"boxes must be finite; row {row} is {b[row].tolist()}")
    if not np.isfinite(s).all():
        i = int(np.nonzero(~np.isfinite(s))[0][0])
        raise ShapeError(f"scores must be finite; index {i} is {s[i]}")
    bad = (b[:, 2] < b[:, 0]) | (b[:, 3] < b[:, 1])
    if bad.any():
        row = int(np.nonzero(bad)[0][0])
        raise ShapeError(
            f"boxes must be xyxy with x1 >= x0 and y1 >= y0; row {row} is {b[row].tolist()}"
        )
    if (s < 0).any():
        i = int(np.nonzero(s < 0)[0][0])
        raise ShapeError(f"scores must be confidences >= 0; index {i} is {s[i]}")
    integral = c.dtype.kind in "iub" or (c.dtype.kind == "f" and np.array_equal(c, np.round(c)))
    if not integral:
        raise DTypeError(f"classes must be integer labels, got dtype {c.dtype}")
    return b, s, c.astype(np.int64)


def _offset(b: np.ndarray, label: np.ndarray) -> np.ndarray:
    """Shift each class into its own disjoint region (torchvision's batched_nms trick), so that
    boxes of different classes have IoU 0 and negative DIoU / CIoU. The span is max - min + 1, so
    negative coordinates are safe too; float64 keeps within-class geometry exact to ~1e-9 px."""
    span = float(b.max() - b.min()) + 1.0
    return b - b.min() + (label.astype(np.float64) * span)[:, None]


class _Rows:
    """Overlap rows of one class's boxes ``g`` against the boxes alive then, NaN (0/0 of empty
    boxes) -> 0, then ``post``, cached until taken: torchvision's box_iou / distance_box_iou /
    complete_box_iou op for op in NumPy for the next ``_BLOCK`` seeds, or torchvision row-wise."""

    def __init__(self, kind: str, g: np.ndarray, rowwise: bool, post: Callable | None = None):
        self.kind, self.g, self.post, self.cache = kind, g, post, {}
        self.block = 1 if rowwise else _BLOCK
        x0, y0, x1, y1 = g.T
        self.per = np.stack([x0, y0, x1, y1, (x1 - x0) * (y1 - y0), (x0 + x1) / 2, (y0 + y1) / 2])
        if kind == "ciou":  # torch's atan: NumPy's differs in the last bit
            with np.errstate(divide="ignore", invalid="ignore"):
                atan = torch.atan(torch.from_numpy((x1 - x0) / (y1 - y0))).numpy()
            self.per = np.concatenate([self.per, atan[None]])

    def fill(self, alive: np.ndarray, order: Any) -> None:
        """Rows of the first ``self.block`` alive uncached positions of ``order``."""
        self.cache = {p: v for p, v in self.cache.items() if alive[p]}
        r = [p for p in order[: 4 * self.block] if alive[p] and p not in self.cache][: self.block]
        cols = np.flatnonzero(alive)
        if self.block == 1:
            t = torch.from_numpy(self.g)
            out = _OVERLAP[self.kind](t[r], t[cols]).nan_to_num(0.0).numpy()
        else:
            out = np.nan_to_num(self._pairwise(r, cols), nan=0.0)
        out = out if self.post is None else self.post(out)
        self.cache.update((int(p), (cols, row)) for p, row in zip(r, out, strict=True))

    def _pairwise(self, r: list[int], cols: np.ndarray) -> np.ndarray:
        (ax0, ay0, ax1, ay1, a1, px, py, *tp) = self.per[:, r][:, :, None]
        (bx0, by0, bx1, by1, a2, gx, gy, *tg) = self.per[:, None, cols]
        with np.errstate(divide="ignore", invalid="ignore"):
            inter = np.maximum(np.minimum(ax1, bx1) - np.maximum(ax0, bx0), 0) * np.maximum(
                np.minimum(ay1, by1) - np.maximum(ay0, by0), 0
            )
            out = iou = inter / (a1 + a2 - inter)
            if self.kind != "iou":
                wx = np.maximum(np.maximum(ax1, bx1) - np.minimum(ax0, bx0), 0)
                wy = np.maximum(np.maximum(ay1, by1) - np.minimum(ay0, by0), 0)
                out = iou - ((px - gx) ** 2 + (py - gy) ** 2) / (wx**2 + wy**2 + _EPS)
            if self.kind == "ciou":
                v = (4 / (math.pi**2)) * (tp[0] - tg[0]) ** 2
                out = out - v / (1 - iou + v + _EPS) * v
        return out


def _greedy(
    rows: _Rows, raw: np.ndarray, s: np.ndarray, thr: float, fuse: bool, max_det: int
) -> tuple[list[int], list[np.ndarray]]:
    """Hard greedy loop on one class sorted by descending score (ties: lowest index first): take
    the best remaining box M, its cluster = {B : overlap(M, B) > thr}, M included; fuse the
    cluster's ``raw`` boxes by W_i = S_i * overlap(M, B_i) if ``fuse``; drop the cluster; repeat."""
    alive = np.ones(len(s), bool)
    seeds: list[int] = []
    fused: list[np.ndarray] = []
    while len(seeds) < max_det and (left := np.flatnonzero(alive)).size:
        m = int(left[0])
        if m not in rows.cache:
            rows.fill(alive, left)
        cols, row = rows.cache.pop(m)
        member, j = alive[cols] & (row > thr), np.searchsorted(cols, m)
        row[j], member[j] = 1.0, True  # overlap(M, M) = 1 by definition, also for zero-area M
        idx = cols[member]
        seeds.append(m)
        if fuse:
            w = s[idx] * row[member]
            total = w.sum()
            fused.append((w[:, None] * raw[idx]).sum(0) / total if total > 0 else raw[m])
        alive[idx] = False
    return seeds, fused


def _soft(rows: _Rows, s: np.ndarray, floor: float, max_det: int) -> tuple[list[int], list[float]]:
    """Gaussian Soft-NMS (Bodla et al. 2017) on one class: take the best box M, decay every other
    remaining score by ``rows``' exp(-IoU(M, B_i)^2 / sigma), drop those below ``floor``, repeat."""
    s, alive = s.copy(), s >= floor
    seeds: list[int] = []
    taken: list[float] = []
    while alive.any() and len(seeds) < max_det:
        cur = np.where(alive, s, -1.0)
        m = int(np.argmax(cur))  # first maximum: lowest index on ties
        if m not in rows.cache:
            rows.fill(alive, [m] if rows.block == 1 else np.argsort(-cur, kind="stable"))
        seeds.append(m)
        taken.append(float(s[m]))
        alive[m] = False
        cols, decay = rows.cache.pop(m)
        rest = alive[cols]
        s[cols[rest]] = s[cols[rest]] * decay[rest]
        alive &= s >= floor
    return seeds, taken


def _by_class(
    method: str, g: np.ndarray, b: np.ndarray, s: np.ndarray, label: np.ndarray, **kw: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Run the loop class by class and merge the outputs in the order one loop over all classes
    would take them: by score rank (hard variants), by (-taken score, index) (``soft``)."""
    order, n = np.argsort(-s, kind="stable"), kw["max_det"]
    index, vals, fused = [], [], []
    for k in range(int(label.max()) + 1):
        mine = np.flatnonzero(label == k) if method == "soft" else order[label[order] == k]
        rowwise = len(mine) > VECTOR_MAX
        if method == "soft":
            decay = lambda x: torch.exp(torch.from_numpy(-(x**2) / kw["sigma"])).numpy()  # noqa: E731
            got, taken = _soft(_Rows("iou", g[mine], rowwise, decay), s[mine], kw["floor"], n)
            vals += taken
        else:
            rows = _Rows({"weighted": "iou", "cwd": "ciou"}.get(method, method), g[mine], rowwise)
            fuse = method in ("weighted", "cwd")
            got, boxes = _greedy(rows, b[mine], s[mine], kw["iou"], fuse, n)
            fused += boxes
        index += mine[got].tolist()
    index = np.asarray(index, np.int64)
    if method == "soft":
        pick = np.lexsort((index, -np.asarray(vals)))[:n]
        return index[pick], np.asarray(vals)[pick], None
    rank = np.empty(len(s), np.int64)
    rank[order] = np.arange(len(s))
    pick = np.argsort(rank[index])[:n]
    return index[pick], s[index[pick]], np.asarray(fused).reshape(-1, 4)[pick] if fused else None


def suppress(
    boxes: Any,
    scores: Any,
    method: str = "cwd",
    iou: float = 0.5,
    classes: Any = None,
    *,
    sigma: float = 0.5,
    score_floor: float = 0.001,
    max_det: int = 300,
) -> Suppressed:
    """Suppress (or fuse) overlapping detections with one of :data:`NMS_METHODS`.

    Args:
        boxes: (N, 4) xyxy pixels, numpy or torch, x1 >= x0 and y1 >= y0, finite.
        scores: (N,) confidences >= 0.
        method: one of seed 002 Table 1's variants or ``"cwd"`` (Eq. 11):

            - ``regular``: ``torchvision.ops.nms``, B suppressed when IoU(M, B) > iou.
            - ``weighted``: Weighted NMS (Zhou et al. 2017, seed 002 [22]): cluster =
              {B : IoU(M, B) > iou}, fused box sum W_i B_i / sum W_i, W_i = S_i IoU(M, B_i).
            - ``diou``: DIoU-NMS (seed 002 [23]): suppressed when IoU - d^2 / c^2 > iou (d: centre
              distance, c: diagonal of the enclosing box).
            - ``ciou``: CIoU-NMS (seed 002 [24]): suppressed when CIoU(M, B) > iou (DIoU less the
              aspect-ratio term alpha v).
            - ``soft``: Gaussian Soft-NMS (Bodla et al. 2017): s_i <- s_i exp(-IoU(M, B_i)^2 /
              sigma); boxes whose score is below ``score_floor`` are dropped. There is no hard
              threshold: ``iou`` is unused (but still range-checked). Identical boxes are not
              merged; their scores decay by exp(-1 / sigma) per taken copy.
            - ``cwd``: CWD-NMS, seed 002 §2.2.5 (4) Eq. 11: cluster = {B : CIoU(M, B) > T}
              with T = ``iou`` (M is in it, CIoU(M, M) = 1), W_i = S_i CIoU(M, B_i), fused box
              sum W_i B_i / sum W_i, score S_M. T must be >= 0 so all weights are positive.

        iou: threshold in [0, 1] (T of Eq. 11 for ``cwd``).
        classes: (N,) integer labels, or None for one class. Boxes of different classes never
            suppress or fuse with each other.
        sigma: Gaussian width of ``soft``.
        score_floor: ``soft`` drops boxes whose (decayed) score falls below this.
        max_det: at most this many outputs (the highest scoring ones).

    Returns:
        :class:`Suppressed`, sorted by descending score. A cluster of zero-score boxes fuses to
        its seed box. Zero-area boxes overlap nothing but themselves.

    Raises:
        ConfigError: unknown method, iou outside [0, 1], bad sigma / score_floor / max_det.
        ShapeError: boxes not (N, 4), scores or classes not (N,), non-finite values, x1 < x0
            or y1 < y0, negative scores.
        DTypeError: non-integer class labels.

    Example:
        >>> out = suppress([[0, 0, 10, 10], [1, 0, 11, 10]], [0.9, 0.6], "cwd", iou=0.5)
        >>> out.boxes.astype(float).round(3).tolist(), out.index.tolist()
        ([[0.352, 0.0, 10.352, 10.0]], [0])
        >>> round(float(out.scores[0]), 2)  # S_M
        0.9
    """
    _check_config(method, float(iou), float(sigma), float(score_floor), max_det)
    b, s, c = _check_inputs(boxes, scores, classes)
    if len(b) == 0:
        return Suppressed(
            np.zeros((0, 4), np.float32),
            np.zeros(0, np.float32),
            np.zeros(0, np.int64),
            np.zeros(0, np.int64),
        )
    label = np.unique(c, return_inverse=True)[1].reshape(-1)
    g = _offset(b, label)
    out_boxes: np.ndarray | None = None
    if method == "regular":
        index = ops.nms(torch.from_numpy(g), torch.from_numpy(s), float(iou))[:max_det].numpy()
        out_scores = s[index]
    else:
        kw = {"iou": float(iou), "sigma": float(sigma), "floor": float(score_floor)}
        index, out_scores, out_boxes = _by_class(method, g, b, s, label, max_det=max_det, **kw)
    return Suppressed(
        boxes=(b[index] if out_boxes is None else out_boxes).astype(np.float32).reshape(-1, 4),
        scores=np.asarray(out_scores, np.float32).reshape(-1),
        classes=c[index],
        index=index.astype(np.int64),
    )
