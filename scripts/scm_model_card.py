"""Evaluate the shipped seed 003 models on held-out lychee frames and write their model card.

    python scripts/scm_model_card.py src/pickpoint/weights/yolo-scm-synth.pt \\
        src/pickpoint/weights/scm-branch-synth.pt --data datasets/lychee-s7

The whole pipeline (``HarvestPerception``, method ``scm``: detector, grouping, branch
segmentation, picking point, 3D) runs on the test split of a held-out generator seed (7: neither
the training seed 0 nor the calibration seed 3) and is scored by
:func:`pickpoint.eval.seed003_framework.run_framework` - once with the shipped settings and
once with the picking point scan of seed 003 §3.4 as written (``scan="paper"``). Writes
``docs/model-card-scm.md`` and ``docs/results/scm-model.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from _training_runs import last_epoch  # scripts/_training_runs.py

ROOT = Path(__file__).resolve().parents[1]
#: name -> method options of the evaluated settings (the first: the shipped defaults)
VARIANTS = (("shipped (tracked scan)", {}, None), ("paper scan (§3.4 as written)",
            {"scan": "paper"}, None), ("true branch masks (diagnostic)", {}, "truth"))
#: The bars of the seed 003 work (docs/seed003.md): value, higher is better.
BARS = {"precision": 0.9, "recall": 0.9, "ari": 0.85, "miou": 0.8, "cut_within_10px": 0.9}


def _flat(rec: dict) -> dict:
    full = rec["rows"]["+ segmentation"]
    return {"precision": rec["precision"], "recall": rec["recall"], "f1": rec["f1"],
            "ari": full["ari_mean"], "ari_std": full["ari_std"],
            "miou": (rec["segmentation"] or {}).get("miou"),
            "fwiou": (rec["segmentation"] or {}).get("fwiou"),
            "cut_within_10px": full["cut_within_tol"], "cut_found": full["cut_found"],
            "cut_median_px": full["cut_median_px"], "cut_median_mm_3d": rec["cut_median_mm_3d"],
            "clusters_scored": rec["clusters_scored"]}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("weights")
    ap.add_argument("branch_weights")
    ap.add_argument("--data", default="datasets/lychee-s7")
    ap.add_argument("--train-run", default="runs/train/scm-s0-ft")
    ap.add_argument("--seg-run", default="runs/segment/branch-s0")
    ap.add_argument("--out", default=str(ROOT / "docs" / "model-card-scm.md"))
    ap.add_argument("--json", default=str(ROOT / "docs" / "results" / "scm-model.json"))
    ap.add_argument("--command-file", default=str(ROOT / "docs" / "scm-model-command.txt"))
    args = ap.parse_args()

    from pickpoint.eval import weight_size_mb
    from pickpoint.eval.efficiency import complexity, machine_description
    from pickpoint.eval.seed003_framework import framework_table, run_framework
    from pickpoint.models import PickpointYOLO
    from pickpoint.models.segmentation import load_segmenter

    rows, tables = [], {}
    for (name, opts, branch), folder in zip(VARIANTS, ("shipped", "paper-scan", "true-masks"),
                                            strict=True):  # fmt: skip
        t0 = time.perf_counter()
        out = ROOT / "docs" / "results" / "scm-heldout" / folder
        rec = run_framework(args.data, args.weights, branch or args.branch_weights, out,
                            options=opts)  # fmt: skip
        ms = (time.perf_counter() - t0) / max(rec["frames"], 1) * 1e3
        rows.append({"variant": name, "options": opts, **_flat(rec), "ms_per_frame": ms})
        tables[name] = framework_table(rec)
        print(name, rows[-1], flush=True)
    det = PickpointYOLO(args.weights)
    seg = load_segmenter(args.branch_weights, num_classes=2)
    cx = complexity(det, 640)
    d = rows[0]
    met = {k: d[k] is not None and d[k] >= v for k, v in BARS.items()}
    record = {"weights": Path(args.weights).name, "branch_weights": Path(args.branch_weights).name,
              "size_mb": round(weight_size_mb(args.weights), 2),
              "branch_size_mb": round(weight_size_mb(args.branch_weights), 2),
              "data": Path(args.data).name, "frames": rec["frames"],
              "operating_point": det.model.yaml.get("method_options", {}),
              "segmenter": {"variant": seg.variant, "imgsz": seg.imgsz},
              "bars": BARS, "bars_met": met, "rows": rows, "params_m": cx.params_m,
              "gflops_640": cx.gflops, "machine": machine_description()}  # fmt: skip
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(record, indent=1))
    _write_card(args, record, tables[VARIANTS[0][0]], last_epoch(Path(args.train_run)),
                last_epoch(Path(args.seg_run)))  # fmt: skip
    print(f"wrote {args.out} and {args.json}")


def _fmt(v, nd=3) -> str:
    return "n/a" if v is None else f"{v:.{nd}f}"


def _write_card(args, rec, table, last, seg_last) -> None:
    d = rec["rows"][0]
    cmd = Path(args.command_file).read_text().strip() if Path(args.command_file).is_file() else ""
    verdict = ", ".join(f"{k} {'met' if v else 'NOT met'}" for k, v in rec["bars_met"].items())
    rows = "\n".join(
        f"| {r['variant']} | {_fmt(r['precision'])} | {_fmt(r['recall'])} | {_fmt(r['ari'])} | "
        f"{_fmt(r['miou'])} | {_fmt(r['cut_within_10px'])} | {_fmt(r['cut_median_px'], 1)} | "
        f"{_fmt(r['cut_median_mm_3d'], 1)} | {r['ms_per_frame']:.0f} |"
        for r in rec["rows"])  # fmt: skip
    det_line = seg_line = ""
    if last:
        det_line = (f"Detector, last epoch (Ultralytics' validation on the 40 val frames): P "
                    f"{float(last.get('metrics/precision(B)', 'nan')):.3f}, R "
                    f"{float(last.get('metrics/recall(B)', 'nan')):.3f}, mAP50 "
                    f"{float(last.get('metrics/mAP50(B)', 'nan')):.3f}, mAP50-95 "
                    f"{float(last.get('metrics/mAP50-95(B)', 'nan')):.3f}; "
                    f"{float(last.get('time', 'nan')) / 60:.0f} min for {last.get('epoch', '?')} "
                    "epochs of the second stage on this CPU (the first: about 45 min for 20), shared "
                    "with the segmenter's training.")  # fmt: skip
    if seg_last:
        seg_line = (f"Branch segmenter, last epoch (val): mIoU {float(seg_last['val_miou']):.3f}, "
                    f"fwIoU {float(seg_last['val_fwiou']):.3f}, branch IoU "
                    f"{float(seg_last['iou_branch']):.3f}.")  # fmt: skip
    op = rec["operating_point"]
    truth = next((r for r in rec["rows"] if r["variant"].startswith("true branch")), None)
    gap = ("- Fruit recall: the F1-best threshold of the calibration seed trades recall for "
           "precision; a longer schedule (the detector's mAP50 still rose in its last epochs) is "
           "the known lever.\n- ARI: 3D MeanShift at the calibrated bandwidth; frames with "
           "touching clusters are the misses (Table 6 in `results/scm-grouping/`).")
    if truth is not None:
        gap += (f"\n- The cut point: with the generator's branch masks the same detections, "
                f"groups and scan put {truth['cut_within_10px']:.0%} of the cuts within 10 px "
                f"(median {truth['cut_median_px']:.1f} px, {truth['cut_median_mm_3d']:.1f} mm in "
                f"3D), with the shipped segmenter {d['cut_within_10px']:.0%}. The segmenter's "
                "mIoU is carried by the thick main branches; it misses most of the 2-5 px "
                "fruit-bearing branches and sub-branches that the scan climbs - seed 003's own "
                "failure case (§3.4) and the reason for its ResDense-Focal backbone. What would "
                "reach the bar: a segmenter that resolves thin branches (longer training, the "
                "ResDense backbone, crops sampled around forks, a thin-structure loss), then the "
                "remaining third of misses with true masks: forks hidden behind fruit or leaves and "
                "clusters merged or split by the grouping.")

    text = f"""# Model card: `yolo-scm-synth` + `scm-branch-synth` (seed 003, lychee clusters)

