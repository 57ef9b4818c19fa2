"""Picking-point errors over matched prediction / ground-truth pairs.

* RMSE in pixels and R^2 (seed 000 Table 1);
* the Euclidean-error histogram and the share within 40 px (seed 001 Fig. 12, bins of 10 px up
  to 100 px plus one for larger errors);
* PCK at k pixels over the labelled points (the strict measure beside PP-mAP);
* for RGB-D data with ground-truth 3D points, the 3D error in millimetres after
  back-projecting the predicted point with the robust box depth (seed 002 §2.2.4). Keypoints
  are corner-origin (Ultralytics, COCO); intrinsics put pixel centres at integers, so the point
  is shifted by -0.5 px before the depth window and the back-projection, exactly as
  :class:`pickpoint.pipeline.HarvestPerception` does.

Pairs come from :func:`pickpoint.eval.matching.match_instances` (same class, IoU >= 0.5); only
keypoints visible in the ground truth count.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from sklearn.metrics import r2_score

from pickpoint.errors import ShapeError
from pickpoint.eval.instances import Instances
from pickpoint.eval.matching import match_instances
from pickpoint.rgbd.camera import Intrinsics
from pickpoint.rgbd.geometry import back_project, box_depth

__all__ = ["PointErrors", "point_errors", "HIST_EDGES_PX"]

#: Histogram bin edges of seed 001 Fig. 12: 0-10, ..., 90-100 px, then > 100 px.
HIST_EDGES_PX = np.array([0, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100, np.inf])


@dataclass(frozen=True)
class PointErrors:
    """Errors of matched keypoints.

    Attributes:
        pred_xy, gt_xy: (P, 2) matched predicted / ground-truth pixels.
        error_px: (P,) Euclidean pixel error.
        error_mm: (Q,) 3D error in millimetres where ground-truth 3D and depth were available.
        num_gt: visible ground-truth keypoints considered (matched or not).
    """

    pred_xy: np.ndarray
    gt_xy: np.ndarray
    error_px: np.ndarray
    error_mm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    num_gt: int = 0

    @property
    def rmse_px(self) -> float:
        """sqrt(mean(d^2)) over matched points, d the Euclidean pixel error."""
        return float(np.sqrt(np.mean(self.error_px**2))) if self.error_px.size else float("nan")

    @property
    def r2(self) -> float:
        """Coefficient of determination of predicted vs true coordinates, x and y averaged
        (``sklearn.metrics.r2_score``, ``multioutput="uniform_average"``)."""
        if len(self.gt_xy) < 2:
            return float("nan")
        return float(r2_score(self.gt_xy, self.pred_xy, multioutput="uniform_average"))

    def histogram(self) -> tuple[np.ndarray, np.ndarray]:
        """(counts (11,), edges (12,)) of pixel errors on the seed 001 Fig. 12 bins."""
        counts, _ = np.histogram(self.error_px, bins=HIST_EDGES_PX)
        return counts, HIST_EDGES_PX

    def within(self, px: float = 40.0) -> float:
        """Fraction of matched points with error < ``px`` (seed 001: share within 40 px)."""
        return float(np.mean(self.error_px < px)) if self.error_px.size else float("nan")

    def pck(self, px: float) -> float:
        """PCK@px: share of the *labelled* (visible ground-truth) points whose matched
        prediction lies within ``px`` pixels (``error <= px``).

        Unlike :meth:`within`, unmatched ground truth counts as a miss, so a model that detects
        nothing scores 0 - the strict measure beside PP-mAP (docs/decisions.md, "Picking-point
        metrics"). NaN without labelled points.
        """
        if self.num_gt == 0:
            return float("nan")
        return float(np.sum(self.error_px <= px)) / self.num_gt

    @property
    def median_mm(self) -> float:
        return float(np.median(self.error_mm)) if self.error_mm.size else float("nan")


def point_errors(
    predictions: Sequence[Instances],
    ground_truth: Sequence[Instances],
    keypoint: int = 0,
    iou_threshold: float = 0.5,
    depths_mm: Sequence[np.ndarray] | None = None,
    intrinsics: Intrinsics | Sequence[Intrinsics] | None = None,
    depth_percentile: float = 50.0,
    depth_window_px: int = 5,
) -> PointErrors:
    """Errors of keypoint ``keypoint`` over all matched pairs of a dataset.

    Args:
        predictions, ground_truth: one :class:`Instances` per image.
        depths_mm, intrinsics: per-image (H, W) uint16 depth registered to colour and the
            colour intrinsics; with ``ground_truth[i].keypoints_3d`` they give the 3D error.
        depth_percentile, depth_window_px: the robust depth of the predicted point is the
            percentile of valid depths in a (2 w + 1)^2 window around it (seed 002 §2.2.4).
    """
    if len(predictions) != len(ground_truth):
        raise ShapeError(
            f"{len(predictions)} prediction sets for {len(ground_truth)} ground-truth images"
        )
    if depths_mm is not None and len(depths_mm) != len(ground_truth):
        raise ShapeError(f"{len(depths_mm)} depth maps for {len(ground_truth)} images")
    pred_xy, gt_xy, err_mm = [], [], []
    num_gt = 0
    for i, (pred, gt) in enumerate(zip(predictions, ground_truth, strict=True)):
        if len(gt) and gt.keypoints is None:
            raise ShapeError(f"ground truth of image {i} has no keypoints")
        vis = gt.keypoint_visible[:, keypoint] if len(gt) else np.zeros(0, bool)
        num_gt += int(vis.sum())
        m = match_instances(pred, gt, iou_threshold)
        if len(m.pred) == 0:
            continue
        if pred.keypoints is None:
            raise ShapeError(f"predictions of image {i} have no keypoints")
        ok = vis[m.gt]
        p = pred.keypoints[m.pred[ok], keypoint]
        g = gt.keypoints[m.gt[ok], keypoint]
        pred_xy.append(p)
        gt_xy.append(g)
        if depths_mm is not None and gt.keypoints_3d is not None and intrinsics is not None:
            intr = intrinsics if isinstance(intrinsics, Intrinsics) else intrinsics[i]
            w = depth_window_px
            for uv, xyz in zip(p, gt.keypoints_3d[m.gt[ok], keypoint], strict=True):
                u, v = uv - 0.5  # corner-origin -> pixel-centre coordinates, as the pipeline
                z = box_depth(depths_mm[i], [u - w, v - w, u + w + 1, v + w + 1], depth_percentile)
                if np.isfinite(z):
                    est = back_project([[u, v]], [z / 1000.0], intr)[0]
                    err_mm.append(1000.0 * float(np.linalg.norm(est - xyz)))
    if pred_xy:
        pxy, gxy = np.concatenate(pred_xy), np.concatenate(gt_xy)
    else:
        pxy = gxy = np.zeros((0, 2))
    return PointErrors(pxy, gxy, np.linalg.norm(pxy - gxy, axis=1), np.asarray(err_mm), num_gt)
