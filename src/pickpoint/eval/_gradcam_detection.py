"""Detections for :mod:`pickpoint.eval.gradcam`: the :class:`Detection` and its
:class:`Explanation` (the map and what ``pickpoint explain`` writes about it), the anchor that
produced a box (:func:`match_anchor`) and which detections of a frame to explain
(:func:`select`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pickpoint.boxes import box_iou
from pickpoint.errors import ConfigError, PickpointError, ShapeError

__all__ = ["Detection", "Explanation", "NoDetectionsError", "match_anchor", "select"]


class NoDetectionsError(PickpointError, ValueError):
    """Nothing to explain: no detection above the threshold, none of the class asked for, or a
    detection index past the end of the list."""


def match_anchor(
    box: np.ndarray, anchor_boxes: np.ndarray, class_scores: np.ndarray, class_id: int | None = None
) -> int:
    """The anchor that produced ``box``: highest IoU with it among anchors whose best class is
    ``class_id`` (all anchors when none is, or when ``class_id`` is None); ties go to the higher
    score of that class.

    Args:
        box: (4,) x0, y0, x1, y1 (any pixel frame, the same as ``anchor_boxes``).
        anchor_boxes: (A, 4) decoded anchor boxes, xyxy.
        class_scores: (nc, A) class scores (logits or probabilities).
        class_id: the detection's class.
    """
    boxes = np.asarray(anchor_boxes, np.float64).reshape(-1, 4)
    scores = np.asarray(class_scores, np.float64)
    iou = box_iou(np.asarray(box, np.float64).reshape(1, 4), boxes)[0]
    best = scores.argmax(0)
    pick = best == class_id if class_id is not None else np.ones(len(boxes), bool)
    if not pick.any():
        pick[:] = True
    own = scores[class_id] if class_id is not None else scores.max(0)
    order = np.lexsort((np.where(pick, own, -np.inf), np.where(pick, iou, -1.0)))
    return int(order[-1])


@dataclass(frozen=True)
class Detection:
    """One detection, in image pixels.

    Attributes:
        xyxy: (4,) float32 box x0, y0, x1, y1.
        class_id: class index (None: the matched anchor's best class).
        conf: score in [0, 1] (NaN for a box given by hand).
        anchor: index into the head's A anchors (None: matched by IoU, :func:`match_anchor`).
        index: position in the frame's detection list (what ``--index`` and file names use).
        keypoints: (K, 2|3) float32 x, y[, visibility] of pose models, else None.
    """

    xyxy: np.ndarray
    class_id: int | None = None
    conf: float = float("nan")
    anchor: int | None = None
    index: int | None = None
    keypoints: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        b = np.asarray(self.xyxy, np.float32).reshape(-1)
        if b.shape != (4,) or not np.isfinite(b).all() or (b[2:] < b[:2]).any():
            raise ShapeError(
                f"a detection box must be finite x0, y0, x1, y1 with x0 <= x1 and "
                f"y0 <= y1, got {self.xyxy!r}"
            )
        object.__setattr__(self, "xyxy", b)


@dataclass
class Explanation:
    """A detection and its Grad-CAM map; unpacks as ``(detection, cam)``.

    Attributes:
        detection: the detection (``class_id`` and ``anchor`` filled in).
        cam: (H, W) float32 in [0, 1] over the image (:func:`combine_maps` of ``layer_cams``).
        layers: the hooked layer indices.
        layer_cams: one (H, W) map per layer, each in [0, 1] (all zero: no gradient there).
        target: ``"class"`` or ``"keypoint:<k>"``.
        score: the target's value (a logit).
        stride: input pixels per cell of the anchor's scale (8 = P3, 16 = P4, 32 = P5).
        name: the class name.
    """

    detection: Detection
    cam: np.ndarray
    layers: tuple[int, ...]
    layer_cams: tuple[np.ndarray, ...]
    target: str
    score: float
    stride: int
    name: str

    def __iter__(self):
        return iter((self.detection, self.cam))

    @property
    def peak_xy(self) -> tuple[int, int] | None:
        """(x, y) pixel of the map's maximum, None for an all-zero map."""
        if not self.cam.any():
            return None
        y, x = np.unravel_index(int(np.argmax(self.cam)), self.cam.shape)
        return int(x), int(y)

    @property
    def box_share(self) -> float | None:
        """Share of the map's mass on pixels whose centres lie inside the box (None: no mass)."""
        total = float(self.cam.sum(dtype=np.float64))
        if total <= 0:
            return None
        h, w = self.cam.shape
        x0, y0, x1, y1 = self.detection.xyxy
        c0, c1 = (int(np.clip(np.ceil(v - 0.5), 0, w)) for v in (x0, x1))
        r0, r1 = (int(np.clip(np.ceil(v - 0.5), 0, h)) for v in (y0, y1))
        return float(self.cam[r0:r1, c0:c1].sum(dtype=np.float64)) / total

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: class, conf, box, anchor, layers, target, peak, box share."""
        d = self.detection
        peak = self.peak_xy
        conf = float(d.conf)
        return {
            "index": d.index,
            "class_id": d.class_id,
            "class": self.name,
            "conf": conf if np.isfinite(conf) else None,
            "box": [round(float(v), 2) for v in d.xyxy],
            "anchor": d.anchor,
            "stride": self.stride,
            "layers": list(self.layers),
            "target": self.target,
            "target_score": float(self.score),
            "peak": None if peak is None else {"x": peak[0], "y": peak[1]},
            "peak_in_box": None if peak is None else _inside(peak, d.xyxy),
            "box_share": self.box_share,
        }


def _inside(xy: tuple[int, int], box: np.ndarray) -> bool:
    """Whether the centre of pixel ``xy`` lies in ``box``."""
    x, y = xy[0] + 0.5, xy[1] + 0.5
    return bool(box[0] <= x <= box[2] and box[1] <= y <= box[3])


def select(cam: Any, detections: Any, conf: float, iou: float) -> list[Detection]:
    """The detections of ``cam`` (a :class:`~pickpoint.eval.gradcam.GradCAM`) that
    :func:`~pickpoint.eval.gradcam.explain` was asked for; see its ``detections``."""
    if isinstance(detections, np.ndarray) and detections.dtype.kind == "f":
        return [Detection(b) for b in detections.reshape(-1, 4)]
    if isinstance(detections, Sequence) and not isinstance(detections, str):
        if not len(detections):
            raise ConfigError("detections is an empty list: give indices, boxes or None (all)")
        if all(isinstance(d, Detection) for d in detections):
            return list(detections)
    wanted = cam.class_id(detections) if isinstance(detections, str) else None
    found = cam.detections(conf, iou)
    chosen = [d for d in found if wanted is None or d.class_id == wanted]
    if not chosen:
        what = "" if wanted is None else f" of class {detections!r}"
        others = f" ({len(found)} of other classes)" if found else ""
        raise NoDetectionsError(
            f"no detection{what} above conf {conf}{others}; lower conf (an untrained model "
            "scores below 0.01)"
        )
    if detections is None or isinstance(detections, str):
        return chosen
    picks = [detections] if isinstance(detections, int | np.integer) else list(detections)
    for i in picks:
        if isinstance(i, bool) or not isinstance(i, int | np.integer):
            raise ConfigError(f"a detection index must be an integer, got {i!r}")
        if not 0 <= i < len(found):
            raise NoDetectionsError(
                f"detection index {i} is out of range: {len(found)} detection(s) above conf "
                f"{conf} (indices 0..{len(found) - 1})"
            )
    return [found[int(i)] for i in picks]
