"""Raw detection candidates: a detector's boxes *before* non-maximum suppression.

Seed 002 replaces the detector's score (§2.2.5 (3), Classness) and its NMS (§2.2.5 (4),
CWD-NMS), so it needs the candidates that Ultralytics' NMS would have seen. They come from
Ultralytics' own ``predict`` - its letterbox, its channel handling, its box scaling back to the
image - with the IoU threshold at 1.0: torchvision's NMS then suppresses nothing (it removes a
box only when IoU > threshold), so what comes back is exactly the set of confidence-filtered
candidates, best class per box, at most ``max_candidates`` by score (Ultralytics' ``max_det``).
No hook into Ultralytics is needed, and the candidates of one model are the same ones every NMS
variant of :mod:`pickpoint.models.nms` sees (``pickpoint experiment nms``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError, ShapeError

__all__ = ["Candidates", "raw_candidates"]


@dataclass(frozen=True)
class Candidates:
    """The candidates of one image: ``boxes`` (K, 4) float32 xyxy pixels of the image passed in
    (corner origin), ``scores`` (K,) float32 class scores (the anchor-free head has no
    objectness), ``classes`` (K,) int64, sorted by descending score."""

    boxes: np.ndarray
    scores: np.ndarray
    classes: np.ndarray

    def __post_init__(self) -> None:
        k = np.shape(self.scores)[0] if np.ndim(self.scores) == 1 else -1
        if np.shape(self.boxes) != (k, 4) or np.shape(self.classes) != (k,):
            raise ShapeError(
                "Candidates: boxes must be (K, 4), scores (K,) and classes (K,); got "
                f"{np.shape(self.boxes)}, {np.shape(self.scores)}, {np.shape(self.classes)}"
            )

    def __len__(self) -> int:
        return int(self.scores.shape[0])

    @classmethod
    def empty(cls) -> Candidates:
        return cls(np.zeros((0, 4), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64))

    def shifted(self, dx: float, dy: float, scale: float = 1.0) -> Candidates:
        """Boxes mapped ``(x + dx, y + dy) / scale`` - from a patch back to the frame."""
        b = self.boxes.copy()
        b[:, [0, 2]] += dx
        b[:, [1, 3]] += dy
        return Candidates((b / scale).astype(np.float32), self.scores, self.classes)

    @staticmethod
    def concatenate(parts: Sequence[Candidates]) -> Candidates:
        """One candidate set from several (e.g. the patches of a frame), re-sorted by score."""
        if not parts:
            return Candidates.empty()
        boxes = np.concatenate([p.boxes for p in parts])
        scores = np.concatenate([p.scores for p in parts])
        classes = np.concatenate([p.classes for p in parts])
        order = np.argsort(-scores, kind="stable")
        return Candidates(boxes[order], scores[order], classes[order])


def raw_candidates(
    model: Any,
    images: Sequence[np.ndarray],
    imgsz: int | tuple[int, int],
    conf: float = 0.001,
    device: str = "cpu",
    max_candidates: int = 3000,
) -> list[Candidates]:
    """Pre-NMS candidates of an Ultralytics detection model for each image, as one batch.

    Args:
        model: an Ultralytics ``YOLO`` (or :class:`pickpoint.models.PickpointYOLO`) ``detect``
            or ``pose`` model.
        images: (H, W, C) uint8 arrays in the *network* order (what the training dataloader
            reads: :func:`pickpoint.rgbd.encodings` builds them); images of one call are
            letterboxed to the same ``imgsz`` and run as one batch.
        imgsz: network input size (an int, or ``(h, w)`` for non-square inputs).
        conf: candidate score threshold (the evaluation default 0.001 keeps nearly all).
        max_candidates: most candidates kept per image, by score.

    Returns:
        one :class:`Candidates` per image, boxes in that image's pixels.
    """
    if not 0.0 <= conf <= 1.0:
        raise ConfigError(f"raw_candidates: conf must be in [0, 1], got {conf}")
    if max_candidates < 1:
        raise ConfigError(f"raw_candidates: max_candidates must be >= 1, got {max_candidates}")
    images = list(images)
    if not images:
        return []
    for i, im in enumerate(images):
        if not (isinstance(im, np.ndarray) and im.ndim == 3 and im.dtype == np.uint8):
            raise ShapeError(
                f"raw_candidates: images[{i}] must be an (H, W, C) uint8 array, got "
                f"{getattr(im, 'shape', None)} {getattr(im, 'dtype', type(im).__name__)}"
            )
    size = list(imgsz) if isinstance(imgsz, tuple | list) else imgsz
    results = model.predict(
        images if len(images) > 1 else images[0],
        imgsz=size,
        conf=conf,
        iou=1.0,
        max_det=max_candidates,
        device=device,
        verbose=False,
    )
    out = []
    for r in results:
        b = r.boxes
        if b is None or len(b) == 0:
            out.append(Candidates.empty())
            continue
        scores = b.conf.cpu().numpy().astype(np.float32)
        order = np.argsort(-scores, kind="stable")
        out.append(
            Candidates(
                b.xyxy.cpu().numpy().astype(np.float32)[order],
                scores[order],
                b.cls.cpu().numpy().astype(np.int64)[order],
            )
        )
    return out
