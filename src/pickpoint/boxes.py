"""Box geometry shared by the rooms (NumPy only, so the ONNX per-frame path stays torch-free).

At the package root (DESIGN.md: shared helpers live here) because both ``eval`` (COCO
matching, :mod:`pickpoint.eval.coco`) and ``models`` (the second look's ``merge`` decision,
:mod:`pickpoint.models.second_look`) need it, and ``models`` may not import ``eval``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["box_iou"]


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 4) x (M, 4) xyxy boxes -> (N, M) IoU (COCO convention: no +1 on widths). An
    inverted box (x2 < x1 or y2 < y1) has area 0 and overlaps nothing."""
    a, b = np.asarray(a, np.float64).reshape(-1, 4), np.asarray(b, np.float64).reshape(-1, 4)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), axis=2)
    area_a = np.prod(np.clip(a[:, 2:] - a[:, :2], 0, None), axis=1)
    area_b = np.prod(np.clip(b[:, 2:] - b[:, :2], 0, None), axis=1)
    union = area_a[:, None] + area_b[None, :] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, inter / union, 0.0)
