# ruff: noqa: E501  (the model card is a Markdown template with long table rows)
"""Score the shipped seed 002 model on held-out scenes and write docs/model-card-ctd.md.

    python scripts/ctd_model_card.py src/pickpoint/weights/yolov7-tiny-ctd-synth.pt \\
        --heldout-seed 7 --frames 100 --train-run runs/detect/runs/train/ctd-s0

The whole pipeline (``HarvestPerception``, method ``ctd`` with the operating point stored in
the weights) on frames of generator seed 7 - neither the training seed 0 nor the calibration
seed 3 of the operating point - scored on fully exposed ripe fruit within the working distance
against the generator's exact ground truth (:mod:`pickpoint.eval.fruit_scoring`), for the
default settings and for the alternatives of each step (input mode, Classness, NMS, geometry).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from _training_runs import last_epoch  # scripts/_training_runs.py

ROOT = Path(__file__).resolve().parents[1]

VARIANTS = (
    ("default (patch, Classness replace, CWD-NMS, sphere)", {}),
    ("full frame", {"input_mode": "full"}),
    ("patches at native resolution", {"patch_scale": 1.0}),
    ("Classness x network score", {"classness": "multiply", "min_score": 0.25}),
    ("no Classness, regular NMS", {"classness": "off", "nms": "regular", "min_score": 0.25}),
    ("geometry: cone", {"geometry": "cone"}),
    ("geometry: box", {"geometry": "box"}),
)

BARS = {"precision": 0.9, "recall": 0.9, "median_diameter_error_mm": 2.0,
        "median_centre_error_mm": 5.0}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("weights")
    ap.add_argument("--heldout-seed", type=int, default=7)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--train-run", default="runs/detect/runs/train/ctd-s0")
    ap.add_argument("--out", default=str(ROOT / "docs" / "model-card-ctd.md"))
    ap.add_argument("--json", default=str(ROOT / "docs" / "results" / "ctd-model.json"))
    ap.add_argument("--command-file", default=str(ROOT / "docs" / "ctd-model-command.txt"))
    args = ap.parse_args()

    from pickpoint.data.synth import SceneGenerator
    from pickpoint.eval import weight_size_mb
    from pickpoint.eval.efficiency import complexity, machine_description
    from pickpoint.eval.fruit_scoring import score_fruit_results
    from pickpoint.pipeline import HarvestPerception, PerceptionConfig

    weights = Path(args.weights)
    gen = SceneGenerator(seed=args.heldout_seed)
    synth = [gen.frame(i) for i in range(args.frames)]
    frames = [s.rgbd_frame() for s in synth]
    rows = []
    for name, opts in VARIANTS:
        perceive = HarvestPerception(
            str(weights), config=PerceptionConfig(method="ctd", method_options=opts or None)
        )
        perceive(frames[0])  # warm-up
        t0 = time.perf_counter()
        results = [perceive(f) for f in frames]
        wall = (time.perf_counter() - t0) / len(frames) * 1e3
        s = score_fruit_results(results, synth).to_dict()
        exposed_ok = _exposure_agreement(results, synth)
        rows.append({"variant": name, "options": opts, **s, "ms_per_frame": round(wall, 1),
                     "model_ms": round(statistics.median(r.timings_ms["model"] for r in results), 1),
                     **exposed_ok})  # fmt: skip
        print(
            name,
            {
                k: rows[-1][k]
                for k in (
                    "precision",
                    "recall",
                    "median_diameter_error_mm",
                    "median_centre_error_mm",
                    "ms_per_frame",
                )
            },
            flush=True,
        )
        if not opts:
            default_opts = perceive.method.options
            model = perceive.model
    cx = complexity(model, 640)
    default = rows[0]
    met = {
        k: (default[k] >= v if k in ("precision", "recall") else default[k] <= v)
        for k, v in BARS.items()
    }
    record = {"weights": weights.name, "size_mb": round(weight_size_mb(weights), 2),
              "heldout_seed": args.heldout_seed, "frames": args.frames,
              "operating_point": {"candidate_conf": default_opts.candidate_conf, "min_score": default_opts.min_score},
              "bars": BARS, "bars_met": met, "rows": rows,
              "params_m": cx.params_m, "gflops_640": cx.gflops, "machine": machine_description()}  # fmt: skip
    Path(args.json).write_text(json.dumps(record, indent=1))
    _write_card(args, record, last_epoch(Path(args.train_run)))
    print(f"wrote {args.out} and {args.json}")


def _exposure_agreement(results, synth) -> dict[str, float]:
    """How often the run-time "fully exposed" judgement agrees with the ground truth, over the
    predictions matched to a labelled ripe fruit (IoU >= 0.5)."""
    import numpy as np
    from scipy.optimize import linear_sum_assignment

    from pickpoint.data.fruit_task import fruit_targets
    from pickpoint.data.synth import SynthParams
    from pickpoint.eval.coco import box_iou

    tp = fp = fn = tn = 0
    for r, f in zip(results, synth, strict=True):
        lab = [t for t in fruit_targets(f, SynthParams()) if t.labelled]
        if not len(r) or not lab:
            continue
        ious = box_iou(np.asarray(r.xyxy, float), np.array([t.fruit.box_xyxy for t in lab], float))
        rows, cols = linear_sum_assignment(-ious)
        for i, j in zip(rows, cols, strict=True):
            if ious[i, j] < 0.5:
                continue
            said, true = bool(r.attributes["x_fully_exposed"][i]), lab[j].fully_exposed
            tp += said and true
            fp += said and not true
            fn += true and not said
            tn += not said and not true
    return {"exposed_precision": round(tp / max(tp + fp, 1), 3),
            "exposed_recall": round(tp / max(tp + fn, 1), 3)}  # fmt: skip


def _write_card(args, rec, last) -> None:
    d = rec["rows"][0]
    cmd = Path(args.command_file).read_text().strip() if Path(args.command_file).is_file() else ""
    verdict = ", ".join(f"{k} {'met' if v else 'NOT met'}" for k, v in rec["bars_met"].items())
    table = "\n".join(
        f"| {r['variant']} | {r['precision']:.3f} | {r['recall']:.3f} | {r['accuracy']:.3f} | "
        f"{r['median_diameter_error_mm']:.2f} | {r['p90_diameter_error_mm']:.2f} | "
        f"{r['median_centre_error_mm']:.2f} | {r['p90_centre_error_mm']:.2f} | "
        f"{r['exposed_precision']:.2f} / {r['exposed_recall']:.2f} | {r['ms_per_frame']:.0f} |"
        for r in rec["rows"])  # fmt: skip
    last_line = ""
    if last:
        last_line = (f"Last epoch (Ultralytics' own validation on the 50 val frames, all labelled ripe fruit): "
                     f"box P {float(last.get('metrics/precision(B)', 'nan')):.3f}, R {float(last.get('metrics/recall(B)', 'nan')):.3f}, "
                     f"mAP50 {float(last.get('metrics/mAP50(B)', 'nan')):.3f}, mAP50-95 {float(last.get('metrics/mAP50-95(B)', 'nan')):.3f}. "
                     f"Training wall time: {float(last.get('time', 'nan')) / 60:.0f} min for {last.get('epoch', '?')} epochs on this CPU (other jobs shared it).")  # fmt: skip
    text = f"""# Model card: `yolov7-tiny-ctd-synth` (seed 002, single ripe fruit)

