"""Non-maximum suppression variants of seed 002 Table 1, and CWD-NMS (seed 002 §2.2.5 (4), Eq. 11).

Seed 002 compares, in Table 1, regular NMS with Weighted NMS [22], DIoU-NMS [23] and CIoU-NMS
[24], and proposes CWD-NMS, which clusters by CIoU and fuses each cluster by weights:

    M = sum_i W_i B_i / sum_i W_i,   B_i in {B | CIoU(M, B) > T},   W_i = S_i * CIoU(M, B_i)

with M the box of current highest score, S_i the scores and T the threshold. The four
hand-crafted rows of Table 1 (learning-based NMS [25] is not implemented), Gaussian Soft-NMS
(Bodla et al. 2017, not in Table 1, as a further baseline) and CWD-NMS sit behind
:func:`suppress`. The overlap formulas are torchvision's (``box_iou``, ``distance_box_iou``,
``complete_box_iou``, ``nms``); this module only writes the greedy clustering / fusion loop, one
row of overlaps against M per iteration.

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

__all__ = ["NMS_METHODS", "Suppressed", "suppress"]

#: The variants of seed 002 Table 1 (less learning-based NMS), Soft-NMS, and CWD-NMS (Eq. 11).
NMS_METHODS: tuple[str, ...] = ("regular", "weighted", "diou", "ciou", "soft", "cwd")

_Pairwise = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
_OVERLAP: dict[str, _Pairwise] = {
    "weighted": ops.box_iou,
    "diou": ops.distance_box_iou,
    "ciou": ops.complete_box_iou,
    "cwd": ops.complete_box_iou,
}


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


def _offset(b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Shift each class into its own disjoint region (torchvision's batched_nms trick), so that
    boxes of different classes have IoU 0 and negative DIoU / CIoU. The span is max - min + 1, so
    negative coordinates are safe too; float64 keeps within-class geometry exact to ~1e-9 px."""
    _, label = np.unique(c, return_inverse=True)
    span = float(b.max() - b.min()) + 1.0
    return b - b.min() + (label.astype(np.float64) * span)[:, None]


def _greedy(
    geo: torch.Tensor,
    raw: torch.Tensor,
    s: torch.Tensor,
    overlap: _Pairwise,
    thr: float,
    fuse: bool,
    max_det: int,
) -> tuple[list[int], list[torch.Tensor]]:
    """Hard greedy loop: take the best remaining box M, its cluster = {B : overlap(M, B) > thr},
    M included; fuse the cluster's ``raw`` boxes by W_i = S_i * overlap(M, B_i) if ``fuse``;
    drop the cluster; repeat."""
    remaining = torch.argsort(s, descending=True, stable=True)  # ties: lowest index first
    seeds: list[int] = []
    fused: list[torch.Tensor] = []
    while remaining.numel() and len(seeds) < max_det:
        m = remaining[0]
        row = overlap(geo[m][None], geo[remaining])[0].nan_to_num(0.0)  # 0/0 of empty boxes
        row[0] = 1.0  # overlap(M, M) = 1 by definition, also for zero-area M
        member = row > thr
        member[0] = True
        seeds.append(int(m))
        if fuse:
            idx = remaining[member]
            w = s[idx] * row[member]
            total = w.sum()
            fused.append((w[:, None] * raw[idx]).sum(0) / total if total > 0 else raw[m])
        remaining = remaining[~member]
    return seeds, fused


def _soft(
    geo: torch.Tensor, s: torch.Tensor, sigma: float, floor: float, max_det: int
) -> tuple[list[int], list[float]]:
    """Gaussian Soft-NMS (Bodla et al. 2017): take the best box M, decay every other remaining
    score by exp(-IoU(M, B_i)^2 / sigma), drop scores below ``floor``, repeat."""
    s = s.clone()
    alive = torch.nonzero(s >= floor).flatten()
    seeds: list[int] = []
    taken: list[float] = []
    while alive.numel() and len(seeds) < max_det:
        j = int(torch.argmax(s[alive]))  # first maximum: lowest index on ties
        m = alive[j]
        seeds.append(int(m))
        taken.append(float(s[m]))
        rest = torch.cat([alive[:j], alive[j + 1 :]])
        iou = ops.box_iou(geo[m][None], geo[rest])[0].nan_to_num(0.0)
        s[rest] = s[rest] * torch.exp(-(iou**2) / sigma)
        alive = rest[s[rest] >= floor]
    return seeds, taken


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
    raw, ts = torch.from_numpy(b), torch.from_numpy(s)
    geo = torch.from_numpy(_offset(b, c))
    out_boxes: np.ndarray | None = None
    if method == "regular":
        index = ops.nms(geo, ts, float(iou))[:max_det].numpy()
        out_scores = s[index]
    elif method == "soft":
        seeds, taken = _soft(geo, ts, float(sigma), float(score_floor), max_det)
        index, out_scores = np.asarray(seeds, np.int64), np.asarray(taken)
    else:
        fuse = method in ("weighted", "cwd")
        seeds, fused = _greedy(geo, raw, ts, _OVERLAP[method], float(iou), fuse, max_det)
        index = np.asarray(seeds, np.int64)
        out_scores = s[index]
        if fuse:
            out_boxes = torch.stack(fused).numpy()
    index = index.astype(np.int64)
    return Suppressed(
        boxes=(b[index] if out_boxes is None else out_boxes).astype(np.float32).reshape(-1, 4),
        scores=np.asarray(out_scores, np.float32).reshape(-1),
        classes=c[index],
        index=index,
    )
