"""The annotation model every converter goes through.

Coordinates are continuous pixels with the origin at the top-left corner of the image (the
convention of Ultralytics, COCO and LabelMe): pixel column ``c`` spans ``[c, c + 1)`` and a point
at pixel centre ``u`` (as returned by :func:`pickpoint.rgbd.project`) has ``x = u + 0.5``.
Keypoint visibility follows COCO / seed 001 §2.2: 0 not labelled (x = y = 0), 1 labelled but
occluded, 2 labelled and visible.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pickpoint.errors import ShapeError


@dataclass
class ObjectAnn:
    """One object: class id, box ``(x0, y0, x1, y1)`` and keypoints ``(K, 3)`` = x, y, v."""

    cls: int
    box: tuple[float, float, float, float]
    keypoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def __post_init__(self) -> None:
        kp = np.asarray(self.keypoints, dtype=np.float64)
        if kp.ndim != 2 or kp.shape[1] != 3:
            raise ShapeError(f"ObjectAnn.keypoints: expected (K, 3) x, y, v, got {kp.shape}")
        self.keypoints = kp
        self.box = tuple(float(v) for v in self.box)
        if len(self.box) != 4:
            raise ShapeError(f"ObjectAnn.box: expected 4 values x0 y0 x1 y1, got {self.box}")


@dataclass
class ImageAnn:
    """All objects of one image."""

    file_name: str
    width: int
    height: int
    objects: list[ObjectAnn] = field(default_factory=list)


def pixel_to_label(u: np.ndarray | float) -> np.ndarray | float:
    """Pixel-centre coordinate (``rgbd.project``) -> corner-origin label coordinate."""
    return np.asarray(u) + 0.5 if isinstance(u, np.ndarray) else float(u) + 0.5


def label_to_pixel(x: np.ndarray | float) -> np.ndarray | float:
    """Corner-origin label coordinate -> pixel-centre coordinate (for ``rgbd.back_project``)."""
    return np.asarray(x) - 0.5 if isinstance(x, np.ndarray) else float(x) - 0.5
