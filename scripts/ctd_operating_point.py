"""Choose the seed 002 model's operating point on a calibration seed and store it in the weights.

    python scripts/ctd_operating_point.py runs/.../best.pt --out src/pickpoint/weights/X.pt \\
        --calib-seed 3 --frames 40

The detector's candidates of each calibration frame (generator seed 3: neither the training
seed 0 nor the held-out seed 7 of docs/model-card-ctd.md) are computed once in the default
patch mode; then for every pair (``candidate_conf``: the network-score gate, ``min_score``: the
threshold on Classness, which replaces the score, seed 002 Eq. 10) Classness + CWD-NMS run on
the cached candidates and the boxes are scored on fully exposed ripe fruit
(:func:`pickpoint.eval.fruit_scoring.score_fruit_results`). The pair with the best F1 is written
into the checkpoint's model YAML as ``method_options`` - the ``ctd`` method reads it as its
default (a ``PerceptionConfig.method_options`` still overrides it).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np

CANDIDATE_CONF = (0.05, 0.1, 0.15, 0.2, 0.3, 0.4)
MIN_SCORE = (0.0, 0.2, 0.3, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7)


def _boxes_only(pred) -> SimpleNamespace:
    n = len(pred.scores)
    return SimpleNamespace(
        xyxy=pred.boxes, point_names=("centre",), primary_point="centre",
        attributes={"diameter_m": np.full(n, np.nan)},
        points_xyz_camera=np.full((n, 1, 3), np.nan))  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("weights")
    ap.add_argument("--out", required=True, help="checkpoint to write (may equal WEIGHTS)")
    ap.add_argument("--calib-seed", type=int, default=3)
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--json", default="docs/results/ctd-operating-point.json")
    args = ap.parse_args()

    from pickpoint.data.synth import SceneGenerator
    from pickpoint.eval.fruit_scoring import score_fruit_results
    from pickpoint.models.candidates import Candidates
    from pickpoint.models.checkpoints import store_method_options
    from pickpoint.pipeline import HarvestPerception, PerceptionConfig
    from pickpoint.pipeline.methods import FrameInputs
    from pickpoint.pipeline.methods.ctd import score_and_suppress

    cfg = PerceptionConfig(method="ctd", method_options={"candidate_conf": min(CANDIDATE_CONF)})
    perceive = HarvestPerception(args.weights, config=cfg)
    method = perceive.method
    gen = SceneGenerator(seed=args.calib_seed)
    frames, cached = [], []
    for i in range(args.frames):
        synth = gen.frame(i)
        frame = synth.rgbd_frame()
        x, depth, rig = perceive.prepare(frame)
        cand, _ = method.candidates(perceive.model, x, perceive.imgsz,
                                    FrameInputs(frame.color, depth, rig))  # fmt: skip
        frames.append(synth)
        cached.append((cand, depth))
    grid = []
    for cc in CANDIDATE_CONF:
        for ms in MIN_SCORE:
            opts = dataclasses.replace(method.options, candidate_conf=cc)
            preds = []
            for cand, depth in cached:
                keep = cand.scores >= cc
                c = Candidates(cand.boxes[keep], cand.scores[keep], cand.classes[keep])
                preds.append(_boxes_only(score_and_suppress(c, depth, opts, cfg.near_mm,
                                                            cfg.far_mm, ms)))  # fmt: skip
            s = score_fruit_results(preds, frames)
            f1 = 2 * s.precision * s.recall / max(s.precision + s.recall, 1e-9)
            grid.append({"candidate_conf": cc, "min_score": ms, "precision": round(s.precision, 4),
                         "recall": round(s.recall, 4), "f1": round(f1, 4)})  # fmt: skip
    best = max(grid, key=lambda g: (g["f1"], g["recall"]))
    print(f"best on calibration seed {args.calib_seed} ({args.frames} frames): {best}")
    chosen = {"candidate_conf": best["candidate_conf"], "min_score": best["min_score"]}
    store_method_options(args.weights, args.out, "ctd", chosen)
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    doc = {"weights": Path(args.out).name, "calibration_seed": args.calib_seed,
           "frames": args.frames, "chosen": chosen, "best": best, "grid": grid}  # fmt: skip
    Path(args.json).write_text(json.dumps(doc, indent=1))
    print(f"wrote {args.out} with method_options {chosen}; grid in {args.json}")


if __name__ == "__main__":
    main()