Two networks trained from scratch by this project on synthetic lychee canopies
(`pickpoint synth --task lychee`, docs/data.md), used together by the `scm` method
(docs/seed003.md):

- `yolo-scm-synth.pt`: YOLO-SCM (seed 003 §3.1: YOLO11s + SimAM + CMUNeXt, MPDIoU box loss), one
  class `lychee`; {rec["params_m"]:.2f} M parameters, {rec["gflops_640"]:.1f} GFLOPs at 640 px
  (fused), {rec["size_mb"]} MB.
- `scm-branch-synth.pt`: DeepLab v3+ `{rec["segmenter"]["variant"]}` (seed 003 §3.3, Table 7's
  ResNet-Focal row, ResNet-18 encoder, focal loss, SGD with the poly schedule of Formula 16),
  background / branch, run at {rec["segmenter"]["imgsz"]} px; {rec["branch_size_mb"]} MB.

A demonstration pair: they have never seen a real orchard. Train on your own photos for a robot.

## Data and training

```
{cmd}
```
Training set: generator seed 0, 400 frames at 640x480 (320 train / 40 val / 40 test). The
detector trains at 320 px (fruits are 17-56 px across at 640, median 29 px), from scratch with
Ultralytics' SGD recipe for 20 epochs (batch 8, `nbs=8`), then 6 more from the best weights at
lr0 0.002 without warm-up (mosaic off for the last 3); the segmenter (12 epochs, batch 8) on
320 px crops at full resolution (thin branches keep their 2-5 px width) and runs on whole frames.
Operating point (`scripts/scm_operating_point.py` on 40 frames of seed 3, grid in
`results/scm-operating-point.json`), stored in the detector's weights: `{json.dumps(op)}`.
Machine: {rec["machine"]}. `make scm-model` runs all of it.

