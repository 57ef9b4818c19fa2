"""Box matching of the seed 001 method (:mod:`pickpoint.pipeline.methods.tmppd`, step 1-2).

Pure NumPy / SciPy functions on boxes (N, 4) xyxy in pixels: which combined box and stem box
belong to each detected tomato (:func:`match_tomatoes`, one-to-one by containment with SciPy's
Hungarian solver), and which of a ``tomato`` / ``immature`` pair of one fruit to keep
(:func:`ripeness_duplicates`, IoU from torchvision).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

__all__ = ["containment", "match_tomatoes", "ripeness_duplicates"]


def containment(inner: np.ndarray, outer: np.ndarray) -> np.ndarray:
    """(N, M) share of each inner box's area inside each outer box, ``|I n O| / |I|``.

    Boxes (N, 4) and (M, 4) xyxy pixels; a zero-area inner box scores 0.

    Example:
        >>> containment([[0, 0, 10, 10]], [[0, 0, 20, 20], [5, 0, 20, 20]]).tolist()
        [[1.0, 0.5]]
    """
    a = np.asarray(inner, np.float64).reshape(-1, 4)[:, None]
    b = np.asarray(outer, np.float64).reshape(-1, 4)[None]
    w = np.clip(np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0]), 0, None)
    h = np.clip(np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1]), 0, None)
    area = (a[..., 2] - a[..., 0]) * (a[..., 3] - a[..., 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(area > 0, w * h / area, 0.0)


def ripeness_duplicates(xyxy: np.ndarray, conf: np.ndarray, ripe: np.ndarray, iou: float
                        ) -> np.ndarray:  # fmt: skip
    """(N,) bool, True for detections to keep: of each ``tomato`` / ``immature`` pair with IoU
    >= ``iou`` (boxes (N, 4) xyxy pixels, ``ripe`` (N,) bool) the less confident is dropped.

    Example: one fruit seen as both stages (IoU 0.82), a second fruit apart:

        >>> b = np.array([[0, 0, 10, 10], [0, 0, 10, 11], [50, 50, 60, 60.]])
        >>> ripeness_duplicates(b, np.array([0.6, 0.9, 0.8]), np.array([True, False, True]),
        ...                     0.7).tolist()
        [False, True, True]
    """
    import torch
    from torchvision.ops import box_iou

    b = np.asarray(xyxy, np.float64).reshape(-1, 4)
    keep = np.ones(len(b), bool)
    ripe = np.asarray(ripe, bool)
    if ripe.all() or not ripe.any() or iou >= 1.0:
        return keep
    r, u = np.flatnonzero(ripe), np.flatnonzero(~ripe)
    ov = box_iou(torch.from_numpy(b[r]), torch.from_numpy(b[u])).numpy()
    conf = np.asarray(conf, np.float64)
    for i, j in zip(*np.nonzero(ov >= iou), strict=True):
        a, c = r[i], u[j]
        keep[c if conf[a] >= conf[c] else a] = False
    return keep


def _assign(score: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Row -> column (-1 none): one-to-one, the most valid pairs, then the highest total score
    (Hungarian, :func:`scipy.optimize.linear_sum_assignment`)."""
    out = np.full(score.shape[0], -1, np.int64)
    if not valid.any():
        return out
    big = 1.0 + 2.0 * float(np.abs(score[valid]).max()) * min(score.shape)
    rows, cols = linear_sum_assignment(np.where(valid, -score, big))
    keep = valid[rows, cols]
    out[rows[keep]] = cols[keep]
    return out


def _point_box_distance(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(N, M) distance of each point (N, 2) to each box (M, 4), 0 inside."""
    p = points[:, None]
    dx = np.maximum(np.maximum(boxes[None, :, 0] - p[..., 0], p[..., 0] - boxes[None, :, 2]), 0)
    dy = np.maximum(np.maximum(boxes[None, :, 1] - p[..., 1], p[..., 1] - boxes[None, :, 3]), 0)
    return np.hypot(dx, dy)


def match_tomatoes(
    tomatoes: np.ndarray,
    combined: np.ndarray,
    stems: np.ndarray,
    tops: np.ndarray,
    contain_min: float = 0.7,
    stem_gap: float = 0.25,
) -> tuple[np.ndarray, np.ndarray]:
    """Combined box and stem box of each tomato (step 2 of the module docstring).

    Args:
        tomatoes (T, 4), combined (C, 4), stems (S, 4): boxes xyxy, pixels.
        tops: (T, 2) the top of each tomato (its calyx keypoint, else its box's top centre).
        contain_min: least containment for a tomato / stem to belong to a combined box.
        stem_gap: largest distance, in tomato box heights, from a tomato's top to a stem box
            for a tomato whose combined box gives it none.

    Returns:
        (T,) int64 index into ``combined`` and (T,) int64 index into ``stems``, -1 for none.

    Example: two tomatoes side by side, one combined box over the left one, a stem box in it
    and a second stem box just above the right tomato:

        >>> t = np.array([[0, 40, 40, 80], [60, 40, 100, 80.]])
        >>> c = np.array([[0, 0, 42, 80.]])
        >>> s = np.array([[15, 0, 25, 38], [75, 20, 85, 37.]])
        >>> comb, stem = match_tomatoes(t, c, s, np.array([[20, 40], [80, 40.]]))
        >>> comb.tolist(), stem.tolist()
        ([0, -1], [0, 1])
    """
    t, c, s = (np.asarray(x, np.float64).reshape(-1, 4) for x in (tomatoes, combined, stems))
    comb = np.full(len(t), -1, np.int64)
    stem = np.full(len(t), -1, np.int64)
    if len(t) == 0:
        return comb, stem
    if len(c):
        a_tc = containment(t, c)
        comb = _assign(a_tc, a_tc >= contain_min)
    used = np.zeros(len(s), bool)
    if len(c) and len(s):
        a_sc = containment(s, c)
        stem_of_comb = np.full(len(c), -1, np.int64)
        by_stem = _assign(a_sc, a_sc >= contain_min)
        stem_of_comb[by_stem[by_stem >= 0]] = np.flatnonzero(by_stem >= 0)
        has = comb >= 0
        stem[has] = stem_of_comb[comb[has]]
        used[stem[stem >= 0]] = True
    need = np.flatnonzero(stem < 0)
    free = np.flatnonzero(~used)
    if need.size and free.size:
        height = np.maximum(t[need, 3] - t[need, 1], 1e-9)
        gap = _point_box_distance(np.asarray(tops, np.float64)[need], s[free]) / height[:, None]
        pick = _assign(-gap, gap <= stem_gap)
        ok = pick >= 0
        stem[need[ok]] = free[pick[ok]]
    return comb, stem
