"""NumPy/OpenCV replicas of Ultralytics' pre- and post-processing, for the ONNX backend.

Each function names the Ultralytics 8.4 code it replicates; ``tests/pipeline/test_backends.py``
checks them against it (the tensor exactly, NMS against ``torchvision.ops.nms``), so a release
that changes the originals fails there loudly.

- :func:`letterbox`: ``ultralytics.data.augment.LetterBox`` (centre, pad 114, ``INTER_LINEAR``;
  ``auto`` rect padding to the stride when all images of a call share one shape, as
  ``BasePredictor.pre_transform`` does for a PyTorch model).
- :func:`preprocess`: ``BasePredictor.preprocess`` (BHWC -> BCHW, channel reversal for
  3-channel images only, ``float32 / 255``). 4-channel input stays in the order given, which is
  the training dataloader's (docs/decisions.md; DESIGN "Conventions").
- :func:`nms`: ``torchvision.ops.nms`` as a vectorised NumPy greedy loop, float32 like the
  original: boxes sorted by descending score, each kept box removes the later ones with
  IoU > ``iou`` (strictly), so ``iou >= 1`` removes none. NumPy rather than
  ``cv2.dnn.NMSBoxesBatched``: OpenCV's NMS takes ``(x, y, w, h)`` boxes, applies its own score
  threshold and ``eta`` and documents no tie or ``>``/``>=`` rule, while this loop has exactly
  torchvision's rule, is tested equal to it on random boxes, and costs well under a
  millisecond for the tens of boxes a frame leaves after the confidence filter.
- :func:`non_max_suppression`: ``ultralytics.utils.nms.non_max_suppression`` for the calls the
  pipeline makes (``multi_label=False``, class-aware offset ``max_wh=7680``, ``max_nms`` 30000,
  ``max_det``).
- :func:`scale_boxes`, :func:`scale_coords`: ``ultralytics.utils.ops`` of the same names (back
  to the original image, clipped).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

__all__ = [
    "check_imgsz",
    "letterbox",
    "nms",
    "non_max_suppression",
    "preprocess",
    "scale_boxes",
    "scale_coords",
]

PAD_VALUE = 114
MAX_WH = 7680  # ultralytics.utils.nms: per-class box offset of class-aware NMS
MAX_NMS = 30000  # ultralytics.utils.nms: most boxes into NMS, by score


def check_imgsz(imgsz: int | Sequence[int], stride: int) -> tuple[int, int]:
    """``ultralytics.utils.checks.check_imgsz(min_dim=2)``: (h, w), each rounded up to a
    multiple of ``stride`` (at least one stride)."""
    sizes = [int(imgsz)] if isinstance(imgsz, int | np.integer) else [int(s) for s in imgsz]
    sz = [max(math.ceil(s / stride) * stride, stride) for s in sizes]
    return (sz[0], sz[0]) if len(sz) == 1 else (sz[0], sz[1])


def letterbox(
    im: np.ndarray, new_shape: tuple[int, int], auto: bool, stride: int = 32
) -> np.ndarray:
    """``LetterBox(new_shape, auto=auto, stride=stride)(image=im)``: (H, W, C) uint8 ->
    (h', w', C) uint8, aspect kept, centred, padded with 114."""
    shape = im.shape[:2]
    r = min(new_shape[0] / shape[0], new_shape[1] / shape[1])
    new_unpad = max(round(shape[1] * r), 1), max(round(shape[0] * r), 1)
    dw, dh = new_shape[1] - new_unpad[0], new_shape[0] - new_unpad[1]
    if auto:
        dw, dh = np.mod(dw, stride), np.mod(dh, stride)
    dw /= 2
    dh /= 2
    top, bottom = round(dh - 0.1), round(dh + 0.1)
    left, right = round(dw - 0.1), round(dw + 0.1)
    if shape[::-1] != new_unpad:
        im = cv2.resize(im, new_unpad, interpolation=cv2.INTER_LINEAR)
    if im.ndim == 2:
        im = im[..., None]
    h, w, c = im.shape
    if c == 3:
        return cv2.copyMakeBorder(
            im, top, bottom, left, right, cv2.BORDER_CONSTANT, value=(PAD_VALUE,) * 3
        )
    out = np.full((h + top + bottom, w + left + right, c), PAD_VALUE, dtype=im.dtype)
    out[top : top + h, left : left + w] = im
    return out


def preprocess(
    images: Sequence[np.ndarray], imgsz: tuple[int, int], stride: int = 32
) -> np.ndarray:
    """``BasePredictor.preprocess`` of a list of (H, W, C) uint8 images -> (B, C, h, w) float32
    in [0, 1]: letterbox (rect ``auto`` when all shapes agree), stack, channel reversal for
    C == 3 (BGR -> RGB), ``/ 255``."""
    same = len({im.shape for im in images}) == 1
    boxed = [letterbox(im, imgsz, auto=same, stride=stride) for im in images]
    x = boxed[0][None] if len(boxed) == 1 else np.stack(boxed)
    x = x.transpose(0, 3, 1, 2)
    if x.shape[1] == 3:
        x = x[:, ::-1]
    return np.ascontiguousarray(x, dtype=np.float32) / np.float32(255.0)


def nms(boxes: np.ndarray, scores: np.ndarray, iou: float) -> np.ndarray:
    """``torchvision.ops.nms``: indices of the kept (N, 4) xyxy ``boxes``, by descending score.

    A box is removed when its IoU with a kept higher-scoring box is strictly greater than
    ``iou``; float32 arithmetic in torchvision's order (``inter / (area_i + area_j - inter)``).
    """
    boxes = np.asarray(boxes, np.float32)
    scores = np.asarray(scores, np.float32)
    order = np.argsort(-scores, kind="stable")
    if iou >= 1.0 or len(order) <= 1:  # IoU never exceeds 1: nothing is suppressed
        return order
    x1, y1, x2, y2 = boxes.T
    areas = (x2 - x1) * (y2 - y1)
    thr = np.float32(iou)
    keep = []
    while order.size:
        i, rest = order[0], order[1:]
        keep.append(i)
        w = np.maximum(np.float32(0), np.minimum(x2[i], x2[rest]) - np.maximum(x1[i], x1[rest]))
        h = np.maximum(np.float32(0), np.minimum(y2[i], y2[rest]) - np.maximum(y1[i], y1[rest]))
        inter = w * h
        ovr = inter / (areas[i] + areas[rest] - inter)
        order = rest[~(ovr > thr)]
    return np.asarray(keep, np.int64)


def non_max_suppression(
    prediction: np.ndarray,
    conf_thres: float,
    iou_thres: float,
    max_det: int = 300,
    nc: int = 0,
    classes: Sequence[int] | None = None,
    agnostic: bool = False,
) -> list[np.ndarray]:
    """``ultralytics.utils.nms.non_max_suppression`` (``multi_label=False``) of the raw
    (B, 4 + nc + extra, A) network output -> per image (n, 6 + extra) float32 rows
    ``x0 y0 x1 y1 conf cls extra...`` in network-input pixels, at most ``max_det``."""
    bs = prediction.shape[0]
    nc = nc or (prediction.shape[1] - 4)
    mi = 4 + nc
    xc = prediction[:, 4:mi].max(1) > conf_thres  # (B, A)
    out = []
    for xi in range(bs):
        x = prediction[xi][:, xc[xi]].T  # (n, 4 + nc + extra)
        if not x.shape[0]:
            out.append(np.zeros((0, prediction.shape[1] + 2 - nc), np.float32))
            continue
        xy, wh = x[:, :2], x[:, 2:4] / 2
        box = np.concatenate([xy - wh, xy + wh], 1)
        cls, extra = x[:, 4:mi], x[:, mi:]
        j = cls.argmax(1)
        conf = cls[np.arange(len(j)), j]
        keep = conf > conf_thres
        rows = np.concatenate([box, conf[:, None], j[:, None].astype(np.float32), extra], 1)[
            keep
        ].astype(np.float32)
        if classes is not None:
            rows = rows[np.isin(rows[:, 5], np.asarray(classes, np.float32))]
        if len(rows) > MAX_NMS:
            rows = rows[np.argsort(-rows[:, 4], kind="stable")[:MAX_NMS]]
        offset = rows[:, 5:6] * np.float32(0 if agnostic else MAX_WH)
        i = nms(rows[:, :4] + offset, rows[:, 4], iou_thres)[:max_det]
        out.append(rows[i])
    return out


def _gain_pad(
    img1_shape: Sequence[int], img0_shape: Sequence[int]
) -> tuple[float, float, int, int]:
    gain = min(img1_shape[0] / img0_shape[0], img1_shape[1] / img0_shape[1])
    new_h, new_w = (max(round(x * gain), 1) for x in img0_shape[:2])
    gain_y, gain_x = new_h / img0_shape[0], new_w / img0_shape[1]
    pad_x = round((img1_shape[1] - new_w) / 2 - 0.1)
    pad_y = round((img1_shape[0] - new_h) / 2 - 0.1)
    return gain_x, gain_y, pad_x, pad_y


def scale_boxes(
    img1_shape: Sequence[int], boxes: np.ndarray, img0_shape: Sequence[int]
) -> np.ndarray:
    """``ultralytics.utils.ops.scale_boxes``: (N, 4) xyxy from the letterboxed ``img1_shape``
    (h, w) back to ``img0_shape`` (h, w), clipped to it; in place."""
    gain_x, gain_y, pad_x, pad_y = _gain_pad(img1_shape, img0_shape)
    boxes[..., [0, 2]] -= pad_x
    boxes[..., [1, 3]] -= pad_y
    boxes[..., [0, 2]] /= gain_x
    boxes[..., [1, 3]] /= gain_y
    h, w = img0_shape[:2]
    boxes[..., [0, 2]] = boxes[..., [0, 2]].clip(0, w)
    boxes[..., [1, 3]] = boxes[..., [1, 3]].clip(0, h)
    return boxes


def scale_coords(
    img1_shape: Sequence[int], coords: np.ndarray, img0_shape: Sequence[int]
) -> np.ndarray:
    """``ultralytics.utils.ops.scale_coords``: (..., 2+) points (x, y first) back to
    ``img0_shape`` (h, w), clipped to it; in place."""
    gain_x, gain_y, pad_x, pad_y = _gain_pad(img1_shape, img0_shape)
    coords[..., 0] -= pad_x
    coords[..., 1] -= pad_y
    coords[..., 0] /= gain_x
    coords[..., 1] /= gain_y
    h, w = img0_shape[:2]
    coords[..., 0] = coords[..., 0].clip(0, w)
    coords[..., 1] = coords[..., 1].clip(0, h)
    return coords
