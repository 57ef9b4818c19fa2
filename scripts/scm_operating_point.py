"""Choose the seed 003 model's operating point on a calibration set and store it in the weights.

    python scripts/scm_operating_point.py runs/train/scm-s0/weights/best.pt \\
        --data datasets/lychee-s3 --out src/pickpoint/weights/yolo-scm-synth.pt

The calibration set is a lychee dataset of its own generator seed (``make scm-model`` writes
seed 3: neither the training seed 0 nor the held-out seed 7 of docs/model-card-scm.md). Two
choices, each on what it alone decides:

1. ``min_conf``: the detector runs once per frame at confidence 0.01 and its fruits are matched
   to the labelled ones (IoU >= 0.5) at each threshold of :data:`MIN_CONF`; the best fruit F1
   wins (seed 003 §3.1 reports P, R and F1).
2. the grouping: on the detections kept at that threshold, MeanShift over 2D bandwidths (pixels,
   for 640 px wide frames) and 3D bandwidths (metres) - seed 003 §3.2's sweep, extended -
   scored by ARI against the true clusters (:func:`pickpoint.eval.seed003_grouping.
   run_grouping_study`, source ``model``); the best mean ARI wins.

The choice is written into the checkpoint's model YAML as ``method_options`` (the ``scm``
method reads them as its defaults; ``PerceptionConfig.method_options`` still overrides them),
and the grid into ``--json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

MIN_CONF = (0.1, 0.2, 0.25, 0.3, 0.35, 0.4, 0.5, 0.6)
BANDWIDTHS_PX = (40, 50, 60, 70, 80, 90, 100)
BANDWIDTHS_M = (0.05, 0.06, 0.07, 0.08, 0.09, 0.10, 0.12)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("weights")
    ap.add_argument("--data", required=True, help="calibration lychee dataset (its test split)")
    ap.add_argument("--out", required=True, help="checkpoint to write (may equal WEIGHTS)")
    ap.add_argument("--json", default="docs/results/scm-operating-point.json")
    args = ap.parse_args()

    import numpy as np

    from pickpoint.eval.instances import Instances
    from pickpoint.eval.matching import match_instances
    from pickpoint.eval.seed003_framework import load_lychee_images
    from pickpoint.eval.seed003_grouping import labelled_fruits, run_grouping_study
    from pickpoint.models import PickpointYOLO
    from pickpoint.models.checkpoints import store_method_options

    model = PickpointYOLO(args.weights)
    frames = load_lychee_images(args.data, "test")
    root = Path(args.data)
    dets = []
    for f in frames:
        res = model.predict(str(root / "images" / "test" / f"{f.frame_id}.png"), conf=0.01,
                            verbose=False)[0]  # fmt: skip
        dets.append((res.boxes.xyxy.cpu().numpy(), res.boxes.conf.cpu().numpy()))
    grid = []
    for mc in MIN_CONF:
        tp = n_pred = n_true = 0
        for f, (boxes, conf) in zip(frames, dets, strict=True):
            gt = labelled_fruits(f.truth, f.frame_id, f.frame_id).boxes
            b = boxes[conf >= mc]
            m = match_instances(Instances(b, np.zeros(len(b), np.int64)),
                                Instances(gt, np.zeros(len(gt), np.int64)), 0.5)  # fmt: skip
            tp, n_pred, n_true = tp + len(m.pred), n_pred + len(b), n_true + len(gt)
        p, r = tp / max(n_pred, 1), tp / max(n_true, 1)
        row = {"min_conf": mc, "precision": p, "recall": r, "f1": 2 * p * r / max(p + r, 1e-9)}
        grid.append(row)
        print(row, flush=True)
    best = max(grid, key=lambda g: g["f1"])
    study = run_grouping_study(root, None, "test", "model", model, ks=(8,), inits=("k-means++",),
                               bandwidths_px=BANDWIDTHS_PX, bandwidths_m=BANDWIDTHS_M,
                               conf=best["min_conf"])  # fmt: skip
    shift = [c for c in study["configs"] if c["algorithm"] == "meanshift" and c["bandwidth"]]
    top = max(shift, key=lambda c: c["ari_mean"])
    for c in shift:
        print({k: c[k] for k in ("space", "bandwidth", "ari_mean", "ari_std")}, flush=True)
    chosen = {"min_conf": best["min_conf"], "grouping": "meanshift", "space": top["space"]}
    chosen["bandwidth_px" if top["space"] == "2d" else "bandwidth_m"] = float(top["bandwidth"])
    store_method_options(args.weights, args.out, "scm", chosen)
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    doc = {"weights": Path(args.out).name, "calibration_data": root.name, "frames": len(frames),
           "chosen": chosen, "detection_grid": grid,
           "grouping_grid": [{k: c[k] for k in ("space", "bandwidth", "ari_mean", "ari_std")}
                             for c in shift]}  # fmt: skip
    Path(args.json).write_text(json.dumps(doc, indent=1))
    print(f"wrote {args.out} with method_options {chosen}; grid in {args.json}")


if __name__ == "__main__":
    main()