{det_line}
{seg_line}

## Held-out results (generator seed 7, {rec["frames"]} frames, the whole pipeline)

Bars: fruit precision ≥ 0.9 and recall ≥ 0.9, MeanShift ARI ≥ 0.85 (the seed reports 0.768 on
its photos), branch mIoU ≥ 0.8 (seed: 0.797), the cut point within 10 px of the true cut for
≥ 90 % of clusters whose branch is visible (seed: 4.2 px mean variation). **Shipped settings:
{verdict}.**

| settings | fruit P | fruit R | ARI | branch mIoU | cut within 10 px | cut median (px) | cut median 3D (mm) | ms / frame |
|---|---|---|---|---|---|---|---|---|
{rows}

The last row replaces the segmenter by the generator's own branch masks: what the picking point
reaches when the branches are segmented perfectly, i.e. what the segmentation costs.

The framework ablation of seed 003 Table 10 on the same frames (shipped settings):

{table}

How it is scored (`pickpoint.eval.seed003_framework`): fruit targets match labelled fruits
one-to-one at IoU ≥ 0.5; ARI over the matched fruits of each frame; a cluster with a visible
branch is scored against the predicted cluster most of its matched fruits fell into (none: a
miss); the cut error is the pixel distance to the fork of the fruit-bearing branch (the true cut),
and in 3D against its camera-frame position. {d["clusters_scored"]} clusters were scored.

## What the bars need

{gap}

## Limits

- Synthetic only: spheres with a speckled skin for fruit, tubes for branches, our renderer's
  light (the canopy shadow is painted on the colour image, docs/data.md).
- The cut point needs the branch to be seen between the fork and the cluster; a fork hidden behind
  fruit or a leaf is the seed's own failure case (§3.4) and ours.
"""
    Path(args.out).write_text(text)


if __name__ == "__main__":
    main()
