# ruff: noqa: E501  (the model card is a Markdown template with long table rows)
"""Score the shipped default model on a held-out synthetic set and write docs/model-card.md.

    python scripts/model_card.py src/pickpoint/weights/starbl-yolo-synth.pt \\
        --heldout-seed 1 --frames 100 --train-run runs/train/default-s0

Two views of the same held-out frames (generator seed 1, never seen in training):
1. the whole pipeline (``HarvestPerception``) against the generator's exact ground truth:
   pickable-bunch precision / recall (IoU >= 0.5, conf 0.25), picking-point error in px and the
   3D error in mm of the pipeline's own back-projected point;
2. pickpoint's COCO metrics of the model on the 4-channel images (seed 000 Table 1 columns).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from _training_runs import training_record  # scripts/_training_runs.py

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("weights")
    ap.add_argument("--heldout-seed", type=int, default=1)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--train-run", default="runs/train/default-s0")
    ap.add_argument("--out", default=str(ROOT / "docs" / "model-card.md"))
    ap.add_argument("--json", default=str(ROOT / "docs" / "results" / "default-model.json"))
    ap.add_argument("--trust-checkpoint", action="store_true",
                    help="load WEIGHTS with full trust (code in it runs; docs/trust.md)")  # fmt: skip
    args = ap.parse_args()
    if args.trust_checkpoint:
        import os

        os.environ["PICKPOINT_TRUST_CHECKPOINTS"] = "1"

    from pickpoint.data.synth import SceneGenerator
    from pickpoint.eval import weight_size_mb
    from pickpoint.eval.efficiency import machine_description
    from pickpoint.eval.experiments import table_metrics
    from pickpoint.eval.instances import Instances
    from pickpoint.models import PickpointYOLO
    from pickpoint.pipeline import HarvestPerception, PerceptionConfig
    from pickpoint.pipeline.evaluate import pickable_intervals, score_results, synth_ground_truth
    from pickpoint.rgbd import fuse_rgbd, to_network_order

    weights = Path(args.weights)
    gen = SceneGenerator(seed=args.heldout_seed)
    perceive = HarvestPerception(str(weights))
    look = perceive.method.second_look if perceive.method.name == "starbl" else None
    # the detector alone (no second look), at PerceptionConfig.conf, for comparison
    alone = HarvestPerception(
        str(weights), config=PerceptionConfig(method_options={"second_look": False})
    ) if look is not None else None  # fmt: skip
    results, gts, preds_all, results_alone = [], [], [], []
    t0 = time.perf_counter()
    for i in range(args.frames):
        synth = gen.frame(i)
        frame = synth.rgbd_frame()
        results.append(perceive(frame))
        if alone is not None:
            results_alone.append(alone(frame))
        gts.append(synth_ground_truth(synth))
        res = perceive.model.predict(to_network_order(fuse_rgbd(frame)), imgsz=perceive.imgsz,
                                     conf=0.001, verbose=False)[0]  # fmt: skip
        preds_all.append(Instances.from_ultralytics(res))
    elapsed = time.perf_counter() - t0
    score = score_results(results, gts)
    table, _ = table_metrics(preds_all, gts, PickpointYOLO(str(weights)))
    n_gt = sum(int((g.classes == 0).sum()) for g in gts)
    n_vis = sum(int(g.keypoint_visible[:, 0].sum()) for g in gts)

    def pck10(sc) -> float:  # share of the labelled visible picking points found within 10 px
        return float((sc.error_px <= 10).sum() / max(n_vis, 1))

    score_alone = score_results(results_alone, gts) if alone is not None else None
    ci = pickable_intervals(results, gts)  # 95 %, frames resampled
    m = {
        "heldout_seed": args.heldout_seed,
        "frames": args.frames,
        "pickable_gt": n_gt,
        "pickable_precision": score.pickable_precision,
        "pickable_recall": score.pickable_recall,
        "pickable_precision_ci95": ci["precision"],
        "pickable_recall_ci95": ci["recall"],
        "all_precision": score.precision,
        "all_recall": score.recall,
        "median_px": score.median_px,
        "median_mm": score.median_mm,
        "pipeline_pck10": pck10(score),
        "second_look": None
        if look is None
        else {
            "min_score": look.min_score,
            "decision": look.decision,
            "trained_on": look.trained_on,
            "window": look.window,
        },
        "detector_alone": None
        if score_alone is None
        else {
            "conf": PerceptionConfig().conf,
            "pickable_precision": score_alone.pickable_precision,
            "pickable_recall": score_alone.pickable_recall,
            "median_px": score_alone.median_px,
            "median_mm": score_alone.median_mm,
            "pck10": pck10(score_alone),
        },
        "p90_mm": float(np.percentile(score.error_mm, 90)) if score.error_mm.size else None,
        "points_3d": int(score.error_mm.size),
        **table,
        "weights_mb": weight_size_mb(weights),
        "imgsz": perceive.imgsz,
        "seconds_per_frame": elapsed / args.frames,
    }
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(m, indent=2))

    run = ROOT / args.train_run
    train_args, last = training_record(run, weights)
    cpu = machine_description()
    training = f"""Machine: {cpu}, CPU only (no GPU was available to this project). Ultralytics training
