"""Scoring of the seed 003 detection experiments (:mod:`pickpoint.eval.scm_runs`, §3.1).

* the light / occlusion subsets of Tables 2-3, read from the lychee ground truth
  ``<data>/raw/<image stem>.json`` -> ``"lychee": {"light": low|strong|shadow|normal,
  "occlusion": none|fruit|leaf|both}`` for test image ``images/test/<stem>.*``
  (:func:`read_subset_tags`, :func:`subset_indices`);
* one trained row on the test split (:func:`evaluate_row`): Ultralytics' validator for P, R,
  F1, mAP50, mAP50-95 (what the paper reports), pickpoint's COCO-protocol box AP beside it,
  fused params / GFLOPs at 640 px, and per subset P / R / F1 counted one-to-one at IoU 0.5
  (:func:`pickpoint.eval.matching.detection_counts`) at one operating confidence: the
  validator's F1-optimal one (:func:`f1_optimal_conf`) unless a fixed one is given.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pickpoint.errors import FileFormatError

if TYPE_CHECKING:
    from pickpoint.eval.scm_runs import ScmSettings

__all__ = ["LIGHTS", "OCCLUSIONS", "PAPER_SUBSETS", "evaluate_row", "f1_optimal_conf",
           "read_subset_tags", "subset_indices"]  # fmt: skip

LIGHTS = ("low", "strong", "shadow")
OCCLUSIONS = ("fruit", "leaf")
_LIGHT_VALUES = (*LIGHTS, "normal")
_OCCLUSION_VALUES = ("none", "fruit", "leaf", "both")
#: Seed 003 §3.1: images and annotated fruits per test subset (Tables 2-3's text).
PAPER_SUBSETS: dict[str, tuple[int, int]] = {"low": (122, 1387), "strong": (235, 2456),
                                              "shadow": (164, 1620), "fruit": (154, 638),
                                              "leaf": (125, 287)}  # fmt: skip


def read_subset_tags(images: Sequence[Path], data_yaml: str | Path) -> list[dict[str, str]]:
    """``{"light", "occlusion"}`` of every test image from ``<root>/raw/<stem>.json``.

    Raises:
        FileFormatError: naming the first image whose JSON is missing or lacks the tags.
    """
    from pickpoint.eval.dataset import resolve_data_yaml
    from pickpoint.files import read_structured_file

    _, root = resolve_data_yaml(data_yaml)
    paths = [root / "raw" / f"{p.stem}.json" for p in images]
    missing = [p for p in paths if not p.is_file()]
    if missing:
        raise FileFormatError(
            f"{missing[0]}: ground truth of test image {missing[0].stem} not found ({len(missing)} "
            f"of {len(paths)} missing); scm-conditions needs <data>/raw/<image stem>.json with "
            '"lychee": {"light": low|strong|shadow|normal, "occlusion": none|fruit|leaf|both} '
            "(seed 003 Tables 2-3), as pickpoint synth --task lychee writes it"
        )
    tags = []
    for p in paths:
        doc = read_structured_file(p, "lychee ground truth")
        lychee = doc.get("lychee") if isinstance(doc, dict) else None
        light = lychee.get("light") if isinstance(lychee, dict) else None
        occ = lychee.get("occlusion") if isinstance(lychee, dict) else None
        if light not in _LIGHT_VALUES or occ not in _OCCLUSION_VALUES:
            raise FileFormatError(
                f'{p}: expected "lychee": {{"light": one of {list(_LIGHT_VALUES)}, '
                f'"occlusion": one of {list(_OCCLUSION_VALUES)}}}, got light {light!r}, '
                f"occlusion {occ!r}"
            )
        tags.append({"light": light, "occlusion": occ})
    return tags


def subset_indices(tags: Sequence[dict[str, str]]) -> dict[str, list[int]]:
    """Image indices per subset: ``all``, the light subsets (an image's one light value;
    ``normal`` images are in none of them) and the occlusion subsets (``both`` counts in
    ``fruit`` and in ``leaf``)."""
    out: dict[str, list[int]] = {"all": list(range(len(tags)))}
    for light in LIGHTS:
        out[light] = [i for i, t in enumerate(tags) if t["light"] == light]
    for occ in OCCLUSIONS:
        out[occ] = [i for i, t in enumerate(tags) if t["occlusion"] in (occ, "both")]
    return out


def f1_optimal_conf(box) -> float:
    """The confidence at which Ultralytics' validator reports P and R: the argmax of the
    smoothed class-mean F1 curve (``ultralytics.utils.metrics.ap_per_class``); 0.25 (the
    predict default) when the validator saw no detection."""
    import numpy as np
    from ultralytics.utils.metrics import smooth

    curve = np.asarray(getattr(box, "f1_curve", []), dtype=np.float64)
    px = np.asarray(getattr(box, "px", []), dtype=np.float64)
    if curve.ndim != 2 or curve.size == 0 or not px.size or not curve.any():
        return 0.25
    return round(float(px[int(smooth(curve.mean(0), 0.1).argmax())]), 4)


def _subset_metrics(preds, gts, subsets, conf: float) -> dict[str, dict[str, Any]]:
    from pickpoint.eval.coco import average_precision
    from pickpoint.eval.matching import detection_counts

    out = {}
    for name, idx in subsets.items():
        p, g = [preds[i] for i in idx], [gts[i] for i in idx]
        c = detection_counts(p, g, conf=conf, iou_threshold=0.5)
        classes = sorted({int(k) for x in g for k in x.classes})
        ap = average_precision(p, g, "bbox", class_ids=classes) if classes else None
        out[name] = {"images": len(idx), "fruits": int(sum(len(x) for x in g)), "tp": c.tp,
                     "fp": c.fp, "fn": c.fn, "p": round(c.precision, 4),
                     "r": round(c.recall, 4), "f1": round(c.f1, 4),
                     "ap50": round(ap.map50(), 4) if ap else None}  # fmt: skip
    return out


def evaluate_row(weights: Path, data: Path, split, settings: ScmSettings, run_dir: Path,
                 subsets: dict[str, list[int]] | None = None) -> dict[str, Any]:  # fmt: skip
    """Ultralytics' validator on the test split, COCO box AP, counts and, for scm-conditions,
    P / R / F1 per subset at the operating confidence."""
    import numpy as np

    from pickpoint.eval.coco import average_precision
    from pickpoint.eval.efficiency import complexity
    from pickpoint.eval.experiments import predict_split
    from pickpoint.models import PickpointYOLO

    model = PickpointYOLO(str(weights))
    cx = complexity(model, 640)
    box = model.val(data=str(data), split="test", imgsz=settings.imgsz, batch=settings.batch,
                    conf=0.001, iou=0.7, device=settings.device, workers=settings.workers,
                    plots=False, verbose=False, project=str(run_dir), name="test",
                    exist_ok=True).box  # fmt: skip
    p, r = float(box.mp), float(box.mr)
    conf_f1 = f1_optimal_conf(box)
    rec: dict[str, Any] = {
        "params_m": round(cx.params_m, 3), "gflops": round(cx.gflops, 2),
        "p": round(p, 4), "r": round(r, 4),
        "f1": round(float(np.mean(box.f1)) if len(box.f1) else 0.0, 4),
        "map50": round(float(box.map50), 4), "map50_95": round(float(box.map), 4),
        "conf_f1": conf_f1,
    }  # fmt: skip
    preds = predict_split(model, split, settings.imgsz, 3)
    classes = sorted(split.names) or [0]
    ap = average_precision(preds, split.ground_truth, "bbox", class_ids=classes)
    rec.update(coco_ap50=round(ap.map50(), 4), coco_ap50_95=round(ap.map50_95(), 4),
               n_test_images=len(split.images),
               n_test_fruits=int(sum(len(g) for g in split.ground_truth)))  # fmt: skip
    if subsets is not None:
        conf = settings.conf if settings.conf is not None else conf_f1
        rec["conf"] = conf
        rec["subsets"] = _subset_metrics(preds, split.ground_truth, subsets, conf)
    return rec
