"""Overlay rendering of a :class:`HarvestResult` on its colour image."""

from __future__ import annotations

import cv2
import numpy as np

from pickpoint.errors import ShapeError
from pickpoint.pipeline.result import HarvestResult

__all__ = ["draw_result", "CLASS_COLOURS", "POINT_COLOUR", "OTHER_POINT_COLOUR", "CLUSTER_COLOURS"]

#: RGB colours: pickable blue, non-pickable aqua (as seed 000 Fig. 7), primary point red.
CLASS_COLOURS = {True: (30, 90, 255), False: (0, 220, 220)}
POINT_COLOUR = (255, 40, 40)
#: The other named points (grasp points, centre, bottom, ...): small yellow discs with their name.
OTHER_POINT_COLOUR = (255, 210, 0)
#: Clusters (seed 003), by ``id`` modulo the palette.
CLUSTER_COLOURS = ((255, 120, 0), (170, 0, 255), (0, 200, 80), (255, 0, 140), (120, 120, 255))


def _text(out: np.ndarray, text: str, org: tuple[int, int], scale: float, colour) -> None:
    cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)


def _px(xy: np.ndarray) -> tuple[int, int]:
    return int(round(float(xy[0]))), int(round(float(xy[1])))


def draw_result(image_rgb: np.ndarray, result: HarvestResult, thickness: int = 2) -> np.ndarray:
    """Draw boxes coloured by class, labels with order and xyz (mm) of the primary point, every
    named point, and cluster membership.

    The primary point is a red cross (as the single picking point always was); the other named
    points are small yellow discs labelled with their name; each cluster links its members' box
    centres to the cluster's centre, labelled ``cluster <id>``. A one-point result without
    clusters is drawn exactly as before named points existed.

    Args:
        image_rgb: (H, W, 3) uint8 RGB colour image of the frame.
        result: the frame's result.
        thickness: line thickness in pixels.

    Returns:
        (H, W, 3) uint8 RGB copy with the overlay.
    """
    img = np.asarray(image_rgb)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ShapeError(f"overlay needs an (H, W, 3) uint8 RGB image, got {img.shape} {img.dtype}")
    out = np.ascontiguousarray(img.copy())
    names = result.class_names()
    scale = max(0.35, min(out.shape[:2]) / 1200)
    primary = result.primary_index
    others = [(k, n) for k, n in enumerate(result.point_names) if k != primary]
    for i in range(len(result)):
        if not np.all(np.isfinite(result.xyxy[i])):  # a loaded result may carry null boxes
            continue
        x0, y0, x1, y1 = (int(round(v)) for v in result.xyxy[i])
        colour = CLASS_COLOURS[bool(result.pickable[i])]
        cv2.rectangle(out, (x0, y0), (x1, y1), colour, thickness)
        label = f"{names[i]} {result.confidence[i]:.2f}"
        if result.order[i] >= 0:
            label = f"#{result.order[i] + 1} " + label
        for k, name in others:
            if np.all(np.isfinite(result.points_xy[i, k])):
                px, py = _px(result.points_xy[i, k])
                cv2.circle(
                    out, (px, py), max(2, thickness + 1), OTHER_POINT_COLOUR, -1, cv2.LINE_AA
                )
                _text(out, name, (px + 5, py - 4), scale * 0.8, OTHER_POINT_COLOUR)
        if np.all(np.isfinite(result.pick_xy[i])):
            px, py = _px(result.pick_xy[i])
            cv2.drawMarker(out, (px, py), POINT_COLOUR, cv2.MARKER_CROSS, 14, thickness)
        lines = [label]
        if np.all(np.isfinite(result.xyz_camera[i])):
            x, y, z = result.xyz_camera[i] * 1000
            lines.append(f"xyz {x:.0f},{y:.0f},{z:.0f} mm")
        for k, text in enumerate(lines):
            org = (x0, max(12, y0 - 6 - int(16 * scale * 2) * (len(lines) - 1 - k)))
            _text(out, text, org, scale, colour)
    for cluster in result.clusters:
        boxes = result.xyxy[cluster["members"]].astype(np.float64)
        boxes = boxes[np.all(np.isfinite(boxes), axis=1)]
        if not len(boxes):
            continue
        colour = CLUSTER_COLOURS[cluster["id"] % len(CLUSTER_COLOURS)]
        centres = (boxes[:, :2] + boxes[:, 2:]) / 2
        hub = _px(centres.mean(axis=0))
        for c in centres:
            cv2.line(out, _px(c), hub, colour, 1, cv2.LINE_AA)
        cv2.circle(out, hub, max(3, thickness + 2), colour, -1, cv2.LINE_AA)
        _text(out, f"cluster {cluster['id']}", (hub[0] + 6, hub[1] + 4), scale, colour)
    return out