arguments (from the run's `args.yaml`):

<details><summary>args.yaml</summary>

```yaml
{train_args.strip()}
```
</details>

Last epoch of the last detector stage (Ultralytics' own validation on that stage's val frames): box mAP50
{last.get("metrics/mAP50(B)", "n/a")}, pose mAP50 {last.get("metrics/mAP50(P)", "n/a")}."""
    old_card = Path(args.out).read_text() if Path(args.out).is_file() else ""
    if not (run / "args.yaml").is_file() and "<details><summary>args.yaml" in old_card:
        # The training run is not on this machine: keep the card's record of it (machine,
        # arguments, last epoch) and regenerate only the evaluation below.
        start = old_card.index("Machine: ")
        end = old_card.index("## Held-out results")
        training = old_card[start:end].strip()
    bar_ok = (score.pickable_precision >= 0.9 and score.pickable_recall >= 0.9
              and score.median_mm <= 10)  # fmt: skip
    if look is None:
        op_text = f"conf {PerceptionConfig().conf}"
        alone_text = ""
    else:
        what = {
            "classify": "decides class and score and moves the point",
            "points": "moves the picking point (class and score stay the detector's)",
            "merge": "merges the candidates of one bunch into one target (summed class scores, "
            "its own class) and moves the point",
        }[look.decision]
        op_text = (
            f"detector candidates at score >= 0.05, then the second look (docs/second-look.md), "
            f"which {what}, threshold {look.min_score:g} chosen with it"
            + (
                "; the detector reads each frame and its mirror, fused"
                if look.tta == "flip"
                else ""
            )  # fmt: skip
        )
        a = m["detector_alone"]
        alone_text = f"""
The same frames with the detector alone (`method_options: {{second_look: false}}`, conf
{a["conf"]}): pickable precision {a["pickable_precision"]:.3f}, recall {a["pickable_recall"]:.3f},
median {a["median_px"]:.2f} px / {a["median_mm"]:.2f} mm, PCK@10 {a["pck10"]:.3f}.

### Second look

A {look.window}x{look.window} px crop of the full-resolution input around each candidate's point,
read by a 0.28 M-parameter network stored in the checkpoint (docs/second-look.md). Trained on
{look.trained_on}; operating point: decision `{look.decision}`,
threshold {look.min_score:g}, frames read `{look.tta}` (`flip`: each frame and its mirror,
docs/second-look.md "Flip views"), chosen on the data set's val split, never on seed
{args.heldout_seed}.
"""
    card = f"""# Model card: `starbl-yolo-synth` (the shipped default)

StarBL-YOLO (seed 000: 4-channel RGB-D YOLOv8n-pose, C2f-Star, coordinate attention, L1
keypoint loss) trained from scratch on pickpoint's synthetic cherry-tomato scenes, with a
second look (beyond the paper, docs/second-look.md) that re-reads each candidate at full
resolution and moves its picking point. It is a
demonstration model: it has never seen a real greenhouse. Train on your own data for a robot.

## Data
- Generator `pickpoint.data.synth`, default `SynthParams` (640x480, focal 0.96 x width,
  nearest row 0.42-0.78 m, occlusion rate 0.35; full list in the dataset's `synth.yaml`).
- Training set: `pickpoint synth --out datasets/synth-s0 --n 700 --seed 0 --size 640x480
  --split 8:1:1` (560 train / 70 val / 70 test frames; 1290 pickable and 1263 non-pickable
  labelled bunches), for the first three detector stages (256 px).
- Stage 4 (320 px): `pickpoint synth --out datasets/synth-s20 --n 2000 --seed 20 --size 640x480
  --split 8:1:1` (1600 train / 200 val / 200 test frames).
- Second look (docs/second-look.md): its own sets, generator seeds 12 (1500 frames, split
  8:1:1), 13 (2000) and 14 (600); trained on seed 12's 1200 train frames and all of seed 13
  (3200), its decision and threshold chosen on seed 12's 150 val frames and all of seed 14
  (750; `datasets/second-look.yaml`, written by `make default-model`).
- Held-out evaluation: generator seed {args.heldout_seed}, {args.frames} frames, generated on the
  fly by this script (never written to the training folders).

## Training
```
{(ROOT / "docs" / "default-model-command.txt").read_text().strip() if (ROOT / "docs" / "default-model-command.txt").is_file() else "make default-model"}
```
{training}

## Held-out results (seed {args.heldout_seed}, {args.frames} frames, {n_gt} pickable bunches)

Whole pipeline as shipped (`HarvestPerception("default")`: {op_text}; IoU >= 0.5 matching;
depth: 10th percentile in a 9x9 window at the point; in brackets the 95 % bootstrap interval over
the frames, `pickpoint.pipeline.evaluate.pickable_intervals`):

| metric | value | target |
|---|---|---|
| pickable precision | {score.pickable_precision:.3f} ({ci["precision"][0]:.3f}-{ci["precision"][1]:.3f}) | >= 0.9 |
| pickable recall | {score.pickable_recall:.3f} ({ci["recall"][0]:.3f}-{ci["recall"][1]:.3f}) | >= 0.9 |
| picking point, median error | {score.median_px:.2f} px | |
| picking point 3D, median error | {score.median_mm:.2f} mm (90th pct {m["p90_mm"] or float("nan"):.1f} mm, {score.error_mm.size} points) | <= 10 mm |
| PCK@10 px (labelled visible picking points found within 10 px) | {m["pipeline_pck10"]:.3f} | reported |
| all classes precision / recall | {score.precision:.3f} / {score.recall:.3f} | |

Bars met: **{"yes" if bar_ok else "no"}**.
{alone_text}
COCO-protocol metrics of the detector on the same frames (without the second look; seed 000
Table 1 columns; PP-mAP with
Ultralytics' sigma 1 for comparability with the paper, see docs/decisions.md):

| P-mAP50 | P-mAP50-95 | NP-mAP50 | NP-mAP50-95 | PP-mAP50 | PP-mAP50-95 | RMSE px | R² | within 40 px |
|---|---|---|---|---|---|---|---|---|
| {m["p_map50"]:.3f} | {m["p_map50_95"]:.3f} | {m["np_map50"]:.3f} | {m["np_map50_95"]:.3f} | {m["pp_map50"]:.3f} | {m["pp_map50_95"]:.3f} | {m["rmse_px"]:.2f} | {m["r2"]:.4f} | {m["within_40px"]:.3f} |

Strict picking-point measures (sigma 1 scores 0.2-0.4 PP-mAP even for a model that detects
nothing): OKS-AP with keypoint sigma {m["strict_sigma"]:g}, and PCK = share of the labelled
pickable picking points matched (IoU >= 0.5, conf >= 0.25) within k px:

| PP-AP50 σ={m["strict_sigma"]:g} | PP-AP50-95 σ={m["strict_sigma"]:g} | PCK@5 | PCK@10 | PCK@20 |
|---|---|---|---|---|
| {m["pp_strict_map50"]:.3f} | {m["pp_strict_map50_95"]:.3f} | {m["pck5"]:.3f} | {m["pck10"]:.3f} | {m["pck20"]:.3f} |

Size: {m["params_m"]:.3f} M parameters (fused), {m["gflops"]:.1f} GFLOPs at 640 px, weight file
{m["weights_mb"]:.2f} MB; inference at {perceive.imgsz} px.

Reproduce these numbers: `python scripts/model_card.py {weights.relative_to(ROOT) if weights.is_relative_to(ROOT) else weights}`
(also writes `docs/results/default-model.json`).
"""
    notes = ROOT / "docs" / "model-card-notes.md"
    if notes.is_file():  # hand-written caveats, kept beside the generated numbers
        card += "\n" + notes.read_text()
    Path(args.out).write_text(card)
    print(json.dumps(m, indent=2))


if __name__ == "__main__":
    import sys

    from pickpoint.errors import PickpointError

    try:
        main()
    except PickpointError as exc:  # one line, as the CLI prints it
        print(f"model_card.py: error: {exc}", file=sys.stderr)
        sys.exit(2)