YOLOv7-tiny-CTD (seed 002 §2.2.5: YOLOv7-tiny backbone and neck on Ultralytics' anchor-free
head, 4-channel `ctd` input = L, a, b and the normal-angle code inside the Lab/depth ROI) trained
from scratch on pickpoint's synthetic greenhouse scenes, labelled per ripe fruit
(`pickpoint synth --task fruit`). A demonstration model: it has never seen a real greenhouse.
Train on your own data for a robot (`docs/seed002.md`).

## Data and training

- Training set: `pickpoint synth --task fruit --encoding ctd --out datasets/fruit-s0 --n 500
  --seed 0 --size 640x480` (400 train / 50 val / 50 test frames, 7551 labelled ripe fruit, 4880
  of them fully exposed).
- Operating point: chosen for the best F1 on 40 frames of generator seed 3
  (`scripts/ctd_operating_point.py`, grid in `results/ctd-operating-point.json`) and stored in the
  weights: candidate_conf {rec["operating_point"]["candidate_conf"]}, min_score {rec["operating_point"]["min_score"]}.
- Held-out evaluation: generator seed {rec["heldout_seed"]}, {rec["frames"]} frames, generated by this script.

```
{cmd}
```
Machine: {rec["machine"]}. `make ctd-model` runs all of it.

{last_line}

Weights: {rec["size_mb"]} MB; {rec["params_m"]:.3f} M parameters, {rec["gflops_640"]:.1f} GFLOPs at 640 px (fused).

## Held-out results (the whole pipeline, fully exposed ripe fruit within 0.3-1.0 m)

Bars: precision ≥ 0.9, recall ≥ 0.9, median diameter error ≤ 2 mm, median 3D centre error ≤ 5 mm.
**Default settings: {verdict}** (precision {d["precision"]:.3f}, recall {d["recall"]:.3f}, diameter
{d["median_diameter_error_mm"]:.2f} mm, centre {d["median_centre_error_mm"]:.2f} mm over {d["tp"]} matched fruit;
{d["fp"]} false positives, {d["fn"]} missed, {d["ignored_detections"]} detections of partly hidden fruit ignored).

| settings | precision | recall | accuracy | diameter err median (mm) | p90 | centre err median (mm) | p90 | "fully exposed" P / R | ms / frame |
|---|---|---|---|---|---|---|---|---|---|
{table}

Accuracy = TP / (TP + FP + FN). "Fully exposed" P / R: how well the run-time judgement
(`exposure`, which decides what enters the harvest order) agrees with the ground truth over the
matched predictions. Rows other than the default change one setting (`--method-option`);
rows with Classness off or multiplied use min_score 0.25 because their scores live on another
scale (not calibrated: read their precision/recall with that in mind). Times are wall time per
frame on this CPU, the whole pipeline.

## Limits

- Synthetic scenes only; fruits are exact spheres (which flatters the sphere fit), the depth
  sensor model is pickpoint's (noise, holes, flying pixels), lighting is simulated.
- One class: ripeness is learned from colour only as red vs not red; unripe fruit are negatives.
- Trained at 320 px on whole 640x480 frames: small, far fruit near 1 m are the hardest (about 8
  px wide at the network's input).
"""
    Path(args.out).write_text(text)


if __name__ == "__main__":
    main()
