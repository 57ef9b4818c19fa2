# ruff: noqa: E501  (the model card is a Markdown template with long table rows)
"""Score the shipped seed 001 model on held-out scenes and write docs/model-card-tmppd.md.

    python scripts/tmppd_model_card.py src/pickpoint/weights/yolo-tmppd-synth.pt \\
        --heldout-seed 7 --frames 100 --train-run runs/train/tmppd-s0

The whole pipeline (``HarvestPerception``, method ``tmppd`` with the operating point stored in
the weights) on large-tomato frames of generator seed 7 - neither the training seed 0 nor the
calibration seed 3 of the operating point - scored against the generator's exact ground truth
(:mod:`pickpoint.eval.tomato_scoring`), for the default settings and a few alternatives.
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
    ("default", {}),
    ("no merging of ripeness duplicates", {"ripeness_iou": 1.0}),
    ("grasp points at the full bounded length (inset 1.0)", {"inset": 1.0}),
)
#: The bars of the shipped model (pickable precision / recall, immature count error per frame,
#: median cut-point error in px at 640 and in mm, share of grasp points inside the fruit).
BARS = {"precision": 0.9, "recall": 0.9, "immature_count_error_mean": 0.10,
        "median_cut_error_px_640": 10.0, "median_cut_error_mm": 10.0, "grasp_inside_mask": 1.0}  # fmt: skip
HIGHER_IS_BETTER = ("precision", "recall", "grasp_inside_mask")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("weights")
    ap.add_argument("--heldout-seed", type=int, default=7)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--train-run", default="runs/train/tmppd-s0-ft")
    ap.add_argument("--out", default=str(ROOT / "docs" / "model-card-tmppd.md"))
    ap.add_argument("--json", default=str(ROOT / "docs" / "results" / "tmppd-model.json"))
    ap.add_argument("--command-file", default=str(ROOT / "docs" / "tmppd-model-command.txt"))
    args = ap.parse_args()

    import numpy as np

    from pickpoint.data.synth import SceneGenerator, SynthParams
    from pickpoint.data.synth.tomato_scene import TOMATO_PARAMS, generate_tomato_scene
    from pickpoint.eval import weight_size_mb
    from pickpoint.eval.efficiency import complexity, machine_description
    from pickpoint.eval.seed001 import HIST_LABELS, PickingPointErrors
    from pickpoint.eval.tomato_scoring import score_tomato_results
    from pickpoint.pipeline import HarvestPerception, PerceptionConfig
    from pickpoint.pipeline.methods.tmppd import WORKING_DISTANCE_MM

    near, far = WORKING_DISTANCE_MM  # seed 001 §2.1, the range the generator labels

    weights = Path(args.weights)
    params = SynthParams().replace(**TOMATO_PARAMS)
    gen = SceneGenerator(params, args.heldout_seed, generate_tomato_scene)
    synth = [gen.frame(i) for i in range(args.frames)]
    frames = [s.rgbd_frame() for s in synth]
    rows = []
    for name, opts in VARIANTS:
        perceive = HarvestPerception(
            str(weights),
            config=PerceptionConfig(method="tmppd", near_mm=near, far_mm=far,
                                    method_options=opts or None),
        )  # fmt: skip
        perceive(frames[0])  # warm-up
        t0 = time.perf_counter()
        results = [perceive(f) for f in frames]
        wall = (time.perf_counter() - t0) / len(frames) * 1e3
        s = score_tomato_results(results, synth, params)
        d = s.to_dict()
        # seed 001 Fig. 12 bins (px at 640); '-': a visible pedicel without a predicted cut point
        errors = PickingPointErrors(np.asarray(s.cut_err_px), s.cut_labelled - len(s.cut_err_px))
        hist = dict(zip(HIST_LABELS, errors.histogram().tolist(), strict=True))
        rows.append({"variant": name, "options": opts, **d, "cut_error_histogram_640": hist,
                     "ms_per_frame": round(wall, 1),
                     "model_ms": round(statistics.median(r.timings_ms["model"] for r in results), 1)})  # fmt: skip
        print(name, {k: d[k] for k in BARS}, f"{wall:.0f} ms/frame", flush=True)
        if not opts:
            default_opts = perceive.method.options
            model = perceive.model
    cx = complexity(model, 640)
    default = rows[0]
    met = {k: (default[k] is not None and (default[k] >= v if k in HIGHER_IS_BETTER else default[k] <= v))
           for k, v in BARS.items()}  # fmt: skip
    record = {"weights": weights.name, "size_mb": round(weight_size_mb(weights), 2),
              "heldout_seed": args.heldout_seed, "frames": args.frames,
              "operating_point": {"min_conf": default_opts.min_conf},
              "bars": BARS, "bars_met": met, "rows": rows,
              "params_m": cx.params_m, "gflops_640": cx.gflops, "machine": machine_description()}  # fmt: skip
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(record, indent=1))
    _write_card(args, record, last_epoch(Path(args.train_run)))
    print(f"wrote {args.out} and {args.json}")


def _fmt(v, nd=3) -> str:
    return "n/a" if v is None else f"{v:.{nd}f}"


def _write_card(args, rec, last) -> None:
    d = rec["rows"][0]
    cmd = Path(args.command_file).read_text().strip() if Path(args.command_file).is_file() else ""
    verdict = ", ".join(f"{k} {'met' if v else 'NOT met'}" for k, v in rec["bars_met"].items())
    table = "\n".join(
        f"| {r['variant']} | {r['precision']:.3f} | {r['recall']:.3f} | {r['f1']:.3f} | "
        f"{_fmt(r['immature_count_error_mean'])} | {r['median_cut_error_px_640']:.1f} | "
        f"{r['median_cut_error_mm']:.1f} | {r['pck10_px_640']:.2f} | {r['within_40px_640']:.2f} | "
        f"{r['cut_found']} / {r['cut_labelled']} | {r['grasp_inside_mask']:.3f} | {r['grasp_inside_fruit']:.3f} | {r['ms_per_frame']:.0f} |"
        for r in rec["rows"])  # fmt: skip
    hist = d["cut_error_histogram_640"]
    hist_head = " | ".join(hist)
    hist_row = " | ".join(str(v) for v in hist.values())
    last_line = ""
    if last:
        last_line = (f"Last epoch (Ultralytics' own validation on the 50 val frames, all four classes): "
                     f"box P {float(last.get('metrics/precision(B)', 'nan')):.3f}, R {float(last.get('metrics/recall(B)', 'nan')):.3f}, "
                     f"mAP50 {float(last.get('metrics/mAP50(B)', 'nan')):.3f}; pose mAP50 {float(last.get('metrics/mAP50(P)', 'nan')):.3f}, "
                     f"mAP50-95 {float(last.get('metrics/mAP50-95(P)', 'nan')):.3f}. "
                     f"Training wall time of the last stage: {float(last.get('time', 'nan')) / 60:.0f} min for {last.get('epoch', '?')} epochs on this CPU (the first stage: 92 min for 30 epochs; other jobs shared the CPU).")  # fmt: skip
    text = f"""# Model card: `yolo-tmppd-synth` (seed 001, large tomatoes)

