"""Seed 001's evaluation (YOLO-TMPPD, §2.6, §3.5): mAP-kp@0.5 (Eqs. 1-2), P/R/F1, Fig. 12.

Data: the tomato task of ``pickpoint synth --task tomato`` (seed 001 §2.2): classes
0 ``tomato_stem`` (pickable tomato + pedicel, p1..p4), 1 ``stem`` (p1), 2 ``tomato`` (the
pickable fruit, p2..p4), 3 ``immature`` (no keypoints); keypoints p1 pedicel (the cut point),
p2 calyx, p3 centre, p4 bottom.

* **OKS, Eq. 1, as written**: ``OKS_p = sum_i exp(-d_pi^2 / (2 s_p^2 sigma_i^2)) delta(v_i > 0) /
  sum_i delta(v_i > 0)`` with ``s_p^2`` the ground-truth box area (:func:`eq1_oks`). The paper
  gives no sigma_i. pickpoint's choice (:data:`EQ1_SIGMAS`, docs/decisions.md "Seed 001
  keypoint sigmas"): ``sigma_i = 1 / K = 0.25`` for all four points, the value Ultralytics - whose
  code the paper modified (§3.1.2) - uses for any keypoint set that is not COCO's. With it OKS is
  0.5 at ``d = 0.29 sqrt(box area)``: 29 px for a 100 px tomato, 8 px for a 20 x 40 px stem box.
  Eq. 1 differs from pycocotools' form (``(2 sigma)^2`` and 0.53 x area); it equals pycocotools'
  OKS with ``sigma_i / (2 sqrt(0.53))`` (:func:`coco_sigmas`), which is how it is computed here,
  so the two keypoint measures below score the *same* OKS.
* **mAP-kp@0.5, Eq. 2**: ``AP@s = sum_p delta(OKS_p > s) / sum_p 1``: per class the share of
  predictions (confidence >= the operating point) whose OKS with their best ground truth of the
  class exceeds 0.5 (:func:`pickpoint.eval.coco.oks_share_above`); mAP-kp is the mean over the
  keypoint classes 0-2 that have predictions ("averaging all classes", §2.6). It is **not** COCO
  keypoint AP: no one-to-one matching, no ranking by confidence, and it does not fall when
  objects are missed (a precision, not an AP). COCO keypoint AP50 with the same OKS is reported
  beside it (:func:`pickpoint.eval.coco.average_precision`, all predictions >= 0.001).
* **P, R, F1** (Table 1) per class, at IoU 0.5, one-to-one matching
  (:func:`pickpoint.eval.matching.detection_counts`), at one confidence for all classes: the one
  with the best mean F1 over the classes (Ultralytics' validator reports P and R there) unless a
  fixed ``conf`` is given. The pickable class is ``tomato`` (2).
* **Fig. 12**: errors of the pedicel point p1 of the labelled ``tomato_stem`` targets, binned
  0-10, ..., 90-100, >100 px (bins half-open, ``[100, inf)`` last) plus ``-`` = undetected (no
  prediction of the class matches the box at IoU 0.5, or the matched prediction's p1 confidence
  is below 0.5, Ultralytics' keypoint-drawing threshold), and the share of labelled p1 within
  40 px (undetected ones count as misses). Errors are at **640 px equivalent**: the paper's
  images were resized to 640 (§3.1.2); ours are scaled by ``640 / long image side`` - equal to
  ``640 / imgsz`` for images written at the training size, the usual CPU-budget case.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pickpoint.errors import ShapeError
from pickpoint.eval.coco import AREA_FACTOR, average_precision, oks_share_above
from pickpoint.eval.instances import Instances
from pickpoint.eval.matching import detection_counts, match_instances

__all__ = [
    "CLASS_NAMES",
    "EQ1_SIGMAS",
    "HIST_LABELS",
    "KPT_CLASSES",
    "PICKABLE",
    "PickingPointErrors",
    "best_conf",
    "coco_sigmas",
    "eq1_oks",
    "map_kp",
    "picking_point_errors",
    "prf_by_class",
    "tmppd_metrics",
]

CLASS_NAMES = ("tomato_stem", "stem", "tomato", "immature")
KPT_NAMES = ("pedicel", "calyx", "centre", "bottom")
#: The pickable tomato (seed 001 §2.2: firm and ripe fruit).
PICKABLE = 2
#: Classes that carry keypoints (immature tomatoes have none, §2.2).
KPT_CLASSES = (0, 1, 2)
#: sigma_i of Eq. 1 for p1..p4: 1 / K (module docstring; the paper gives none).
EQ1_SIGMAS = (0.25, 0.25, 0.25, 0.25)
#: Fig. 12 bins: ten of 10 px, then >= 100 px, then undetected.
HIST_LABELS = (*(f"{a}-{a + 10}" for a in range(0, 100, 10)), ">100", "-")
_EDGES = np.array([*range(0, 101, 10), np.inf])
#: Confidences searched for the best mean F1 (as :mod:`pickpoint.eval.seed002`).
CONF_GRID = np.round(np.arange(0.05, 0.96, 0.05), 2)
#: The paper's image size: errors are reported at this resolution.
REF_PX = 640


def coco_sigmas(sigmas: Sequence[float] = EQ1_SIGMAS) -> np.ndarray:
    """pycocotools sigmas giving Eq. 1's OKS: ``(2 s)^2 x 0.53 A = sigma^2 A`` -> ``s``."""
    return np.asarray(sigmas, np.float64) / (2.0 * np.sqrt(AREA_FACTOR))


