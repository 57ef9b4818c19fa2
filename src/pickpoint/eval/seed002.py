"""Seed 002's evaluation: detection metrics of single fruit and ``pickpoint experiment nms``.

Seed 002 reports mAP, recall and accuracy (§2.2.6) without formulas. pickpoint reads them as
(docs/decisions.md, "Seed 002 metrics"): **mAP** = COCO-protocol box AP at IoU 0.5 of the one
class (:func:`pickpoint.eval.average_precision`, 101-point interpolation); **recall** and
**accuracy** = TP / (TP + FN) and TP / (TP + FP + FN) at IoU 0.5 (detection has no true
negatives), at the confidence with the best F1 on the same split - each row at its own
operating point, because Classness changes the scale of the scores.

``experiment nms`` (seed 002 Table 1, measured): the raw candidates of one trained model are
computed once per test image (:func:`pickpoint.models.candidates.raw_candidates`), then every
row re-scores and suppresses the *same* candidates (:func:`pickpoint.pipeline.methods.ctd.
score_and_suppress`), so the rows differ in post-processing only. Classness needs the depth of
each test image: ``<dataset>/raw/<image stem>_depth.png`` (16-bit millimetres, as ``pickpoint
synth`` writes it).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import FileFormatError
from pickpoint.eval.coco import average_precision
from pickpoint.eval.dataset import SplitData, resolve_data_yaml
from pickpoint.eval.instances import Instances
from pickpoint.eval.matching import detection_counts
from pickpoint.rgbd.encode import FAR_MM, NEAR_MM

__all__ = ["NMS_ROWS", "NMSRow", "detection_metrics", "nms_experiment", "split_depths"]

#: Confidence thresholds searched for the best-F1 operating point.
CONF_GRID = np.round(np.arange(0.05, 0.96, 0.05), 2)


@dataclass(frozen=True)
class NMSRow:
    """One row of the NMS table: a display name, the NMS variant, the Classness mode, and
    whether the candidates are first gated by the network score (``gate`` of
    :func:`nms_experiment`, the pipeline's ``candidate_conf``)."""

    name: str
    nms: str
    classness: str = "off"
    gated: bool = False


#: Seed 002 Table 1's variants on the network score, then Classness (Eq. 10) with regular NMS
#: and with CWD-NMS (Eq. 11), on every candidate (network score >= 0.001) and, as the pipeline
#: runs it, on the candidates that pass the network-score gate.
NMS_ROWS: tuple[NMSRow, ...] = (
    NMSRow("Regular", "regular"),
    NMSRow("Weighted", "weighted"),
    NMSRow("DIoU", "diou"),
    NMSRow("CIoU", "ciou"),
    NMSRow("Soft (Gaussian)", "soft"),
    NMSRow("CWD (Eq. 11)", "cwd"),
    NMSRow("Classness + Regular", "regular", "replace"),
    NMSRow("Classness + CWD (CTD)", "cwd", "replace"),
    NMSRow("score x Classness + CWD", "cwd", "multiply"),
    NMSRow("Regular, gated", "regular", "off", True),
    NMSRow("Classness + CWD (CTD), gated", "cwd", "replace", True),
)


def split_depths(split: SplitData, data_yaml: str | Path) -> list[Path]:
    """The depth file of every image of ``split``: ``raw/<stem>_depth.png`` beside data.yaml."""
    _, root = resolve_data_yaml(data_yaml)
    paths = [root / "raw" / f"{p.stem}_depth.png" for p in split.images]
    missing = [p for p in paths if not p.is_file()]
    if missing:
        raise FileFormatError(
            f"{missing[0]}: depth of test image {split.images[len(paths) - len(missing)].name} "
            f"not found ({len(missing)} of {len(paths)} missing); Classness (seed 002 Eq. 10) "
            "needs raw/<image stem>_depth.png, 16-bit millimetres, beside data.yaml"
        )
    return paths


def detection_metrics(preds: Sequence[Instances], gts: Sequence[Instances]) -> dict[str, float]:
    """mAP50 and recall / precision / accuracy / F1 at the best-F1 confidence (module doc)."""
    ap = average_precision(preds, gts, "bbox", class_ids=[0])
    best = None
    for c in CONF_GRID:
        counts = detection_counts(preds, gts, conf=float(c))
        if best is None or counts.f1 > best[1].f1:
            best = (float(c), counts)
    conf, counts = best
    return {
        "map50": round(ap.map50(0), 4),
        "map50_95": round(ap.map50_95(0), 4),
        "precision": round(counts.precision, 4),
        "recall": round(counts.recall, 4),
        "accuracy": round(counts.accuracy, 4),
        "f1": round(counts.f1, 4),
        "conf": conf,
    }


def _instances(pred: Any) -> Instances:
    return Instances(pred.boxes.astype(np.float64), pred.classes, pred.scores.astype(np.float64))


def nms_experiment(
    model: Any,
    split: SplitData,
    depth_paths: Sequence[Path],
    imgsz: int,
    rows: Sequence[NMSRow] = NMS_ROWS,
    iou: float = 0.5,
    near_mm: float = NEAR_MM,
    far_mm: float = FAR_MM,
    gate: float = 0.1,
    log=print,
) -> list[dict[str, Any]]:
    """Seed 002 Table 1 on one model: a record per row with the metrics of
    :func:`detection_metrics`, the candidates per frame and the post-processing milliseconds
    per frame (Classness + NMS, median over the frames). Candidates keep network scores
    >= 0.001, the evaluation threshold; ``gated`` rows keep those >= ``gate`` (the pipeline's
    ``candidate_conf``: without it, Classness ranks every candidate by depth alone)."""
    import cv2

    from pickpoint.models.candidates import Candidates, raw_candidates
    from pickpoint.pipeline.methods.ctd import CTDOptions, score_and_suppress
    from pickpoint.rgbd.images import read_image

    cands, depths = [], []
    for i in range(len(split.images)):
        cands.append(raw_candidates(model, [split.read(i)], imgsz, conf=0.001)[0])
        depths.append(read_image(depth_paths[i], cv2.IMREAD_UNCHANGED, "depth image"))
    log(f"nms: {len(cands)} test images, {np.mean([len(c) for c in cands]):.0f} candidates each")
    records = []
    for row in rows:
        opts = CTDOptions(classness=row.classness, nms=row.nms, nms_iou=iou, candidate_conf=0.0)
        preds, times = [], []
        for c, d in zip(cands, depths, strict=True):
            if row.gated:
                k = c.scores >= gate
                c = Candidates(c.boxes[k], c.scores[k], c.classes[k])
            t0 = time.perf_counter()
            p = score_and_suppress(c, d, opts, near_mm, far_mm, conf=0.001)
            times.append((time.perf_counter() - t0) * 1e3)
            preds.append(_instances(p))
        rec = {"row": row.name, "nms": row.nms, "classness": row.classness, "iou": iou,
               "gate": gate if row.gated else 0.001,
               **detection_metrics(preds, split.ground_truth),
               "ms_per_frame": round(float(np.median(times)), 2),
               "candidates_per_frame": round(float(np.mean([len(c) for c in cands])), 1),
               }  # fmt: skip
        log(f"  {row.name}: mAP50 {rec['map50']:.3f} recall {rec['recall']:.3f} "
            f"accuracy {rec['accuracy']:.3f} {rec['ms_per_frame']:.1f} ms")  # fmt: skip
        records.append(rec)
    return records


def nms_table(records: Sequence[dict[str, Any]]) -> str:
    """Markdown table of :func:`nms_experiment` records."""
    head = ("| post-processing | NMS | Classness | candidates | mAP50 | recall | accuracy | "
            "precision | conf | ms / frame |\n"
            "|---|---|---|---|---|---|---|---|---|---|\n")  # fmt: skip
    lines = [
        f"| {r['row']} | {r['nms']} | {r['classness']} | score >= {r['gate']:g} | "
        f"{r['map50']:.3f} | {r['recall']:.3f} | "
        f"{r['accuracy']:.3f} | {r['precision']:.3f} | {r['conf']:.2f} | {r['ms_per_frame']:.1f} |"
        for r in records
    ]
    return head + "\n".join(lines) + "\n"
