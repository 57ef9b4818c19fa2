"""COCO-protocol average precision for boxes (IoU) and keypoints (OKS).

seed 000 §2.3 reports P-/NP-mAP50 and mAP50-95 per bunch class and PP-mAP with "the OKS threshold
in place of the IoU threshold"; seed 001 Eq. 1 defines the same OKS. Seed 001's Eq. 2 is *not* COCO
AP: ``AP@s = sum_p delta(OKS_p > s) / sum_p 1`` is the share of predictions whose OKS exceeds ``s``
(0.5 there), a precision at one threshold with no ranking by confidence; it is
:func:`oks_share_above`, beside the COCO AP of :func:`average_precision`. This module reproduces
pycocotools' ``COCOeval`` (greedy matching in confidence order per image and class, crowd-free, up
to ``max_dets`` detections per image, precision envelope sampled at 101 recall points) without its
JSON round trip. ``tests/eval/test_coco.py`` checks agreement with pycocotools to 0.005 (in
practice 1e-12).

Why not ``ultralytics.utils.metrics.ap_per_class``: Ultralytics matches predictions to ground truth
by descending IoU rather than by confidence and integrates a linearly interpolated PR curve with
``np.trapz``, so its numbers differ from COCO's by up to a few points on small sets. pickpoint
reports the COCO protocol; the experiment runners record Ultralytics' own ``val`` numbers beside it
for comparison with the papers, which used them.

Keypoint defaults (documented choice): sigma = 1 / K per keypoint, and object area = 0.53 * box
area, both as Ultralytics does for non-COCO keypoint sets, so PP-mAP is comparable with the seed
papers' Ultralytics-based numbers. With K = 1 that sigma is 1: OKS > 0.5 then holds within about
1.2 x 2 x sqrt(0.53 area) pixels - most of the box - so PP-mAP says little about the point itself.
Every table therefore also reports OKS-AP with :data:`STRICT_SIGMA` (0.035, between COCO's eye and
shoulder sigmas: OKS 0.5 at about 7 px for a 100 x 150 px bunch) and PCK at 5/10/20 px
(:meth:`pickpoint.eval.points.PointErrors.pck`). Ground-truth objects with no visible keypoint are
ignored in keypoint AP (COCO's rule), so non-pickable bunches do not count as missed picking
points.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pickpoint.boxes import box_iou  # re-exported: eval's matching imports it from here
from pickpoint.errors import ConfigError, ShapeError
from pickpoint.eval.instances import Instances

__all__ = [
    "IOU_THRESHOLDS",
    "STRICT_SIGMA",
    "APResult",
    "box_iou",
    "oks",
    "average_precision",
    "oks_share_above",
]

IOU_THRESHOLDS = np.linspace(0.5, 0.95, 10)
_RECALL_POINTS = np.linspace(0.0, 1.0, 101)
AREA_FACTOR = 0.53  # Ultralytics' box-area -> object-area factor for OKS
#: A realistic per-keypoint sigma for a picking point (module docstring); configurable.
STRICT_SIGMA = 0.035


def oks(
    pred_kpts: np.ndarray,
    gt: Instances,
    sigmas: np.ndarray,
    areas: np.ndarray | None = None,
) -> np.ndarray:
    """Object keypoint similarity (seed 000 Eq. 1, seed 001 Eq. 1), pycocotools' variant.

    Args:
        pred_kpts: (N, K, 2) predicted keypoints, pixels.
        gt: ground truth with keypoints (M, K, 2) and visibility.
        sigmas: (K,) per-keypoint sigma.
        areas: (M,) object areas; default ``0.53 * box area``.

    Returns:
        (N, M) OKS. For a ground truth with no visible keypoint, the distance is measured to
        its box enlarged by 2x on each side, as pycocotools does (such objects are ignored in
        AP anyway).
    """
    pred = np.asarray(pred_kpts, np.float64)
    n, m = pred.shape[0], len(gt)
    out = np.zeros((n, m))
    if n == 0 or m == 0:
        return out
    if gt.keypoints is None or pred.shape[1] != gt.num_keypoints:
        raise ShapeError(f"predicted {pred.shape[1]} keypoints, ground truth {gt.num_keypoints}")
    var = (2.0 * np.asarray(sigmas, np.float64)) ** 2
    if areas is None:
        areas = AREA_FACTOR * np.prod(gt.boxes[:, 2:] - gt.boxes[:, :2], axis=1)
    vis = gt.keypoint_visible
    for j in range(m):  # M ground-truth objects, vectorised over predictions and keypoints
        g = gt.keypoints[j]
        if vis[j].any():
            d2 = np.sum((pred - g[None]) ** 2, axis=2)
            e = d2 / var / (areas[j] + np.spacing(1)) / 2.0
            out[:, j] = np.exp(-e[:, vis[j]]).mean(axis=1)
        else:
            x0, y0, x1, y1 = gt.boxes[j]
            w, h = x1 - x0, y1 - y0
            lo, hi = np.array([x0 - w, y0 - h]), np.array([x0 + 2 * w, y0 + 2 * h])
            d = np.maximum(0, lo - pred) + np.maximum(0, pred - hi)
            e = np.sum(d**2, axis=2) / var / (areas[j] + np.spacing(1)) / 2.0
            out[:, j] = np.exp(-e).mean(axis=1)
    return out


@dataclass(frozen=True)
class APResult:
    """Average precision per class and threshold.

    Attributes:
        ap: (C, T) AP per class and IoU/OKS threshold; NaN for classes without ground truth.
        thresholds: (T,) thresholds (0.50:0.05:0.95).
        class_ids: (C,) the class ids of the rows.
        num_gt: (C,) non-ignored ground-truth objects per class.
        precision: (T, 101, C) interpolated precision at the 101 recall points (-1 = undefined).
    """

    ap: np.ndarray
    thresholds: np.ndarray
    class_ids: np.ndarray
    num_gt: np.ndarray
    precision: np.ndarray

    def _row(self, cls: int | None) -> np.ndarray:
        if cls is None:
            return self.ap
        return self.ap[list(self.class_ids).index(cls)][None]

    def map50(self, cls: int | None = None) -> float:
        """AP at threshold 0.5, for one class or the mean over classes with ground truth."""
        vals = self._row(cls)[:, 0]
        return float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan")

    def map50_95(self, cls: int | None = None) -> float:
        """AP averaged over thresholds 0.50:0.95, for one class or the mean over classes."""
        vals = self._row(cls).mean(axis=1)
        return float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan")


def _match_image(sim: np.ndarray, gt_ignore: np.ndarray, thresholds: np.ndarray):
    """Greedy COCO matching of score-sorted detections; returns (T, D) matched, ignored."""
    t_n, d_n = len(thresholds), sim.shape[0]
    dt_matched = np.zeros((t_n, d_n), bool)
    dt_ignored = np.zeros((t_n, d_n), bool)
    order_g = np.argsort(gt_ignore, kind="stable")  # non-ignored ground truth first
    sim = sim[:, order_g]
    g_ign = gt_ignore[order_g]
    for ti, t in enumerate(thresholds):
        gt_taken = np.zeros(sim.shape[1], bool)
        for d in range(d_n):
            best, m = min(t, 1 - 1e-10), -1
            for g in range(sim.shape[1]):
                if gt_taken[g]:
                    continue
                if m > -1 and not g_ign[m] and g_ign[g]:
                    break
                if sim[d, g] < best:
                    continue
                best, m = sim[d, g], g
            if m == -1:
                continue
            gt_taken[m] = True
            dt_matched[ti, d] = True
            dt_ignored[ti, d] = g_ign[m]
    return dt_matched, dt_ignored


def average_precision(
    predictions: Sequence[Instances],
    ground_truth: Sequence[Instances],
    kind: str = "bbox",
    class_ids: Sequence[int] | None = None,
    sigmas: Sequence[float] | None = None,
    max_dets: int = 100,
    thresholds: np.ndarray = IOU_THRESHOLDS,
) -> APResult:
    """COCO AP over a dataset.

    Args:
        predictions, ground_truth: one :class:`Instances` per image, same order.
        kind: ``"bbox"`` (IoU) or ``"keypoints"`` (OKS).
        class_ids: classes to evaluate (default: all classes seen in the ground truth).
        sigmas: per-keypoint sigma for OKS (default ``1 / K`` each, see module docstring).
        max_dets: detections kept per image, highest score first.

    Returns:
        :class:`APResult`.
    """
    if len(predictions) != len(ground_truth):
        raise ShapeError(
            f"{len(predictions)} prediction sets for {len(ground_truth)} ground-truth images"
        )
    if kind not in ("bbox", "keypoints"):
        raise ConfigError(f"kind must be 'bbox' or 'keypoints', got {kind!r}")
    if class_ids is None:
        seen = [g.classes for g in ground_truth if len(g)]
        class_ids = sorted(set(np.concatenate(seen).tolist())) if seen else []
    thresholds = np.asarray(thresholds, np.float64)
    c_n, t_n = len(class_ids), len(thresholds)
    ap = np.full((c_n, t_n), np.nan)
    prec = -np.ones((t_n, len(_RECALL_POINTS), c_n))
    num_gt = np.zeros(c_n, np.int64)
    for ci, c in enumerate(class_ids):
        scores, matched, ignored = [], [], []
        for pred, gt in zip(predictions, ground_truth, strict=True):
            if pred.scores is None:
                raise ShapeError("predictions need scores")
            p = pred.select(pred.classes == c)
            g = gt.select(gt.classes == c)
            order = np.argsort(-p.scores, kind="mergesort")[:max_dets]
            if kind == "bbox":
                g_ign = np.zeros(len(g), bool)
                sim = box_iou(p.boxes[order], g.boxes)
            else:
                if p.keypoints is None or (len(g) and g.keypoints is None):
                    raise ShapeError("keypoint AP needs keypoints in predictions and ground truth")
                g_ign = ~g.keypoint_visible.any(axis=1) if len(g) else np.zeros(0, bool)
                k = p.keypoints.shape[1]
                sig = np.full(k, 1.0 / k) if sigmas is None else np.asarray(sigmas, np.float64)
                if sig.shape != (k,):
                    raise ConfigError(f"need {k} keypoint sigmas, got {sig.shape[0]}")
                sim = oks(p.keypoints[order], g, sig)
            num_gt[ci] += int((~g_ign).sum())
            if len(order) == 0:
                continue
            m, ig = _match_image(sim, g_ign, thresholds)
            scores.append(p.scores[order])
            matched.append(m)
            ignored.append(ig)
        if num_gt[ci] == 0:
            continue
        if not scores:
            ap[ci] = 0.0
            prec[:, :, ci] = 0.0
            continue
        s = np.concatenate(scores)
        order = np.argsort(-s, kind="mergesort")
        m = np.concatenate(matched, axis=1)[:, order]
        ig = np.concatenate(ignored, axis=1)[:, order]
        tps = np.cumsum(m & ~ig, axis=1, dtype=np.float64)
        fps = np.cumsum(~m & ~ig, axis=1, dtype=np.float64)
        for ti in range(t_n):
            tp, fp = tps[ti], fps[ti]
            rc = tp / num_gt[ci]
            pr = tp / np.maximum(tp + fp, np.spacing(1))
            pr = np.maximum.accumulate(pr[::-1])[::-1]  # precision envelope
            idx = np.searchsorted(rc, _RECALL_POINTS, side="left")
            q = np.zeros(len(_RECALL_POINTS))
            ok = idx < len(pr)
            q[ok] = pr[idx[ok]]
            prec[ti, :, ci] = q
            ap[ci, ti] = q.mean()
    return APResult(ap, thresholds, np.asarray(class_ids, np.int64), num_gt, prec)


def oks_share_above(
    predictions: Sequence[Instances],
    ground_truth: Sequence[Instances],
    s: float = 0.5,
    sigmas: Sequence[float] | None = None,
    class_ids: Sequence[int] | None = None,
) -> float:
    """Seed 001 Eq. 2 as written: the share of predictions whose OKS exceeds ``s``.

    ``AP@s = sum_p delta(OKS_p > s) / sum_p 1``: each prediction's OKS is taken against the
    ground-truth object of its class that it overlaps best in OKS (no one-to-one matching and no
    confidence ranking: the paper defines neither). Ground-truth objects without a visible
    keypoint are skipped, as in :func:`average_precision`. NaN without predictions.

    Args:
        predictions, ground_truth: one :class:`Instances` per image.
        s: the OKS threshold (0.5 in seed 001).
        sigmas: per-keypoint sigma (default ``1 / K``, as :func:`average_precision`).
        class_ids: classes to count (default: every class).
    """
    if len(predictions) != len(ground_truth):
        raise ShapeError(
            f"{len(predictions)} prediction sets for {len(ground_truth)} ground-truth images"
        )
    hits = total = 0
    for pred, gt in zip(predictions, ground_truth, strict=True):
        if pred.keypoints is None:
            raise ShapeError("seed 001 Eq. 2 needs keypoints in the predictions")
        keep = np.ones(len(pred), bool) if class_ids is None else np.isin(pred.classes, class_ids)
        for c in np.unique(pred.classes[keep]):
            p = pred.select(pred.classes == c)
            total += len(p)
            g = gt.select(gt.classes == c)
            if len(g) == 0 or g.keypoints is None:
                continue
            g = g.select(g.keypoint_visible.any(axis=1))
            if len(g) == 0:
                continue
            k = p.keypoints.shape[1]
            sig = np.full(k, 1.0 / k) if sigmas is None else np.asarray(sigmas, np.float64)
            hits += int(np.sum(oks(p.keypoints, g, sig).max(axis=1) > s))
    return hits / total if total else float("nan")