def eq1_oks(pred_kpts: np.ndarray, gt: Instances, sigmas: Sequence[float] = EQ1_SIGMAS):
    """Seed 001 Eq. 1 literally: (N, K, 2) predicted keypoints x M ground truths -> (N, M) OKS.

    ``exp(-d^2 / (2 s^2 sigma^2))`` averaged over the keypoints with ``v > 0``, ``s^2`` the
    ground-truth box area. Equals :func:`pickpoint.eval.coco.oks` with :func:`coco_sigmas`.
    """
    pred = np.asarray(pred_kpts, np.float64)
    out = np.zeros((pred.shape[0], len(gt)))
    sig2 = np.asarray(sigmas, np.float64) ** 2
    for j in range(len(gt)):
        vis = gt.keypoint_visible[j]
        if not vis.any():
            continue
        area = float(np.prod(gt.boxes[j, 2:] - gt.boxes[j, :2]))
        d2 = np.sum((pred - gt.keypoints[j][None]) ** 2, axis=2)
        out[:, j] = np.exp(-d2 / (2.0 * area * sig2 + np.spacing(1)))[:, vis].mean(axis=1)
    return out


def _confident(preds: Sequence[Instances], conf: float) -> list[Instances]:
    return [p.select(p.scores >= conf) for p in preds]


def map_kp(
    preds: Sequence[Instances],
    gts: Sequence[Instances],
    conf: float,
    sigmas: Sequence[float] = EQ1_SIGMAS,
    s: float = 0.5,
) -> tuple[float, dict[int, float], int]:
    """Eq. 2 at ``s``: (mean over keypoint classes, per-class share, predictions counted)."""
    confident = _confident(preds, conf)
    sig = coco_sigmas(sigmas)
    per = {c: oks_share_above(confident, gts, s, sig, class_ids=[c]) for c in KPT_CLASSES}
    vals = [v for v in per.values() if np.isfinite(v)]
    n = sum(int(np.isin(p.classes, KPT_CLASSES).sum()) for p in confident)
    return (float(np.mean(vals)) if vals else float("nan")), per, n


def prf_by_class(
    preds: Sequence[Instances], gts: Sequence[Instances], conf: float, iou: float = 0.5
) -> dict[int, dict[str, float]]:
    """P, R, F1 and the counts of each class present in ``gts`` or ``preds`` at ``conf``."""
    seen = sorted({int(c) for x in (*gts, *preds) for c in x.classes})
    out = {}
    for c in seen:
        k = detection_counts(preds, gts, conf=conf, iou_threshold=iou, class_ids=[c])
        out[c] = {"p": k.precision, "r": k.recall, "f1": k.f1, "tp": k.tp, "fp": k.fp,
                  "fn": k.fn, "n_gt": k.tp + k.fn}  # fmt: skip
    return out


def best_conf(preds: Sequence[Instances], gts: Sequence[Instances], iou: float = 0.5) -> float:
    """The confidence of :data:`CONF_GRID` with the best mean F1 over the ground-truth classes
    (the lowest such one on ties)."""
    classes = sorted({int(c) for g in gts for c in g.classes})
    best, best_f1 = float(CONF_GRID[0]), -1.0
    for c in CONF_GRID:
        f1 = np.mean(
            [detection_counts(preds, gts, float(c), iou, [k]).f1 for k in classes] or [0.0]
        )
        if f1 > best_f1 + 1e-12:
            best, best_f1 = float(c), float(f1)
    return best


@dataclass(frozen=True)
class PickingPointErrors:
    """Fig. 12 of one model: pixel errors of the detected labelled points (640 px equivalent)
    and the number of labelled points left undetected."""

    error_px: np.ndarray
    undetected: int

    @property
    def labelled(self) -> int:
        return int(self.error_px.size) + self.undetected

    def histogram(self) -> np.ndarray:
        """(12,) counts on :data:`HIST_LABELS`: ten 10 px bins, >100 px, undetected."""
        counts, _ = np.histogram(self.error_px, bins=_EDGES)
        return np.r_[counts, self.undetected].astype(np.int64)

    def within(self, px: float = 40.0) -> float:
        """Share of the *labelled* points whose error is < ``px`` (undetected = miss)."""
        return float(np.sum(self.error_px < px)) / self.labelled if self.labelled else np.nan

    @property
    def median_px(self) -> float:
        return float(np.median(self.error_px)) if self.error_px.size else float("nan")