YOLO-TMPPD (seed 001 §2.5: YOLOv8s-pose with DWConv down-sampling, CARAFE up-sampling and CBAM;
RGB input; 4 classes and 4 keypoints, seed 001 §2.2) trained from scratch on pickpoint's
synthetic large-tomato scenes (`pickpoint synth --task tomato`). A demonstration model: it has
never seen a real greenhouse. Train on your own data for a robot (`docs/seed001.md`).

## Data and training

- Training set: `pickpoint synth --task tomato --out datasets/tomato-s0 --n 500 --seed 0
  --size 640x480` (400 train / 50 val / 50 test frames; 2200 labelled pickable and 1811 immature
  tomatoes, 1060 stem boxes).
- Recipe: seed 001 §3.1.2 (SGD, lr0 0.01, weight decay 0.005, warm-up momentum 0.8, NMS IoU
  0.3, from scratch) at a CPU budget: 30 epochs instead of 300, 320 px instead of 640, batch 8
  with `nbs=8` (one optimizer step per batch); then 10 more epochs from the best weights at
  lr0 0.002 without warm-up (mosaic off for the last 5).
- Operating point: the detection threshold with the best pickable-tomato F1 on 40 frames of
  generator seed 3 (`scripts/tmppd_operating_point.py`, grid in
  `results/tmppd-operating-point.json`), stored in the weights: min_conf {rec["operating_point"]["min_conf"]}.
