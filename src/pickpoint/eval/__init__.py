"""The papers' metrics: COCO box / keypoint AP, P/R/F1, picking-point errors, ARI, mIoU, cost.

Seed sections: seed 000 §2.3 (P-/NP-/PP-mAP, RMSE, R^2), seed 001 Eqs. 1-2 and Fig. 12 (OKS,
AP, error histogram, share within 40 px), seed 002 §2.2.6 (mAP, recall, accuracy), seed 003
§3.2-3.3 (ARI, mIoU, fwIoU).
"""

from pickpoint.eval.coco import IOU_THRESHOLDS, APResult, average_precision, box_iou, oks
from pickpoint.eval.efficiency import (
    Complexity,
    Latency,
    complexity,
    measure_latency,
    weight_size_mb,
)
from pickpoint.eval.instances import Instances
from pickpoint.eval.matching import DetectionCounts, Match, detection_counts, match_instances
from pickpoint.eval.points import HIST_EDGES_PX, PointErrors, point_errors
from pickpoint.eval.segmentation import clustering_ari, segmentation_iou

__all__ = [
    "APResult",
    "Complexity",
    "DetectionCounts",
    "HIST_EDGES_PX",
    "IOU_THRESHOLDS",
    "Instances",
    "Latency",
    "Match",
    "PointErrors",
    "average_precision",
    "box_iou",
    "clustering_ari",
    "complexity",
    "detection_counts",
    "match_instances",
    "measure_latency",
    "oks",
    "point_errors",
    "segmentation_iou",
    "weight_size_mb",
]
