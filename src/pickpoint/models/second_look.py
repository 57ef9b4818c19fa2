"""A second look at each StarBL-YOLO candidate: full-resolution crop -> class and point offset.

Beyond seed 000 (docs/decisions.md, "Second look"). Whether a cherry-tomato bunch is pickable
depends on whether its peduncle is visible around the picking point (seed 000 §2.1.3): a
structure one or two pixels wide at the network's 256 px input. The detector finds the bunches
but splits its score between the two classes on the borderline ones (docs/model-card-notes.md).
The second look re-reads every candidate at the frame's own resolution:

    candidate (box, class, score, keypoint)  ->  W x W crop of the network input at full
    resolution, centred on the predicted picking point, + 7 scalar features of the candidate
    ->  small CNN  ->  p(pickable), p(non-pickable), p(no bunch) and a (dx, dy) pixel offset
    of the picking point.

:func:`decide` turns those into the final targets (one class, a score, the moved point,
class-agnostic NMS); the pipeline (:mod:`pickpoint.pipeline.methods.starbl`) and the trainer's
operating-point search (:mod:`pickpoint.eval.second_look_train`) share it, so the threshold
chosen is the one applied. The network lives inside the detector's checkpoint under
:data:`CHECKPOINT_KEY` (plain tensors and numbers: it loads with the restricted loader,
docs/trust.md); a checkpoint fine-tuned from it has none, as it should (the second look is
trained on one detector's candidates).

Crops are in the network input's channel order and scale (B, G, R[, D] uint8 / 255, the
training dataloader's), zero outside the frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pickpoint.boxes import box_iou
from pickpoint.errors import CheckpointError, ConfigError, ShapeError

__all__ = [
    "CHECKPOINT_KEY",
    "DECISIONS",
    "NON_PICKABLE",
    "NO_BUNCH",
    "NUM_FEATURES",
    "OFFSET_SCALE_PX",
    "PICKABLE",
    "TTA_MODES",
    "Candidates",
    "build_net",
    "candidate_features",
    "candidates_from_results",
    "crop_windows",
    "decide",
    "read_state",
]

#: Key of the second look inside a checkpoint dict.
CHECKPOINT_KEY = "pickpoint_second_look"
#: The network's class logits, in this order, whatever the detector's class ids are: the
#: pipeline and the trainer map the model's pickable class to ``PICKABLE`` and its other class
#: to ``NON_PICKABLE``.
PICKABLE, NON_PICKABLE, NO_BUNCH = 0, 1, 2
#: Scalar features per candidate (:func:`candidate_features`).
NUM_FEATURES = 7
#: The network predicts offsets in units of this many pixels.
OFFSET_SCALE_PX = 16.0
#: Version of the stored state: 3 stores ``tta``; version 2 (``decision``, no ``tta``: read as
#: ``"none"``) and version 1 (a ``classify`` flag) are read. An older pickpoint refuses a
#: version-3 state instead of running it without the mirror view it was calibrated with.
STATE_VERSION = 3
#: How :func:`decide` turns candidates into targets (docs/second-look.md).
DECISIONS = ("points", "classify", "merge")
#: How the detector reads a frame for the second look: ``"none"`` (the frame only) or
#: ``"flip"`` (the frame and its mirror, fused: :mod:`pickpoint.models.flip_views`). Stored
#: with the second look (absent: ``"none"``), as it was calibrated with it.
TTA_MODES = ("none", "flip")


@dataclass
class Candidates:
    """The detector's candidates of one frame (N boxes, before the second look).

    Attributes:
        xyxy: (N, 4) float32 pixels, corner origin. cls: (N,) int64 detector class.
        conf: (N,) float32 detector score. point: (N, 2) float32 predicted picking point
            (pixels, corner origin; every box has one, also non-pickable ones).
        point_conf: (N,) float32 keypoint confidence.
    """

    xyxy: np.ndarray
    cls: np.ndarray
    conf: np.ndarray
    point: np.ndarray
    point_conf: np.ndarray

    def __post_init__(self) -> None:
        self.xyxy = np.asarray(self.xyxy, np.float32).reshape(-1, 4)
        n = len(self.xyxy)
        self.cls = np.asarray(self.cls, np.int64).reshape(n)
        self.conf = np.asarray(self.conf, np.float32).reshape(n)
        self.point = np.asarray(self.point, np.float32).reshape(n, 2)
        self.point_conf = np.asarray(self.point_conf, np.float32).reshape(n)

    def __len__(self) -> int:
        return len(self.xyxy)


def crop_windows(
    image: np.ndarray, centres_xy: np.ndarray, window: int, scale: bool = True
) -> np.ndarray:
    """(N, C, window, window) crops of ``image`` centred on ``centres_xy``: float32 in [0, 1]
    (``scale``, the network's input) or the image's own uint8 values (the trainer's store).

    Args:
        image: (H, W, C) uint8 network input at full resolution.
        centres_xy: (N, 2) pixels, corner origin; the crop covers pixel columns
            ``floor(x) - window // 2 ... + window - 1`` (same for rows).
        window: crop side in pixels.
    Zero where the window leaves the frame.
    """
    if image.ndim != 3 or image.dtype != np.uint8:
        raise ShapeError(f"crop_windows: expected an (H, W, C) uint8 image, got "
                         f"{image.shape} {image.dtype}")  # fmt: skip
    c = np.asarray(centres_xy, np.float64).reshape(-1, 2)
    h, w, ch = image.shape
    half = window // 2
    pad = np.zeros((h + 2 * window, w + 2 * window, ch), np.uint8)
    pad[window : window + h, window : window + w] = image
    out = np.zeros((len(c), ch, window, window), np.uint8)
    for i, (x, y) in enumerate(c):
        if not (np.isfinite(x) and np.isfinite(y)):
            continue
        # window start in the padded image, kept inside it (far-off centres: an empty crop)
        x0 = int(np.clip(np.floor(x) - half + window, 0, w + window))
        y0 = int(np.clip(np.floor(y) - half + window, 0, h + window))
        out[i] = pad[y0 : y0 + window, x0 : x0 + window].transpose(2, 0, 1)
    return out.astype(np.float32) / np.float32(255.0) if scale else out


def candidate_features(
    cand: Candidates, image_hw: tuple[int, int], pickable_id: int = 0
) -> np.ndarray:
    """(N, 7) float32: detector score, detector class is pickable (``pickable_id``), keypoint
    confidence, box width / image width, box height / image height, and the point's position
    inside its box (0..1 across, 0..1 down; outside the box beyond 0..1)."""
    h, w = image_hw
    b = cand.xyxy.astype(np.float64)
    bw = np.maximum(b[:, 2] - b[:, 0], 1.0)
    bh = np.maximum(b[:, 3] - b[:, 1], 1.0)
    px = np.nan_to_num((cand.point[:, 0] - b[:, 0]) / bw, nan=0.5)
    py = np.nan_to_num((cand.point[:, 1] - b[:, 1]) / bh, nan=0.0)
    f = np.stack([cand.conf, cand.cls == pickable_id, np.nan_to_num(cand.point_conf),
                  bw / w, bh / h, px, py], axis=1)  # fmt: skip
    return f.astype(np.float32)


def build_net(in_channels: int, window: int):
    """The second-look CNN (torch): four stride-2 Conv-BN-SiLU stages on the crop, flattened
    (the stalk's position in the window matters), joined with the scalar features, two linear
    layers -> 5 outputs (3 class logits: pickable, non-pickable, no bunch; 2 point offsets in
    :data:`OFFSET_SCALE_PX` units). About 0.3 M parameters, 4 M multiply-adds at 64 px."""
    import torch
    from torch import nn

    class SecondLookNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            widths = (16, 32, 64, 96)
            layers, c = [], in_channels
            for out in widths:
                layers += [nn.Conv2d(c, out, 3, 2, 1, bias=False),
                           nn.BatchNorm2d(out), nn.SiLU()]  # fmt: skip
                c = out
            self.body = nn.Sequential(*layers)
            side = window // 16
            self.head = nn.Sequential(
                nn.Linear(c * side * side + NUM_FEATURES, 128), nn.SiLU(), nn.Dropout(0.1),
                nn.Linear(128, 5),
            )  # fmt: skip

        def forward(self, crops: torch.Tensor, feats: torch.Tensor) -> torch.Tensor:
            z = self.body(crops).flatten(1)
            return self.head(torch.cat([z, feats], 1))

    return SecondLookNet()


def read_state(ckpt: Any, source: str = "checkpoint") -> dict[str, Any] | None:
    """The second look stored in a checkpoint dict (``None`` when it has none), checked."""
    if not isinstance(ckpt, dict) or CHECKPOINT_KEY not in ckpt:
        return None
    state = ckpt[CHECKPOINT_KEY]
    version = state.get("version") if isinstance(state, dict) else None
    if version not in (1, 2, STATE_VERSION):
        raise CheckpointError(f"{source}: {CHECKPOINT_KEY} version {version!r}; this pickpoint "
                              f"reads versions 1 to {STATE_VERSION}")  # fmt: skip
    how = "classify" if version == 1 else "decision"
    need = {"version", "window", "channels", "state_dict", "min_score", how}
    need |= {"tta"} if version >= 3 else set()
    if not need <= set(state):
        raise CheckpointError(f"{source}: {CHECKPOINT_KEY} version {version} must hold "
                              f"{sorted(need)}, has {sorted(state)}")  # fmt: skip
    state = dict(state)
    if version == 1:  # a classify flag: classify or points only
        state["decision"] = "classify" if state.pop("classify") else "points"
    if state["decision"] not in DECISIONS:
        raise CheckpointError(f"{source}: {CHECKPOINT_KEY} decision {state['decision']!r}; "
                              f"expected one of {list(DECISIONS)}")  # fmt: skip
    state.setdefault("tta", "none")
    if state["tta"] not in TTA_MODES:
        raise CheckpointError(f"{source}: {CHECKPOINT_KEY} tta {state['tta']!r}; expected one "
                              f"of {list(TTA_MODES)}")  # fmt: skip
    return state


def softmax(logits: np.ndarray) -> np.ndarray:
    """Row-wise softmax of (N, K) logits."""
    z = logits - logits.max(axis=1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)


def decide(
    cand: Candidates,
    outputs: np.ndarray,
    min_score: float,
    nms_iou: float = 0.6,
    refine_point: bool = True,
    decision: str = "classify",
    pickable_id: int = 0,
    non_pickable_id: int = 1,
) -> tuple[np.ndarray, ...]:
    """The targets of one frame from the candidates and the network's (N, 5) outputs.

    ``decision`` (one of :data:`DECISIONS`):

    - ``"points"``: the detector's class and score stand; the second look only moves points.
    - ``"classify"``: each candidate takes the likelier of pickable / non-pickable and that
      probability as its score; class-agnostic NMS at ``nms_iou`` (``cv2.dnn.NMSBoxes``) keeps
      one box per bunch (the detector's class-aware NMS may have left one of each class).
    - ``"merge"``: the candidates of one bunch (greedy, highest detector score first, IoU >=
      ``nms_iou`` with the leader) become one target: the leader's box and point, the sum of
      the best detector score of each class in the group as its score (capped at 1: a bunch
      the detector splits between the two classes keeps its full score) and the second look's
      likelier class of the leader. Not in seed 000; pickpoint's own rule (docs/second-look.md).

    Then targets scoring under ``min_score`` are dropped, and a pickable target's point moves
    by the predicted offset when ``refine_point``. Returns (keep indices into the candidates,
    class ids, scores, points (K, 2)), highest score first.
    """
    import cv2

    if decision not in DECISIONS:
        raise ConfigError(f"second look: decision must be one of {list(DECISIONS)}, got "
                         f"{decision!r}")  # fmt: skip
    n = len(cand)
    outputs = np.asarray(outputs, np.float32)
    if outputs.shape != (n, 5):
        raise ShapeError(f"second look: expected ({n}, 5) outputs, got {outputs.shape}")
    if n == 0:
        empty = np.zeros(0, np.int64)
        return empty, empty, np.zeros(0, np.float32), np.zeros((0, 2), np.float32)
    prob = softmax(outputs[:, :3].astype(np.float64))
    is_pick = prob[:, PICKABLE] >= prob[:, NON_PICKABLE]
    look_cls = np.where(is_pick, pickable_id, non_pickable_id).astype(np.int64)
    if decision == "merge":
        keep, score = _merge_bunches(cand, nms_iou)
        cls_all = look_cls
        keep = keep[score[keep] >= min_score]
    elif decision == "classify":
        score = np.where(is_pick, prob[:, PICKABLE], prob[:, NON_PICKABLE]).astype(np.float32)
        cls_all = look_cls
        b = cand.xyxy.astype(np.float64)
        xywh = np.stack([b[:, 0], b[:, 1], b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]], 1)
        above = np.flatnonzero(score >= min_score)
        idx = cv2.dnn.NMSBoxes(xywh[above].tolist(), score[above].tolist(), 0.0, float(nms_iou))
        keep = above[np.asarray(idx, np.int64).reshape(-1)]
    else:
        score, cls_all = cand.conf, cand.cls
        keep = np.flatnonzero(score >= min_score)
    keep = keep[np.argsort(-score[keep], kind="stable")]
    cls = cls_all[keep]
    pts = cand.point[keep].copy()
    if refine_point:
        pick = cls == pickable_id
        pts[pick] += outputs[keep][pick, 3:5] * OFFSET_SCALE_PX
    return keep, cls, score[keep].astype(np.float32), pts


def _merge_bunches(cand: Candidates, iou: float) -> tuple[np.ndarray, np.ndarray]:
    """(leader indices, (N,) float32 scores: a leader's bunch score, 0 elsewhere) of the
    greedy grouping of :func:`decide`'s ``"merge"``."""
    ious = box_iou(cand.xyxy, cand.xyxy)
    free = np.ones(len(cand), bool)
    score = np.zeros(len(cand), np.float32)
    leaders = []
    for i in np.argsort(-cand.conf, kind="stable"):
        if not free[i]:
            continue
        group = np.flatnonzero(free & (ious[i] >= iou))
        group = np.union1d(group, [i])  # a degenerate box overlaps nothing, itself included
        free[group] = False
        best = [cand.conf[group][cand.cls[group] == k].max() for k in np.unique(cand.cls[group])]
        score[i] = min(1.0, float(np.sum(best)))
        leaders.append(i)
    return np.asarray(leaders, np.int64), score


def candidates_from_results(pred: Any) -> Candidates:
    """The candidates of one Ultralytics-style ``Results`` of a one-keypoint pose model (torch
    or the ONNX backend's NumPy results): every box with its raw keypoint."""
    boxes = pred.boxes
    n = 0 if boxes is None else len(boxes)
    if n == 0:
        z = np.zeros(0, np.float32)
        return Candidates(np.zeros((0, 4)), np.zeros(0, np.int64), z, np.zeros((0, 2)), z)
    kps = getattr(pred, "keypoints", None)
    if kps is None or kps.xy is None or kps.xy.shape[1] == 0:
        raise ShapeError("second look: the detector's results carry no keypoints")
    kc = kps.conf[:, 0].cpu().numpy() if kps.conf is not None else np.ones(n)
    return Candidates(boxes.xyxy.cpu().numpy(), boxes.cls.cpu().numpy(),
                      boxes.conf.cpu().numpy(), kps.xy[:, 0].cpu().numpy(), kc)  # fmt: skip
