"""Overlay rendering of a :class:`HarvestResult` on its colour image."""

from __future__ import annotations

import cv2
import numpy as np

from pickpoint.errors import ShapeError
from pickpoint.pipeline.result import HarvestResult

__all__ = ["draw_result", "CLASS_COLOURS"]

#: RGB colours: pickable blue, non-pickable aqua (as seed 000 Fig. 7), picking point red.
CLASS_COLOURS = {True: (30, 90, 255), False: (0, 220, 220)}
POINT_COLOUR = (255, 40, 40)


def draw_result(image_rgb: np.ndarray, result: HarvestResult, thickness: int = 2) -> np.ndarray:
    """Draw boxes coloured by class, picking-point crosses and labels with xyz (mm) and order.

    Args:
        image_rgb: (H, W, 3) uint8 RGB colour image of the frame.

    Returns:
        (H, W, 3) uint8 RGB copy with the overlay.
    """
    img = np.asarray(image_rgb)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ShapeError(f"overlay needs an (H, W, 3) uint8 RGB image, got {img.shape} {img.dtype}")
    out = np.ascontiguousarray(img.copy())
    names = result.class_names()
    scale = max(0.35, min(out.shape[:2]) / 1200)
    for i in range(len(result)):
        if not np.all(np.isfinite(result.xyxy[i])):  # a loaded result may carry null boxes
            continue
        x0, y0, x1, y1 = (int(round(v)) for v in result.xyxy[i])
        colour = CLASS_COLOURS[bool(result.pickable[i])]
        cv2.rectangle(out, (x0, y0), (x1, y1), colour, thickness)
        label = f"{names[i]} {result.confidence[i]:.2f}"
        if result.order[i] >= 0:
            label = f"#{result.order[i] + 1} " + label
        if np.all(np.isfinite(result.pick_xy[i])):
            px, py = (int(round(v)) for v in result.pick_xy[i])
            cv2.drawMarker(out, (px, py), POINT_COLOUR, cv2.MARKER_CROSS, 14, thickness)
        lines = [label]
        if np.all(np.isfinite(result.xyz_camera[i])):
            x, y, z = result.xyz_camera[i] * 1000
            lines.append(f"xyz {x:.0f},{y:.0f},{z:.0f} mm")
        for k, text in enumerate(lines):
            org = (x0, max(12, y0 - 6 - int(16 * scale * 2) * (len(lines) - 1 - k)))
            cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)
    return out
