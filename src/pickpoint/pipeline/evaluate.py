"""Scoring harvest results against the synthetic generator's exact ground truth.

Used by ``pickpoint demo``, the model card and the end-to-end tests: detection precision /
recall of pickable bunches (class and IoU >= 0.5), picking-point error in pixels and the 3D
error in millimetres of the pipeline's own ``xyz_camera`` against the generator's 3D point.
Results are scored on their *primary* point (``HarvestResult.primary_point``, ``cut`` for
StarBL-YOLO): the synthetic ground truth labels one picking point per bunch; other named points
do not change the numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pickpoint.errors import ShapeError
from pickpoint.eval.instances import Instances
from pickpoint.eval.matching import detection_counts, match_instances
from pickpoint.pipeline.result import HarvestResult

__all__ = [
    "synth_ground_truth", "result_instances", "HarvestScore", "score_results",
    "pickable_intervals", "rate_intervals",
]  # fmt: skip


def synth_ground_truth(frame) -> Instances:
    """Labelled bunches of a :class:`pickpoint.data.synth.SynthFrame` as :class:`Instances`.

    Keypoints are converted to the corner-origin pixel convention of the results (+0.5 px);
    only pickable bunches with a visible point (visibility 2) count as visible.
    """
    bunches = [b for b in frame.labels.bunches if b.labelled and b.box_xyxy is not None]
    if not bunches:
        return Instances(np.zeros((0, 4)), np.zeros(0), None, np.zeros((0, 1, 2)),
                         np.zeros((0, 1), bool), np.zeros((0, 1, 3)))  # fmt: skip
    boxes = np.array([b.box_xyxy for b in bunches], np.float64)
    cls = np.array([b.cls for b in bunches], np.int64)
    uv = np.array([b.pick_uv for b in bunches], np.float64) + 0.5
    vis = np.array([(b.cls == 0) and b.visibility == 2 for b in bunches])
    xyz = np.array([b.pick_xyz_m for b in bunches], np.float64)
    return Instances(boxes, cls, None, uv[:, None], vis[:, None], xyz[:, None])


def result_instances(result: HarvestResult) -> Instances:
    """A :class:`HarvestResult` as scored :class:`Instances`: the primary point (``pick_xy``,
    ``xyz_camera``) as keypoint 0; a missing point (NaN) is not visible."""
    pick_xy = np.array(result.pick_xy)  # copies: the result's views are read-only
    return Instances(
        result.xyxy, result.class_id, result.confidence, pick_xy[:, None],
        np.isfinite(pick_xy[:, :1]), np.array(result.xyz_camera)[:, None],
    )  # fmt: skip


@dataclass(frozen=True)
class HarvestScore:
    """Per-set scores: pickable P / R, all-class P / R, point errors (px, mm)."""

    pickable_precision: float
    pickable_recall: float
    precision: float
    recall: float
    error_px: np.ndarray
    error_mm: np.ndarray

    @property
    def median_px(self) -> float:
        return float(np.median(self.error_px)) if self.error_px.size else float("nan")

    @property
    def median_mm(self) -> float:
        return float(np.median(self.error_mm)) if self.error_mm.size else float("nan")


def score_results(
    results: Sequence[HarvestResult], ground_truth: Sequence[Instances], pickable_id: int = 0
) -> HarvestScore:
    """Score results against ground truth (same order); conf threshold is the pipeline's."""
    preds = [result_instances(r) for r in results]
    pick = detection_counts(preds, ground_truth, conf=0.0, class_ids=[pickable_id])
    allc = detection_counts(preds, ground_truth, conf=0.0)
    px, mm = [], []
    for p, g in zip(preds, ground_truth, strict=True):
        m = match_instances(p, g)
        for i, j in zip(m.pred, m.gt, strict=True):
            if not g.keypoint_visible[j, 0] or not np.isfinite(p.keypoints[i, 0, 0]):
                continue
            px.append(float(np.linalg.norm(p.keypoints[i, 0] - g.keypoints[j, 0])))
            if np.isfinite(p.keypoints_3d[i, 0, 0]):
                mm.append(
                    1000.0 * float(np.linalg.norm(p.keypoints_3d[i, 0] - g.keypoints_3d[j, 0]))
                )
    return HarvestScore(pick.precision, pick.recall, allc.precision, allc.recall,
                        np.asarray(px), np.asarray(mm))  # fmt: skip


def pickable_intervals(
    results: Sequence[HarvestResult],
    ground_truth: Sequence[Instances],
    pickable_id: int = 0,
    confidence: float = 0.95,
    n_resamples: int = 2000,
    seed: int = 0,
) -> dict[str, tuple[float, float]]:
    """Bootstrap intervals of pickable precision and recall over frames: ``{"precision":
    (low, high), "recall": (low, high)}`` at ``confidence``; the frames' pickable counts
    (matched as in :func:`score_results`) through :func:`rate_intervals`."""
    if len(results) != len(ground_truth):
        raise ShapeError(f"{len(results)} results for {len(ground_truth)} ground-truth frames")
    counts = []
    for r, g in zip(results, ground_truth, strict=True):
        c = detection_counts([result_instances(r)], [g], conf=0.0, class_ids=[pickable_id])
        counts.append((c.tp, c.fp, c.fn))
    return rate_intervals(np.asarray(counts, np.float64).reshape(-1, 3), confidence,
                          n_resamples, seed)  # fmt: skip


def rate_intervals(
    counts: np.ndarray, confidence: float = 0.95, n_resamples: int = 2000, seed: int = 0
) -> dict[str, tuple[float, float]]:
    """Percentile-bootstrap intervals (``scipy.stats.bootstrap``) of precision and recall from
    (F, 3) per-frame TP, FP, FN counts, the frames resampled as units (the bunches of one frame
    stay together). Each resample's rate is its summed TP over summed TP + FP (precision) or
    TP + FN (recall), as the point estimate is computed; a resample without a denominator
    counts 0. One frame: the point estimate twice. Deterministic for a given ``seed``."""
    from scipy.stats import bootstrap

    counts = np.asarray(counts, np.float64).reshape(-1, 3)

    def rate(tp: np.ndarray, other: np.ndarray, axis: int = -1) -> np.ndarray:
        t, o = np.sum(tp, axis=axis), np.sum(other, axis=axis)
        return np.divide(t, t + o, out=np.zeros_like(t, dtype=np.float64), where=t + o > 0)

    out = {}
    for name, col in (("precision", 1), ("recall", 2)):
        if len(counts) < 2:
            v = float(rate(counts[:, 0], counts[:, col]))
            out[name] = (v, v)
            continue
        res = bootstrap((counts[:, 0], counts[:, col]), rate, paired=True, vectorized=True,
                        confidence_level=confidence, n_resamples=n_resamples,
                        method="percentile", rng=np.random.default_rng(seed))  # fmt: skip
        out[name] = (float(res.confidence_interval.low), float(res.confidence_interval.high))
    return out
