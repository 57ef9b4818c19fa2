"""Clustering and segmentation scores for the lychee work (seed 003 §3.2-3.3).

ARI is scikit-learn's ``adjusted_rand_score``; mIoU and frequency-weighted IoU come from one
confusion matrix (``sklearn.metrics.confusion_matrix``).
"""

from __future__ import annotations

import numpy as np
from sklearn.metrics import adjusted_rand_score, confusion_matrix

from pickpoint.errors import ShapeError

__all__ = ["clustering_ari", "segmentation_iou"]


def clustering_ari(labels_true: np.ndarray, labels_pred: np.ndarray) -> float:
    """Adjusted Rand index of a fruit clustering against the true cluster ids (seed 003 §3.2)."""
    a, b = np.asarray(labels_true).ravel(), np.asarray(labels_pred).ravel()
    if a.shape != b.shape:
        raise ShapeError(f"label arrays differ in length: {a.shape[0]} vs {b.shape[0]}")
    return float(adjusted_rand_score(a, b))


def segmentation_iou(
    gt: np.ndarray, pred: np.ndarray, num_classes: int, ignore_index: int | None = 255
) -> dict[str, float | np.ndarray]:
    """Per-class IoU, mIoU and fwIoU of label masks (seed 003 §3.3).

    Args:
        gt, pred: integer masks of the same shape (any number of images stacked).
        num_classes: classes 0..num_classes-1; pixels with ``gt == ignore_index`` are skipped.

    Returns:
        ``{"iou": (C,) per class (NaN if absent from both), "miou": mean over classes present,
        "fwiou": sum_c freq_c * IoU_c with freq_c the ground-truth pixel share}``.
    """
    gt, pred = np.asarray(gt).ravel(), np.asarray(pred).ravel()
    if gt.shape != pred.shape:
        raise ShapeError(f"masks differ in size: {gt.shape[0]} vs {pred.shape[0]} pixels")
    if ignore_index is not None:
        keep = gt != ignore_index
        gt, pred = gt[keep], pred[keep]
    cm = confusion_matrix(gt, pred, labels=np.arange(num_classes)).astype(np.float64)
    inter = np.diag(cm)
    union = cm.sum(0) + cm.sum(1) - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(union > 0, inter / union, np.nan)
    freq = cm.sum(1) / max(cm.sum(), 1.0)
    return {
        "iou": iou,
        "miou": float(np.nanmean(iou)) if np.isfinite(iou).any() else float("nan"),
        "fwiou": float(np.nansum(freq * iou)),
    }
