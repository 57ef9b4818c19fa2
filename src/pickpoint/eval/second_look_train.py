"""Training the second look (:mod:`pickpoint.models.second_look`) on a detector's candidates.

1. :func:`collect`: the detector runs on every image of a labelled split at a low score gate
   (``candidate_conf``); each candidate is labelled by the ground-truth bunch it overlaps
   (IoU >= 0.5: ``PICKABLE`` or ``NON_PICKABLE`` by that bunch's class, whichever id the data
   gives the pickable class; none: ``NO_BUNCH``) and, for a pickable
   bunch with a visible picking point, the offset from the predicted to the labelled point.
   Crops (window + 2 x jitter pixels) are kept as uint8.
2. :func:`train`: AdamW with a cosine schedule; cross-entropy on the three classes and a
   smooth-L1 loss on the offsets; random shifts of up to ``jitter`` pixels (the offset target
   moves with the crop) and horizontal flips (offset and point position mirrored).
3. :func:`choose_min_score`: the score threshold with the best pickable F1 on another split,
   through :func:`pickpoint.models.second_look.decide` - the function the pipeline applies
   (the three decisions compared and stored by :mod:`pickpoint.eval.second_look_fit`).

Use a split the detector was not trained on: on its own training images a detector's
candidates are more confident and better placed than on new frames, and the second look would
learn that. The shipped model's recipe is in docs/model-card.md.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from pickpoint.errors import ConfigError
from pickpoint.eval.dataset import SplitData
from pickpoint.eval.instances import Instances
from pickpoint.eval.matching import box_iou, detection_counts
from pickpoint.models.second_look import (
    NO_BUNCH,
    NON_PICKABLE,
    OFFSET_SCALE_PX,
    PICKABLE,
    Candidates,
    candidate_features,
    candidates_from_results,
    crop_windows,
    decide,
)

__all__ = [
    "FrameCandidates", "class_ids", "collect", "train", "choose_min_score", "outputs_of",
]  # fmt: skip

THRESHOLDS = tuple(round(0.25 + 0.05 * k, 2) for k in range(12))  # 0.25 .. 0.80


@dataclass
class FrameCandidates:
    """One image's candidates with their labels.

    Attributes:
        cand: the detector's :class:`Candidates`. crops: (N, C, S, S) uint8 with
            S = window + 2 * jitter, centred on the candidates' points. feats: (N, 7) float32.
        label: (N,) int64 ``PICKABLE`` / ``NON_PICKABLE`` / ``NO_BUNCH`` (the network's
            class order, not the data's ids). offset: (N, 2) float32
            labelled minus predicted point, pixels; NaN where there is no labelled point.
        gt: the image's ground truth.
    """

    cand: Candidates
    crops: np.ndarray
    feats: np.ndarray
    label: np.ndarray
    offset: np.ndarray
    gt: Instances


def class_ids(names: dict[int, str], source: str, pickable_name: str = "pickable"):
    """(pickable id, other id) of a two-class data set whose pickable class is named
    ``pickable_name``; refused with the set's class names otherwise."""
    pick = [k for k, v in names.items() if v == pickable_name]
    if len(names) != 2 or len(pick) != 1:
        raise ConfigError(f"{source}: the second look needs two classes, one of them named "
                          f"{pickable_name!r}; the data has {names}")  # fmt: skip
    return pick[0], next(k for k in names if k != pick[0])


def label_candidates(cand: Candidates, gt: Instances, iou: float = 0.5, pickable_id: int = 0):
    """(labels (N,), offsets (N, 2)) of candidates against one image's ground truth, whose
    pickable class is ``pickable_id`` (any other class: ``NON_PICKABLE``)."""
    n = len(cand)
    label = np.full(n, NO_BUNCH, np.int64)
    offset = np.full((n, 2), np.nan, np.float32)
    if n == 0 or len(gt.boxes) == 0:
        return label, offset
    ious = box_iou(cand.xyxy.astype(np.float64), gt.boxes)
    best = ious.argmax(1)
    hit = ious[np.arange(n), best] >= iou
    is_pick = gt.classes[best] == pickable_id
    label[hit] = np.where(is_pick[hit], PICKABLE, NON_PICKABLE)
    if gt.keypoints is not None and gt.visible is not None:
        ok = hit & is_pick & gt.visible[best, 0]
        offset[ok] = gt.keypoints[best[ok], 0] - cand.point[ok]
    return label, offset


def collect(
    detector,
    split: SplitData,
    imgsz: int,
    window: int,
    jitter: int = 8,
    candidate_conf: float = 0.05,
    iou: float = 0.7,
    channels: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    pickable_id: int = 0,
    tta: str = "none",
) -> list[FrameCandidates]:
    """The labelled candidates of every image of ``split`` (step 1 of the module docstring);
    ``pickable_id`` is the split's pickable class; ``tta="flip"``: the candidates of the
    image and its mirror, fused (:mod:`pickpoint.models.flip_views`)."""
    from pickpoint.models.flip_views import check_tta, mirrored, two_view_candidates

    check_tta(tta, "second look")
    out = []
    for i in range(len(split.images)):
        img = split.read(i, channels)
        views = [img, mirrored(img)] if tta == "flip" else img
        preds = detector.predict(views, imgsz=imgsz, conf=candidate_conf, iou=iou, verbose=False)
        if tta == "flip":
            cand = two_view_candidates(preds[0], preds[1], img.shape[1])
        else:
            cand = candidates_from_results(preds[0])
        gt = split.ground_truth[i]
        label, offset = label_candidates(cand, gt, pickable_id=pickable_id)
        crops = crop_windows(img, cand.point, window + 2 * jitter, scale=False)
        feats = candidate_features(cand, img.shape[:2], pickable_id)
        out.append(FrameCandidates(cand, crops, feats, label, offset, gt))
        if progress:
            progress(i + 1, len(split.images))
    return out


def _stack(frames: Sequence[FrameCandidates]):
    crops = np.concatenate([f.crops for f in frames]) if frames else np.zeros((0, 1, 1, 1))
    feats = np.concatenate([f.feats for f in frames])
    label = np.concatenate([f.label for f in frames])
    offset = np.concatenate([f.offset for f in frames])
    return crops, feats, label, offset


def train(
    frames: Sequence[FrameCandidates],
    window: int,
    jitter: int = 8,
    epochs: int = 30,
    batch: int = 64,
    lr: float = 2e-3,
    seed: int = 0,
    log: Callable[[str], None] = print,
):
    """The trained second-look network (torch, eval mode) on the candidates of ``frames``."""
    import torch
    import torch.nn.functional as F

    from pickpoint.models.second_look import build_net

    crops, feats, label, offset = _stack(frames)
    if len(label) == 0:
        raise ConfigError("second look: the detector gave no candidates on the training split")
    if not (label == PICKABLE).any():
        raise ConfigError("second look: no candidate overlaps a pickable bunch in the training "
                          "split (check its labels and the detector)")  # fmt: skip
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = build_net(crops.shape[1], window)
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    steps = epochs * int(np.ceil(len(label) / batch))
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, lr, total_steps=steps, pct_start=0.1)
    has_off = np.isfinite(offset[:, 0])
    for epoch in range(epochs):
        net.train()
        order = rng.permutation(len(label))
        total = 0.0
        for s in range(0, len(order), batch):
            b = order[s : s + batch]
            sx, sy = rng.integers(-jitter, jitter + 1, (2, len(b)))
            x = np.stack([crops[j, :, jitter + dy : jitter + dy + window,
                                jitter + dx : jitter + dx + window]
                          for j, dx, dy in zip(b, sx, sy, strict=True)])  # fmt: skip
            f = feats[b].copy()
            off = offset[b] - np.stack([sx, sy], 1)  # the crop centre moved by (sx, sy)
            flip = rng.random(len(b)) < 0.5
            x[flip] = x[flip, :, :, ::-1]
            off[flip, 0] *= -1
            f[flip, 5] = 1.0 - f[flip, 5]
            xt = torch.from_numpy(np.ascontiguousarray(x, np.float32) / 255.0)
            out = net(xt, torch.from_numpy(f))
            loss = F.cross_entropy(out[:, :3], torch.from_numpy(label[b]))
            m = has_off[b]
            if m.any():
                target = torch.from_numpy(off[m].astype(np.float32) / OFFSET_SCALE_PX)
                loss = loss + F.smooth_l1_loss(out[torch.from_numpy(m), 3:5], target)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(b)
        log(f"second look epoch {epoch + 1}/{epochs}: loss {total / len(label):.4f}")
    return net.eval()


