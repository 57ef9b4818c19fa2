"""The contact sheet of ``pickpoint synth --contact-sheet``: a few frames with labels drawn.

:func:`contact_sheet` tiles (labelled colour | depth preview) pairs: :func:`draw_labels` draws a
frame's boxes and picking points, :func:`depth_preview` colour-maps its depth.
:mod:`pickpoint.data.writer` writes the sheet as ``contact_sheet.png`` and re-exports these.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import cv2
import numpy as np

from pickpoint.data.synth import SynthFrame
from pickpoint.errors import ConfigError

__all__ = ["contact_sheet", "depth_preview", "draw_labels"]


def depth_preview(depth_mm: np.ndarray, near_mm: float = 300, far_mm: float = 1000) -> np.ndarray:
    """Colour-mapped depth (RGB uint8) for viewing; black = no reading."""
    d = depth_mm.astype(np.float32)
    code = np.clip((d - near_mm) / (far_mm - near_mm) * 255, 0, 255).astype(np.uint8)
    img = cv2.applyColorMap(255 - code, cv2.COLORMAP_TURBO)[..., ::-1].copy()
    img[(depth_mm == 0) | (d > far_mm * 1.6)] = 0
    return img


def draw_labels(frame: SynthFrame) -> np.ndarray:
    """Colour image with labels: pickable blue, non-pickable aqua (as seed 000 Fig. 7),
    picking points as magenta crosses (hidden ones as small white x), unlabelled visible
    bunches as thin grey boxes."""
    img = frame.color.copy()
    for b in frame.labels.bunches:
        if b.box_xyxy is None or b.visible_px == 0:
            continue
        x0, y0, x1, y1 = (int(round(v)) for v in b.box_xyxy)
        if not b.labelled:
            cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), (150, 150, 150), 1)
            continue
        colour = (30, 90, 255) if b.cls == 0 else (0, 230, 230)
        cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), colour, 2)
        u, v = (int(round(c)) for c in b.pick_uv)
        if b.visibility == 2:
            cv2.drawMarker(img, (u, v), (255, 0, 255), cv2.MARKER_CROSS, 18, 2)
        else:
            cv2.drawMarker(img, (u, v), (255, 255, 255), cv2.MARKER_TILTED_CROSS, 8, 1)
    return img


def contact_sheet(
    frames: Sequence[SynthFrame],
    tile_w: int = 320,
    cols: int = 2,
    draw: Callable[[SynthFrame], np.ndarray] | None = None,
) -> np.ndarray:
    """Grid of (labelled colour | depth) pairs, RGB uint8; ``draw`` draws the labels
    (default :func:`draw_labels`, the bunch task)."""
    draw = draw or draw_labels
    tiles = []
    for f in frames:
        h, w = f.color.shape[:2]
        th = int(round(tile_w * h / w))
        a = cv2.resize(draw(f), (tile_w, th), interpolation=cv2.INTER_AREA)
        b = cv2.resize(depth_preview(f.depth_mm), (tile_w, th), interpolation=cv2.INTER_NEAREST)
        pair = np.concatenate([a, b], axis=1)
        cv2.putText(pair, f.frame_id, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
        tiles.append(pair)
    if not tiles:
        raise ConfigError("contact_sheet: no frames")
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[i : i + cols], axis=1) for i in range(0, len(tiles), cols)]
    return np.concatenate(rows, axis=0)