- Held-out evaluation: generator seed {rec["heldout_seed"]}, {rec["frames"]} frames, generated by this script.

```
{cmd}
```
Machine: {rec["machine"]}. `make tmppd-model` runs all of it.

{last_line}

Weights: {rec["size_mb"]} MB; {rec["params_m"]:.3f} M parameters, {rec["gflops_640"]:.1f} GFLOPs at 640 px (fused).

## Held-out results (the whole pipeline, tomatoes 0.2-1.0 m away)

Bars: pickable precision ≥ 0.9, recall ≥ 0.9, immature count error ≤ 10 % per frame on average,
median cut-point (p1) error ≤ 10 px at 640 px and ≤ 10 mm in 3D, every grasp point inside its
fruit. **Default settings: {verdict}** (precision {d["precision"]:.3f}, recall {d["recall"]:.3f}
over {d["pickable_targets"]} pickable tomatoes; immature {d["immature_counted"]} counted vs
{d["immature_true"]} true, mean per-frame error {_fmt(d["immature_count_error_mean"])}; cut point
median {d["median_cut_error_px_640"]:.1f} px / {d["median_cut_error_mm"]:.1f} mm over {d["cut_found"]} of
{d["cut_labelled"]} visible pedicels; {d["grasp_inside_mask"]:.1%} of {d["grasp_points"]} grasp points inside the fruit's
visible mask, {d["grasp_inside_fruit"]:.1%} on its whole silhouette, hidden parts included).

| settings | precision | recall | F1 | immature count error | cut err median (px @640) | cut err median (mm) | PCK@10 px | within 40 px | cut found / visible | grasp in visible mask | grasp on fruit silhouette | ms / frame |
|---|---|---|---|---|---|---|---|---|---|---|---|---|
{table}

Cut-point error histogram of the default settings (seed 001 Fig. 12 bins, px at 640; "-" =
matched tomato with a visible pedicel but no predicted cut point):

| {hist_head} |
|{"---|" * len(hist)}
| {hist_row} |

How it is scored (`pickpoint.eval.tomato_scoring`): a `tomato` target matches a labelled
pickable tomato one-to-one at IoU ≥ 0.5; the cut point is scored for matched tomatoes whose
pedicel point is visible in the ground truth; the immature count is the frame's
`counts["immature"]` (targets inside the working distance) against the labelled immature
tomatoes; a grasp point is inside the visible mask when its pixel shows that tomato (fruit or
calyx), and on the silhouette when its viewing ray meets the fruit's sphere (a point on a leaf in
front of the fruit is on the silhouette but not in the visible mask). The bar is judged on the
visible mask, the stricter reading.

## Limits

- Synthetic only: spheres for fruit, a procedural pedicel with a knuckle, our renderer's light.
  Real tomatoes are oblate and ribbed, real pedicels bend and carry sepals of many shapes.
- Trained at 320 px on 640x480 frames: pixel errors are given at 640 px.
- Ripeness is two-way (pickable / immature), as seed 001's classes; the generator's four stages
  are in the ground truth for anyone who wants to train finer classes.
"""
    Path(args.out).write_text(text)


if __name__ == "__main__":
    main()