def outputs_of(net, frames: Sequence[FrameCandidates], window: int, jitter: int = 8):
    """(N_i, 5) network outputs for each frame's candidates (centre crops, no augmentation)."""
    import torch

    outs = []
    with torch.inference_mode():
        for fr in frames:
            if len(fr.label) == 0:
                outs.append(np.zeros((0, 5), np.float32))
                continue
            x = fr.crops[:, :, jitter : jitter + window, jitter : jitter + window]
            xt = torch.from_numpy(np.ascontiguousarray(x, np.float32) / 255.0)
            outs.append(net(xt, torch.from_numpy(fr.feats)).numpy())
    return outs


def _instances(
    cand: Candidates,
    out: np.ndarray,
    min_score: float,
    nms_iou: float,
    decision: str,
    ids: tuple[int, int],
) -> Instances:
    keep, cls, score, pts = decide(cand, out, min_score, nms_iou, decision=decision,
                                   pickable_id=ids[0], non_pickable_id=ids[1])  # fmt: skip
    return Instances(cand.xyxy[keep].astype(np.float64), cls, score.astype(np.float64),
                     pts[:, None].astype(np.float64), np.ones((len(keep), 1), bool))  # fmt: skip


def choose_min_score(
    outputs: Sequence[np.ndarray],
    frames: Sequence[FrameCandidates],
    decision: str = "classify",
    nms_iou: float = 0.6,
    thresholds: Sequence[float] = THRESHOLDS,
    ids: tuple[int, int] = (0, 1),
) -> tuple[float, list[dict[str, float]]]:
    """The threshold with the best pickable F1 (IoU >= 0.5) and the sweep, one row per
    threshold: ``min_score``, ``P``, ``R``, ``F1``, ``median_px`` (matched pickable points,
    refined). ``decision`` as in :func:`~pickpoint.models.second_look.decide` (``"points"``: the
    threshold is on the detector's score). ``ids``: the data's (pickable, other) class ids."""
    from pickpoint.eval.matching import match_instances

    gts = [f.gt for f in frames]
    rows = []
    for t in thresholds:
        preds = [
            _instances(f.cand, o, t, nms_iou, decision, ids)
            for f, o in zip(frames, outputs, strict=True)
        ]
        c = detection_counts(preds, gts, conf=0.0, class_ids=[ids[0]])
        errs = []
        for p, g in zip(preds, gts, strict=True):
            m = match_instances(p, g)
            for i, j in zip(m.pred, m.gt, strict=True):
                if g.classes[j] == ids[0] and g.visible is not None and g.visible[j, 0]:
                    errs.append(float(np.linalg.norm(p.keypoints[i, 0] - g.keypoints[j, 0])))
        f1 = 2 * c.precision * c.recall / max(c.precision + c.recall, 1e-9)
        med = round(float(np.median(errs)), 3) if errs else float("nan")
        rows.append({"min_score": float(t), "P": round(c.precision, 4), "R": round(c.recall, 4),
                     "F1": round(f1, 4), "median_px": med})  # fmt: skip
    best = max(rows, key=lambda r: (r["F1"], -abs(r["min_score"] - 0.5)))
    return best["min_score"], rows
