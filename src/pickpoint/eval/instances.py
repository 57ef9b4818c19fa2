"""``Instances``: the boxes, classes, scores and keypoints of one image, for evaluation.

One type for predictions and ground truth (in the style of ``supervision.Detections``): ground
truth has no ``scores``; predictions do. Shapes are checked on construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pickpoint.errors import ShapeError

__all__ = ["Instances"]


def _opt(arr, shape_tail: tuple[int, ...], n: int, name: str, dtype) -> np.ndarray | None:
    if arr is None:
        return None
    a = np.asarray(arr, dtype=dtype)
    if a.size == 0 and n == 0 and a.ndim != 1 + len(shape_tail):
        a = a.reshape((0, *(max(t, 0) for t in shape_tail)))
    if (
        a.ndim != 1 + len(shape_tail)
        or a.shape[0] != n
        or any(t != -1 and s != t for s, t in zip(a.shape[1:], shape_tail, strict=True))
    ):
        raise ShapeError(f"Instances.{name} must have shape ({n}, {shape_tail}), got {a.shape}")
    return a


@dataclass
class Instances:
    """Instances in one image.

    Attributes:
        boxes: (N, 4) float64 ``x0, y0, x1, y1`` in pixels.
        classes: (N,) int64 class ids.
        scores: (N,) float64 confidences for predictions; ``None`` for ground truth.
        keypoints: (N, K, 2) float64 pixel coordinates, or ``None``.
        visible: (N, K) bool keypoint visibility (ground truth: v > 0; predictions: True or
            keypoint confidence above a threshold), or ``None`` (all visible).
        keypoints_3d: (N, K, 3) float64 camera-frame metres (ground truth only), or ``None``.

    Example:
        >>> gt = Instances(np.array([[0, 0, 10, 10]]), np.array([0]))
        >>> len(gt)
        1
    """

    boxes: np.ndarray
    classes: np.ndarray
    scores: np.ndarray | None = None
    keypoints: np.ndarray | None = None
    visible: np.ndarray | None = None
    keypoints_3d: np.ndarray | None = None

    def __post_init__(self) -> None:
        b = np.asarray(self.boxes, dtype=np.float64)
        if b.size == 0:
            b = b.reshape(0, 4)
        if b.ndim != 2 or b.shape[1] != 4:
            raise ShapeError(f"Instances.boxes must have shape (N, 4), got {b.shape}")
        if not np.all(np.isfinite(b)):
            raise ShapeError("Instances.boxes contain NaN or inf")
        if np.any(b[:, 2] < b[:, 0]) or np.any(b[:, 3] < b[:, 1]):
            raise ShapeError("Instances.boxes must be x0, y0, x1, y1 with x1 >= x0 and y1 >= y0")
        n = b.shape[0]
        self.boxes = b
        self.classes = _opt(self.classes, (), n, "classes", np.int64)
        self.scores = _opt(self.scores, (), n, "scores", np.float64)
        self.keypoints = _opt(self.keypoints, (-1, 2), n, "keypoints", np.float64)
        k = None if self.keypoints is None else self.keypoints.shape[1]
        if self.visible is not None:
            if k is None:
                raise ShapeError("Instances.visible given without keypoints")
            self.visible = _opt(self.visible, (k,), n, "visible", bool)
        if self.keypoints_3d is not None:
            if k is None:
                raise ShapeError("Instances.keypoints_3d given without keypoints")
            self.keypoints_3d = _opt(self.keypoints_3d, (k, 3), n, "keypoints_3d", np.float64)

    def __len__(self) -> int:
        return int(self.boxes.shape[0])

    @property
    def num_keypoints(self) -> int:
        return 0 if self.keypoints is None else int(self.keypoints.shape[1])

    @property
    def keypoint_visible(self) -> np.ndarray:
        """(N, K) bool; all True when ``visible`` is None."""
        if self.keypoints is None:
            return np.zeros((len(self), 0), dtype=bool)
        if self.visible is None:
            return np.ones(self.keypoints.shape[:2], dtype=bool)
        return self.visible

    def select(self, mask: np.ndarray) -> Instances:
        """The instances where ``mask`` (N,) bool is True."""
        mask = np.asarray(mask, dtype=bool)

        def pick(a):
            return None if a is None else a[mask]

        return Instances(
            self.boxes[mask],
            self.classes[mask],
            pick(self.scores),
            pick(self.keypoints),
            pick(self.visible),
            pick(self.keypoints_3d),
        )

    @classmethod
    def empty(cls, num_keypoints: int = 0, scored: bool = False) -> Instances:
        kp = np.zeros((0, num_keypoints, 2)) if num_keypoints else None
        return cls(np.zeros((0, 4)), np.zeros(0), np.zeros(0) if scored else None, kp)

    @classmethod
    def from_ultralytics(cls, result, keypoint_conf: float = 0.5) -> Instances:
        """Predictions from one ``ultralytics.engine.results.Results`` (detect or pose).

        A keypoint counts as visible when its confidence is at least ``keypoint_conf``.
        """
        boxes = result.boxes
        xyxy = boxes.xyxy.cpu().numpy() if boxes is not None else np.zeros((0, 4))
        cls_ = boxes.cls.cpu().numpy() if boxes is not None else np.zeros(0)
        conf = boxes.conf.cpu().numpy() if boxes is not None else np.zeros(0)
        kp = vis = None
        if getattr(result, "keypoints", None) is not None and len(xyxy):
            kp = result.keypoints.xy.cpu().numpy()
            kconf = result.keypoints.conf
            vis = (
                np.ones(kp.shape[:2], bool)
                if kconf is None
                else kconf.cpu().numpy() >= keypoint_conf
            )
        return cls(xyxy, cls_, conf, kp, vis)
