"""Scoring large-tomato results (seed 001, method ``tmppd``) against the generator's ground truth.

The bars of the shipped seed 001 model (docs/model-card-tmppd.md) are stated per frame of
:mod:`pickpoint.data.tomato_task` scenes:

* **pickable tomatoes**: a result target of class ``tomato`` matches a labelled pickable tomato
  one-to-one by IoU >= 0.5 (Hungarian); unmatched predictions are false positives (background,
  an immature fruit called ripe, a duplicate), unmatched labelled tomatoes false negatives;
* **yield** (seed 001 §3.5): the frame's ``counts["immature"]`` against the number of labelled
  immature tomatoes; the per-frame relative error ``|pred - true| / true`` is averaged over the
  frames that have immature fruit;
* **cut point p1**: for matched tomatoes whose pedicel point is visible in the ground truth
  (v = 2), the 2D error of the ``cut`` point in pixels (scaled to a 640 px wide image, the
  bar's reference) and its 3D error (``points_xyz_camera`` against the true 3D pedicel point),
  in millimetres; a matched tomato without a cut point counts as missed (``cut_found``);
* **grasp points**: the share of ``grasp_1..3`` of matched tomatoes whose pixel shows that
  tomato (its fruit or calyx) in the instance buffer, i.e. lies inside its *visible* mask
  (``grasp_inside_mask``; a point on a leaf in front of the fruit is outside), and the share
  whose viewing ray meets the fruit's sphere, i.e. lies inside its whole silhouette, hidden
  parts included (``grasp_inside_fruit``: the geometry of Fig. 13 without the occluders).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from pickpoint.errors import ShapeError
from pickpoint.eval.coco import box_iou
from pickpoint.eval.fruit_scoring import finite_median
from pickpoint.eval.matching import DetectionCounts

__all__ = ["GRASP_POINTS", "TomatoScore", "score_tomato_results"]

#: The grasp points checked against the fruit mask (seed 001 §3.5: keypoints 4, 7, 8).
GRASP_POINTS = ("grasp_1", "grasp_2", "grasp_3")


@dataclass
class TomatoScore:
    """Counts and errors over a set of frames (see the module docstring)."""

    tp: int = 0
    fp: int = 0
    fn: int = 0
    cut_labelled: int = 0
    cut_found: int = 0
    cut_err_px: list[float] = field(default_factory=list)
    cut_err_mm: list[float] = field(default_factory=list)
    grasp_total: int = 0
    grasp_inside: int = 0
    grasp_on_fruit: int = 0
    immature_rel_err: list[float] = field(default_factory=list)
    immature_true: int = 0
    immature_pred: int = 0

    @property
    def counts(self) -> DetectionCounts:
        return DetectionCounts(self.tp, self.fp, self.fn)

    def median(self, name: str) -> float:
        return finite_median(getattr(self, name))

    def share_within(self, px: float) -> float:
        """Share of labelled visible pedicel points of matched tomatoes found within ``px``
        (640 px reference); a missing cut point counts as outside."""
        v = np.asarray(self.cut_err_px, np.float64)
        return float((v <= px).sum() / self.cut_labelled) if self.cut_labelled else float("nan")

    def to_dict(self) -> dict[str, float]:
        c = self.counts
        rel = np.asarray(self.immature_rel_err, np.float64)
        return {
            "pickable_targets": self.tp + self.fn,
            "tp": self.tp,
            "fp": self.fp,
            "fn": self.fn,
            "precision": round(c.precision, 4),
            "recall": round(c.recall, 4),
            "f1": round(2 * c.precision * c.recall / max(c.precision + c.recall, 1e-12), 4),
            "immature_true": self.immature_true,
            "immature_counted": self.immature_pred,
            "immature_count_error_mean": round(float(rel.mean()), 4) if rel.size else None,
            "cut_labelled": self.cut_labelled,
            "cut_found": self.cut_found,
            "median_cut_error_px_640": round(self.median("cut_err_px"), 2),
            "median_cut_error_mm": round(self.median("cut_err_mm"), 2),
            "pck10_px_640": round(self.share_within(10), 4),
            "within_40px_640": round(self.share_within(40), 4),
            "grasp_points": self.grasp_total,
            "grasp_inside_mask": round(self.grasp_inside / max(self.grasp_total, 1), 4),
            "grasp_inside_fruit": round(self.grasp_on_fruit / max(self.grasp_total, 1), 4),
        }


def _ray_meets_sphere(scene, xy: np.ndarray, record) -> bool:
    """Whether the viewing ray through corner-origin pixel ``xy`` meets the fruit's sphere."""
    d = np.array([(xy[0] - 0.5 - scene.cx) / scene.fx, (xy[1] - 0.5 - scene.cy) / scene.fy, 1.0])
    d /= np.linalg.norm(d)
    c = np.asarray(record.center, np.float64)
    return bool(np.linalg.norm(c - (c @ d) * d) <= record.radius)


