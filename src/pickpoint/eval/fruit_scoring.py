"""Scoring single-fruit results (seed 002) against the generator's exact ground truth.

The bars of the seed 002 model (docs/model-card-ctd.md) are stated for what the robot acts on:
*fully exposed ripe fruit within the working distance* (seed 002 §2.4). So, per frame:

* **targets**: labelled ripe fruit (:mod:`pickpoint.data.fruit_task`) that are fully exposed;
* **ignored**: the other labelled ripe fruit (partly hidden) - a detection of one is neither a
  true nor a false positive, as COCO treats its ``iscrowd`` regions;
* a prediction matches a target or an ignored fruit one-to-one by IoU >= 0.5 (Hungarian, as
  :func:`pickpoint.eval.match_instances`); an unmatched prediction is a false positive (a
  background box, an unripe fruit, a duplicate), an unmatched target a false negative.

For matched targets the diameter error (``diameter_m`` attribute against twice the true
radius) and the 3D centre error (``xyz_camera`` of the ``centre`` point against the true
centre) are collected, in millimetres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from pickpoint.errors import ShapeError
from pickpoint.eval.coco import box_iou
from pickpoint.eval.matching import DetectionCounts

__all__ = ["FruitScore", "finite_median", "score_fruit_results"]


@dataclass
class FruitScore:
    """Counts and errors over a set of frames (see the module docstring)."""

    tp: int = 0
    fp: int = 0
    fn: int = 0
    ignored: int = 0
    diameter_err_mm: list[float] = field(default_factory=list)
    centre_err_mm: list[float] = field(default_factory=list)

    @property
    def counts(self) -> DetectionCounts:
        """The TP / FP / FN counts, with precision, recall and accuracy (TP / (TP + FP + FN),
        seed 002 §2.2.6 as read in docs/decisions.md) computed by :class:`DetectionCounts`."""
        return DetectionCounts(self.tp, self.fp, self.fn)

    @property
    def precision(self) -> float:
        return self.counts.precision

    @property
    def recall(self) -> float:
        return self.counts.recall

    @property
    def accuracy(self) -> float:
        return self.counts.accuracy

    def median(self, name: str) -> float:
        return finite_median(getattr(self, name))

    def to_dict(self) -> dict[str, float]:
        return {
            "targets": self.tp + self.fn,
            "tp": self.tp,
            "fp": self.fp,
            "fn": self.fn,
            "ignored_detections": self.ignored,
            "precision": round(self.precision, 4),
            "recall": round(self.recall, 4),
            "accuracy": round(self.accuracy, 4),
            "median_diameter_error_mm": round(self.median("diameter_err_mm"), 3),
            "median_centre_error_mm": round(self.median("centre_err_mm"), 3),
            "p90_diameter_error_mm": _p90(self.diameter_err_mm),
            "p90_centre_error_mm": _p90(self.centre_err_mm),
            "diameters_measured": int(np.isfinite(self.diameter_err_mm).sum()),
        }


def finite_median(values) -> float:
    """Median of the finite values (NaN marks "not measured"); NaN when there are none."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else float("nan")


def _p90(values: list[float]) -> float:
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    return round(float(np.percentile(v, 90)), 3) if v.size else float("nan")


def score_fruit_results(results: Sequence, frames: Sequence, params=None, iou: float = 0.5,
                        score: FruitScore | None = None) -> FruitScore:  # fmt: skip
    """Score :class:`~pickpoint.pipeline.HarvestResult` of the ``ctd`` method against
    :class:`~pickpoint.data.synth.SynthFrame` ground truth (same order); accumulates into
    ``score`` when given. ``params``: the generator's ``SynthParams`` (working distance)."""
    from pickpoint.data.fruit_task import fruit_targets
    from pickpoint.data.synth import SynthParams

    if len(results) != len(frames):
        raise ShapeError(f"{len(results)} results for {len(frames)} ground-truth frames")
    score = score or FruitScore()
    for res, frame in zip(results, frames, strict=True):
        h, w = frame.color.shape[:2]
        p = params or SynthParams(width=w, height=h)
        labelled = [t for t in fruit_targets(frame, p) if t.labelled]
        gt_boxes = np.array([t.fruit.box_xyxy for t in labelled], np.float64).reshape(-1, 4)
        is_target = np.array([t.fully_exposed for t in labelled], bool)
        pred = np.asarray(res.xyxy, np.float64).reshape(-1, 4)
        matched_pred = np.zeros(len(pred), bool)
        matched_gt = np.zeros(len(labelled), bool)
        if len(pred) and len(labelled):
            ious = box_iou(pred, gt_boxes)
            rows, cols = linear_sum_assignment(-ious)
            ok = ious[rows, cols] >= iou
            rows, cols = rows[ok], cols[ok]
            matched_pred[rows] = True
            matched_gt[cols] = True
            k = res.point_names.index(res.primary_point)
            diam = res.attributes.get("diameter_m")
            for i, j in zip(rows, cols, strict=True):
                if not is_target[j]:
                    score.ignored += 1
                    continue
                score.tp += 1
                f = labelled[j].fruit
                d = float(diam[i]) if diam is not None else float("nan")
                score.diameter_err_mm.append(abs(d - 2 * f.radius_m) * 1000.0)
                xyz = np.asarray(res.points_xyz_camera[i, k], np.float64)
                score.centre_err_mm.append(
                    float(np.linalg.norm(xyz - np.asarray(f.center_xyz_m))) * 1000.0
                )
        score.fp += int((~matched_pred).sum())
        score.fn += int((is_target & ~matched_gt).sum())
    return score