def picking_point_errors(
    preds: Sequence[Instances],
    gts: Sequence[Instances],
    long_sides: Sequence[float],
    conf: float,
    point_class: int = 0,
    keypoint: int = 0,
    iou: float = 0.5,
    ref_px: float = REF_PX,
    need_visible: bool = True,
) -> PickingPointErrors:
    """Errors of keypoint ``keypoint`` (p1) of the labelled ``point_class`` targets.

    Per image, predictions of ``point_class`` with confidence >= ``conf`` are matched one to one
    to its ground truth (IoU >= ``iou``, :func:`pickpoint.eval.matching.match_instances`); an
    error is scaled by ``ref_px / long_sides[i]``. A labelled point is undetected when its box is
    unmatched or the matched prediction marks the point invisible (``Instances.visible``);
    with ``need_visible=False`` every matched prediction's point counts, whatever its keypoint
    confidence (an under-trained visibility head then does not hide the position error).
    """
    if not len(preds) == len(gts) == len(long_sides):
        raise ShapeError(f"{len(preds)} predictions, {len(gts)} ground truths and "
                         f"{len(long_sides)} image sizes; one of each per image")  # fmt: skip
    errors, undetected = [], 0
    for pred, gt, side in zip(preds, gts, long_sides, strict=True):
        g = gt.select(gt.classes == point_class)
        if len(g) == 0:
            continue
        labelled = g.keypoint_visible[:, keypoint]
        p = pred.select((pred.classes == point_class) & (pred.scores >= conf))
        m = match_instances(p, g, iou)
        found = np.zeros(len(g), bool)
        for i, j in zip(m.pred, m.gt, strict=True):
            if labelled[j] and (p.keypoint_visible[i, keypoint] or not need_visible):
                found[j] = True
                d = np.linalg.norm(p.keypoints[i, keypoint] - g.keypoints[j, keypoint])
                errors.append(d * ref_px / float(side))
        undetected += int(np.sum(labelled & ~found))
    return PickingPointErrors(np.asarray(errors, np.float64), undetected)


def tmppd_metrics(
    preds: Sequence[Instances],
    gts: Sequence[Instances],
    long_sides: Sequence[float],
    conf: float | None = None,
    sigmas: Sequence[float] = EQ1_SIGMAS,
) -> dict[str, Any]:
    """Every seed 001 accuracy figure of one model on one split, as a flat JSON-able record.

    ``preds`` hold every prediction down to confidence 0.001 (COCO AP needs the ranking);
    ``conf`` is the operating point of P/R/F1, Eq. 2 and Fig. 12 (default :func:`best_conf`).
    """
    conf = best_conf(preds, gts) if conf is None else float(conf)
    prf = prf_by_class(preds, gts, conf)
    mkp, per_cls, n_pred = map_kp(preds, gts, conf, sigmas)
    ap = average_precision(preds, gts, "keypoints", class_ids=list(KPT_CLASSES),
                           sigmas=coco_sigmas(sigmas))  # fmt: skip
    pts = picking_point_errors(preds, gts, long_sides, conf)
    pts_any = picking_point_errors(preds, gts, long_sides, conf, need_visible=False)
    pick = prf.get(PICKABLE, {"p": 0.0, "r": 0.0, "f1": 0.0, "n_gt": 0})
    with_gt = [v for v in prf.values() if v["n_gt"]]
    rec: dict[str, Any] = {
        "conf": conf,
        "sigmas": list(map(float, sigmas)),
        "p": pick["p"],
        "r": pick["r"],
        "f1": pick["f1"],
        "n_gt_pickable": int(pick["n_gt"]),
        "f1_all": float(np.mean([v["f1"] for v in with_gt])) if with_gt else float("nan"),
        "map_kp50": mkp,
        "n_kp_predictions": n_pred,
        "coco_kp_ap50": ap.map50(),
        "p1_median_px": pts.median_px,
        "p1_within_40": pts.within(40),
        "p1_labelled": pts.labelled,
        "p1_undetected": pts.undetected,
        "p1_histogram": pts.histogram().tolist(),
        "p1_median_px_any": pts_any.median_px,
        "p1_within_40_any": pts_any.within(40),
    }
    for c, v in prf.items():
        name = CLASS_NAMES[c] if c < len(CLASS_NAMES) else str(c)
        rec.update({f"{k}_{name}": v[k] for k in ("p", "r", "f1", "n_gt")})
    for c, v in per_cls.items():
        rec[f"map_kp50_{CLASS_NAMES[c]}"] = v
    return rec
