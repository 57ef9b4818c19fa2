"""The papers' metrics: COCO box / keypoint AP, P/R/F1, picking-point errors, ARI, mIoU, cost.

Seed sections: seed 000 §2.3 (P-/NP-/PP-mAP, RMSE, R^2), seed 001 Eqs. 1-2 and Fig. 12 (OKS,
mAP-kp, P/R/F1, pedicel error histogram, share within 40 px; :mod:`pickpoint.eval.seed001`),
seed 002 §2.2.6 (mAP, recall, accuracy), seed 003 §3.2-3.3 (ARI, mIoU, fwIoU).
"""

import importlib
from typing import Any

#: Public name -> defining submodule, imported on first access (PEP 562) so that the CLI's
#: ``pickpoint.eval.commands`` registration does not pay for scikit-learn and SciPy.
_LAZY = {
    "PEER_NAMES": "torchvision_peers",
    "YoloDetectionFolder": "torchvision_peers",
    "build_peer": "torchvision_peers",
    "load_peer_weights": "torchvision_peers",
    "peer_complexity": "torchvision_peers",
    "peer_latency_ms": "torchvision_peers",
    "predict_peer": "torchvision_peers",
    "train_peer": "torchvision_peers",
    "FruitScore": "fruit_scoring",
    "score_fruit_results": "fruit_scoring",
    "map_kp": "seed001",
    "picking_point_errors": "seed001",
    "tmppd_metrics": "seed001",
    "detection_metrics": "seed002",
    "nms_experiment": "seed002",
    "IOU_THRESHOLDS": "coco",
    "APResult": "coco",
    "average_precision": "coco",
    "box_iou": "coco",
    "oks": "coco",
    "Complexity": "efficiency",
    "Latency": "efficiency",
    "complexity": "efficiency",
    "measure_latency": "efficiency",
    "weight_size_mb": "efficiency",
    "Instances": "instances",
    "DetectionCounts": "matching",
    "Match": "matching",
    "detection_counts": "matching",
    "match_instances": "matching",
    "HIST_EDGES_PX": "points",
    "PointErrors": "points",
    "point_errors": "points",
    "clustering_ari": "segmentation",
    "segmentation_iou": "segmentation",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f"pickpoint.eval.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'pickpoint.eval' has no attribute {name!r}")


__all__ = [
    "PEER_NAMES",
    "YoloDetectionFolder",
    "build_peer",
    "load_peer_weights",
    "peer_complexity",
    "peer_latency_ms",
    "predict_peer",
    "train_peer",
    "FruitScore",
    "score_fruit_results",
    "map_kp",
    "picking_point_errors",
    "tmppd_metrics",
    "detection_metrics",
    "nms_experiment",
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
