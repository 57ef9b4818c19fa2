"""Two views of a frame for the second look: the frame and its mirror image, fused per bunch.

Beyond seed 000 (docs/second-look.md, "Flip views"; docs/decisions.md). The detector is run on
the network input and on its left-right mirror (one batch of two), the mirror's candidates are
mapped back (:func:`mirror_candidates`) and each bunch's two readings are averaged
(:func:`fuse_views`) before the second look reads them. A bunch is pickable or not whatever
side its peduncle leaves the bunch on, so the mirror is a valid second opinion; the training
dataloader flips left-right too (``fliplr``), so the network has seen both.

Ultralytics' own test-time augmentation (``augment=True``) is not used: it maps back only the
boxes of a mirrored view, not pose keypoints, and it merges the views by NMS, which keeps the
higher of two scores. The two readings of a bunch are averaged instead, as weighted box fusion
does (Solovyev et al. 2021, two views of equal weight), which also halves the score of a
candidate only one view found; keeping the higher score did as well in a quick check on the
calibration frames (docs/second-look.md, "Flip views"; results in docs/results/starbl-flip-views/).
"""

from __future__ import annotations

import numpy as np

from pickpoint.boxes import box_iou
from pickpoint.errors import ConfigError, ShapeError
from pickpoint.models.second_look import TTA_MODES, Candidates

__all__ = [
    "FUSE_IOU",
    "TTA_MODES",
    "check_tta",
    "fuse_views",
    "mirror_candidates",
    "mirrored",
    "two_view_candidates",
]

#: Box IoU at which a candidate of the frame and one of the mirror are the same bunch.
FUSE_IOU = 0.55


def check_tta(tta: object, source: str) -> str:
    """``tta`` if it is one of :data:`TTA_MODES`; refused with ``source`` in the message."""
    if tta not in TTA_MODES:
        raise ConfigError(f"{source}: tta must be one of {list(TTA_MODES)}, got {tta!r}")
    return str(tta)


def mirrored(image: np.ndarray) -> np.ndarray:
    """The (H, W, C) image mirrored left-right, as a contiguous copy."""
    if image.ndim != 3:
        raise ShapeError(f"mirrored: expected an (H, W, C) image, got shape {image.shape}")
    return np.ascontiguousarray(image[:, ::-1])


def mirror_candidates(cand: Candidates, width: float) -> Candidates:
    """Candidates found on the mirror of a ``width``-pixel-wide image, in the image's own pixels.

    Continuous pixel coordinates (corner origin) map x -> ``width`` - x, as the training
    dataloader's flip does: a box [x1, y1, x2, y2] becomes [W - x2, y1, W - x1, y2] and the
    picking point (x, y) becomes (W - x, y).
    """
    if not width > 0:
        raise ConfigError(f"mirror_candidates: width must be > 0 pixels, got {width}")
    b = cand.xyxy.copy()
    b[:, 0] = width - cand.xyxy[:, 2]
    b[:, 2] = width - cand.xyxy[:, 0]
    p = cand.point.copy()
    p[:, 0] = width - cand.point[:, 0]
    return Candidates(b, cand.cls.copy(), cand.conf.copy(), p, cand.point_conf.copy())


def fuse_views(a: Candidates, b: Candidates, iou: float = FUSE_IOU) -> Candidates:
    """One candidate set from two views' candidates of the same frame (both in its pixels).

    Greedy pairing, highest score of ``a`` first: a candidate of ``a`` pairs with the
    unpaired candidate of ``b`` of the same class with the largest box IoU, if that IoU is at
    least ``iou``. A pair becomes one candidate: the mean of the two boxes, scores, points and
    point confidences. A candidate without a partner keeps its box and point with half its
    score (the other view scored it 0: under the candidate gate). Returns the fused
    candidates, highest score first (stable: ``a``'s before ``b``'s at equal scores).
    """
    if not 0.0 < iou <= 1.0:
        raise ConfigError(f"fuse_views: iou must be in (0, 1], got {iou}")
    if len(a) == 0 or len(b) == 0:
        one = a if len(b) == 0 else b
        return _sorted(one.xyxy, one.cls, one.conf / 2, one.point, one.point_conf)
    ious = box_iou(a.xyxy.astype(np.float64), b.xyxy.astype(np.float64))
    ious[a.cls[:, None] != b.cls[None, :]] = -1.0
    partner = np.full(len(a), -1, np.int64)
    free = np.ones(len(b), bool)
    for i in np.argsort(-a.conf, kind="stable"):
        row = np.where(free, ious[i], -1.0)
        j = int(np.argmax(row))
        if row[j] >= iou:
            partner[i] = j
            free[j] = False
    paired = partner >= 0
    j = partner[paired]
    xyxy = a.xyxy.copy()
    xyxy[paired] = (a.xyxy[paired] + b.xyxy[j]) / 2
    conf = a.conf / 2
    conf[paired] = (a.conf[paired] + b.conf[j]) / 2
    point = a.point.copy()
    point[paired] = (a.point[paired] + b.point[j]) / 2
    pconf = a.point_conf.copy()
    pconf[paired] = (a.point_conf[paired] + b.point_conf[j]) / 2
    return _sorted(
        np.concatenate([xyxy, b.xyxy[free]]),
        np.concatenate([a.cls, b.cls[free]]),
        np.concatenate([conf, b.conf[free] / 2]),
        np.concatenate([point, b.point[free]]),
        np.concatenate([pconf, b.point_conf[free]]),
    )


def two_view_candidates(result: object, mirror_result: object, width: float) -> Candidates:
    """The fused candidates of one frame from the detector's Ultralytics-style ``Results`` on
    the frame and on its mirror (:func:`mirrored`); ``width`` is the frame's width, pixels."""
    from pickpoint.models.second_look import candidates_from_results

    back = mirror_candidates(candidates_from_results(mirror_result), width)
    return fuse_views(candidates_from_results(result), back)


def _sorted(xyxy, cls, conf, point, pconf) -> Candidates:
    order = np.argsort(-np.asarray(conf), kind="stable")
    return Candidates(xyxy[order], cls[order], conf[order], point[order], pconf[order])
