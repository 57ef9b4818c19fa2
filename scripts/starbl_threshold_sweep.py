"""The shipped StarBL-YOLO's held-out trade-off along its second look's threshold.

    python scripts/starbl_threshold_sweep.py --seed 1 --frames 100 \\
        --out docs/results/starbl-second-look/heldout-seed1-merge.json

``HarvestPerception(weights)`` (``--weights``; the shipped ``default`` unless given) with
``method_options: {min_score: t}`` for each threshold, scored like docs/model-card.md (pickable
precision / recall at IoU >= 0.5, median picking-point error in px and mm). For showing the
trade-off only: an operating point is chosen on a calibration split (``pickpoint
second-look``), never on these frames.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--weights", default="default", help="checkpoint (the shipped one)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--thresholds", type=float, nargs="+", default=[0.35, 0.4, 0.5, 0.55, 0.6])
    ap.add_argument("--out", required=True)
    args = ap.parse_args()

    from pickpoint.data.synth import SceneGenerator
    from pickpoint.pipeline import HarvestPerception, PerceptionConfig
    from pickpoint.pipeline.evaluate import score_results, synth_ground_truth

    gen = SceneGenerator(seed=args.seed)
    frames = [gen.frame(i) for i in range(args.frames)]
    gts = [synth_ground_truth(f) for f in frames]
    rgbd = [f.rgbd_frame() for f in frames]
    rows = []
    for t in args.thresholds:
        config = PerceptionConfig(method_options={"min_score": t})
        perceive = HarvestPerception(args.weights, config=config)
        score = score_results([perceive(f) for f in rgbd], gts)
        look = perceive.method.second_look
        rows.append({
            "options": f"{look.decision}, min_score {t:g}",
            "P": round(score.pickable_precision, 3), "R": round(score.pickable_recall, 3),
            "median_px": round(float(score.median_px), 2),
            "median_mm": round(float(score.median_mm), 2),
        })  # fmt: skip
        print(rows[-1], flush=True)
    Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