def score_tomato_results(results: Sequence, frames: Sequence, params=None, iou: float = 0.5,
                         score: TomatoScore | None = None) -> TomatoScore:  # fmt: skip
    """Score :class:`~pickpoint.pipeline.HarvestResult` of the ``tmppd`` method against
    :class:`~pickpoint.data.synth.SynthFrame` ground truth of the tomato task (same order);
    accumulates into ``score`` when given. ``params``: the generator's ``SynthParams``."""
    from pickpoint.data.synth import SynthParams
    from pickpoint.data.synth.tomato_scene import TOMATO_PARAMS
    from pickpoint.data.tomato_task import tomato_targets

    if len(results) != len(frames):
        raise ShapeError(f"{len(results)} results for {len(frames)} ground-truth frames")
    score = score or TomatoScore()
    for res, frame in zip(results, frames, strict=True):
        h, w = frame.color.shape[:2]
        p = params or SynthParams(width=w, height=h).replace(**TOMATO_PARAMS)
        targets = [t for t in tomato_targets(frame, p) if t.labelled]
        pick = [t for t in targets if t.pickable]
        n_imm = len(targets) - len(pick)
        pred_imm = int(res.counts.get("immature", 0))
        score.immature_true += n_imm
        score.immature_pred += pred_imm
        if n_imm:
            score.immature_rel_err.append(abs(pred_imm - n_imm) / n_imm)
        tomato_ids = [k for k, v in res.names.items() if v == "tomato"]
        sel = np.flatnonzero(np.isin(np.asarray(res.class_id), tomato_ids))
        pred = np.asarray(res.xyxy, np.float64).reshape(-1, 4)[sel]
        gt = np.array([t.tomato_box for t in pick], np.float64).reshape(-1, 4)
        rows = cols = np.zeros(0, np.int64)
        if len(pred) and len(gt):
            ious = box_iou(pred, gt)
            rows, cols = linear_sum_assignment(-ious)
            ok = ious[rows, cols] >= iou
            rows, cols = rows[ok], cols[ok]
        score.tp += len(rows)
        score.fp += len(pred) - len(rows)
        score.fn += len(gt) - len(cols)
        names = list(res.point_names)
        scale = 640.0 / w
        for i, j in zip(sel[rows], cols, strict=True):
            t = pick[j]
            if t.visibility[0] == 2:
                score.cut_labelled += 1
                if "cut" in names:
                    k = names.index("cut")
                    xy = np.asarray(res.points_xy[i, k], np.float64)
                    if np.isfinite(xy).all():
                        score.cut_found += 1
                        score.cut_err_px.append(float(np.linalg.norm(xy - (t.uv[0] + 0.5))) * scale)
                        xyz = np.asarray(res.points_xyz_camera[i, k], np.float64)
                        score.cut_err_mm.append(
                            float(np.linalg.norm(xyz - t.record.keypoints_xyz[0])) * 1e3
                        )
            own = (t.record.fruit_inst, t.record.calyx_inst)
            for g in GRASP_POINTS:
                if g not in names:
                    continue
                xy = np.asarray(res.points_xy[i, names.index(g)], np.float64)
                if not np.isfinite(xy).all():
                    continue
                score.grasp_total += 1
                u, v = int(np.floor(xy[0])), int(np.floor(xy[1]))
                if 0 <= u < w and 0 <= v < h and int(frame.instances[v, u]) in own:
                    score.grasp_inside += 1
                score.grasp_on_fruit += _ray_meets_sphere(frame.scene, xy, t.record)
    return score
