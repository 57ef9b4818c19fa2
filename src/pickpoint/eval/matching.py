"""One-to-one matching of predictions to ground truth, and the counts built on it.

Used for precision / recall / F1 at a confidence threshold (seed 001 Table 1), seed 002's
recall and accuracy (§2.2.6), and the picking-point errors of matched pairs (seed 000 Table 1,
seed 001 Fig. 12).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from pickpoint.errors import ShapeError
from pickpoint.eval.coco import box_iou
from pickpoint.eval.instances import Instances

__all__ = ["Match", "match_instances", "DetectionCounts", "detection_counts"]


@dataclass(frozen=True)
class Match:
    """Matched pairs in one image: ``pred[i]`` <-> ``gt[j]`` for (i, j) in zip(pred, gt)."""

    pred: np.ndarray
    gt: np.ndarray
    iou: np.ndarray


def match_instances(
    pred: Instances, gt: Instances, iou_threshold: float = 0.5, class_aware: bool = True
) -> Match:
    """Match predictions to ground truth one-to-one by maximum total IoU (Hungarian).

    Pairs need IoU >= ``iou_threshold`` and, when ``class_aware``, the same class. The
    assignment maximises the summed IoU (``scipy.optimize.linear_sum_assignment``), which for
    a picking-point error is fairer than greedy confidence order: a confident but loose box
    does not steal the ground truth of a tight one.
    """
    iou = box_iou(pred.boxes, gt.boxes)
    if class_aware and iou.size:
        iou = np.where(pred.classes[:, None] == gt.classes[None, :], iou, 0.0)
    allowed = iou >= iou_threshold
    if not allowed.any():
        e = np.zeros(0, np.int64)
        return Match(e, e, np.zeros(0))
    rows, cols = linear_sum_assignment(np.where(allowed, -iou, 1.0))
    keep = allowed[rows, cols]
    return Match(rows[keep], cols[keep], iou[rows[keep], cols[keep]])


@dataclass(frozen=True)
class DetectionCounts:
    """True/false positives and false negatives, with the rates built on them."""

    tp: int
    fp: int
    fn: int

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else 0.0

    @property
    def recall(self) -> float:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else 0.0

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        return 2 * p * r / (p + r) if p + r else 0.0

    @property
    def accuracy(self) -> float:
        """TP / (TP + FP + FN): detection accuracy as seed 002 §2.2.6 reports it (our reading;
        the paper gives no formula and detection has no true negatives)."""
        n = self.tp + self.fp + self.fn
        return self.tp / n if n else 0.0


def detection_counts(
    predictions: Sequence[Instances],
    ground_truth: Sequence[Instances],
    conf: float = 0.25,
    iou_threshold: float = 0.5,
    class_ids: Sequence[int] | None = None,
) -> DetectionCounts:
    """TP / FP / FN over a dataset at confidence ``conf`` and IoU ``iou_threshold``.

    ``class_ids`` restricts the count to those classes (both sides); default all.
    """
    if len(predictions) != len(ground_truth):
        raise ShapeError(
            f"{len(predictions)} prediction sets for {len(ground_truth)} ground-truth images"
        )
    tp = fp = fn = 0
    for pred, gt in zip(predictions, ground_truth, strict=True):
        keep = pred.scores >= conf if pred.scores is not None else np.ones(len(pred), bool)
        if class_ids is not None:
            keep &= np.isin(pred.classes, class_ids)
            gt = gt.select(np.isin(gt.classes, class_ids))
        pred = pred.select(keep)
        m = match_instances(pred, gt, iou_threshold)
        tp += len(m.pred)
        fp += len(pred) - len(m.pred)
        fn += len(gt) - len(m.gt)
    return DetectionCounts(tp, fp, fn)
