"""The shipped StarBL-YOLO against another checkpoint, model-card protocol (docs/model-card.md).

    python scripts/compare_starbl_models.py runs/train/more-s0/weights/best.pt \\
        --json docs/results/starbl-continued-s0/compare.json

For each model the operating point (``PerceptionConfig.conf``) is chosen for the best pickable F1
on a calibration set (generator seed 3, 60 frames) and the model is then scored once on the
held-out seed 1 (100 frames), which never chooses anything: pickable precision / recall
(IoU >= 0.5), median picking-point error in px and in 3D mm, PCK@10 px (share of the labelled
visible picking points matched within 10 px). Also scored at conf 0.25 for reference.
"""

from __future__ import annotations

import argparse
import json

from pickpoint.data.synth import SceneGenerator
from pickpoint.pipeline import HarvestPerception, PerceptionConfig
from pickpoint.pipeline.evaluate import score_results, synth_ground_truth

CONFS = (0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55)


def frames(seed: int, n: int) -> list:
    """(RGBDFrame, ground-truth Instances) of the first ``n`` frames of generator ``seed``."""
    gen = SceneGenerator(seed=seed)
    out = []
    for i in range(n):
        synth = gen.frame(i)
        out.append((synth.rgbd_frame(), synth_ground_truth(synth)))
    return out


def score(weights: str, data: list, conf: float) -> dict:
    """The model-card scores of ``weights`` at ``conf`` on ``data``."""
    perceive = HarvestPerception(weights, config=PerceptionConfig(conf=conf))
    results = [perceive(frame) for frame, _ in data]
    gts = [gt for _, gt in data]
    sc = score_results(results, gts)
    visible = sum(int(g.keypoint_visible[:, 0].sum()) for g in gts)
    p, r = sc.pickable_precision, sc.pickable_recall
    return {
        "conf": conf,
        "P": round(p, 3),
        "R": round(r, 3),
        "F1": round(2 * p * r / max(p + r, 1e-9), 3),
        "med_px": round(sc.median_px, 2),
        "med_mm": round(sc.median_mm, 2),
        "pck10": round(float((sc.error_px <= 10).sum() / max(visible, 1)), 3),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("weights")
    ap.add_argument("--json", help="write the scores here")
    args = ap.parse_args()
    calib, held = frames(3, 60), frames(1, 100)
    out = {}
    for name, weights in (("shipped", "default"), ("other", args.weights)):
        sweep = [score(weights, calib, c) for c in CONFS]
        best = max(sweep, key=lambda row: row["F1"])
        out[name] = {
            "calibration_sweep_seed3": sweep,
            "chosen_conf": best["conf"],
            "heldout_seed1": score(weights, held, best["conf"]),
            "heldout_seed1_conf025": score(weights, held, 0.25),
        }
        print(name, out[name]["chosen_conf"], out[name]["heldout_seed1"], flush=True)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
