"""Choose the seed 001 model's operating point on a calibration seed and store it in the weights.

    python scripts/tmppd_operating_point.py runs/train/tmppd-s0/weights/best.pt \\
        --out src/pickpoint/weights/yolo-tmppd-synth.pt --calib-seed 3 --frames 40

The whole pipeline (``HarvestPerception``, method ``tmppd``) runs on calibration frames of the
large-tomato generator (seed 3: neither the training seed 0 nor the held-out seed 7 of
docs/model-card-tmppd.md) for each detection threshold ``min_conf`` of a grid; the results are
scored on pickable tomatoes (:func:`pickpoint.eval.tomato_scoring.score_tomato_results`). The
threshold with the best F1 (ties: the smaller immature-count error) is written into the
checkpoint's model YAML as ``method_options`` - the ``tmppd`` method reads it as its default (a
``PerceptionConfig.method_options`` still overrides it).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

MIN_CONF = (0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.5, 0.6)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("weights")
    ap.add_argument("--out", required=True, help="checkpoint to write (may equal WEIGHTS)")
    ap.add_argument("--calib-seed", type=int, default=3)
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--json", default="docs/results/tmppd-operating-point.json")
    args = ap.parse_args()

    from pickpoint.data.synth import SceneGenerator, SynthParams
    from pickpoint.data.synth.tomato_scene import TOMATO_PARAMS, generate_tomato_scene
    from pickpoint.eval.tomato_scoring import score_tomato_results
    from pickpoint.models.checkpoints import store_method_options
    from pickpoint.pipeline import HarvestPerception, PerceptionConfig
    from pickpoint.pipeline.methods.tmppd import WORKING_DISTANCE_MM

    near, far = WORKING_DISTANCE_MM  # seed 001 §2.1, the range the generator labels

    params = SynthParams().replace(**TOMATO_PARAMS)
    gen = SceneGenerator(params, args.calib_seed, generate_tomato_scene)
    synth = [gen.frame(i) for i in range(args.frames)]
    frames = [s.rgbd_frame() for s in synth]
    grid = []
    for mc in MIN_CONF:
        cfg = PerceptionConfig(
            method="tmppd", near_mm=near, far_mm=far, method_options={"min_conf": mc}
        )
        perceive = HarvestPerception(args.weights, config=cfg)
        results = [perceive(f) for f in frames]
        d = score_tomato_results(results, synth, params).to_dict()
        keys = ("precision", "recall", "f1", "immature_count_error_mean",
                "median_cut_error_px_640", "pck10_px_640")  # fmt: skip
        row = {"min_conf": mc, **{k: d[k] for k in keys}}
        grid.append(row)
        print(row, flush=True)
    best = max(grid, key=lambda g: (g["f1"], -(g["immature_count_error_mean"] or 0.0)))
    print(f"best on calibration seed {args.calib_seed} ({args.frames} frames): {best}")
    chosen = {"min_conf": best["min_conf"]}
    store_method_options(args.weights, args.out, "tmppd", chosen)
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    doc = {"weights": Path(args.out).name, "calibration_seed": args.calib_seed,
           "frames": args.frames, "chosen": chosen, "best": best, "grid": grid}  # fmt: skip
    Path(args.json).write_text(json.dumps(doc, indent=1))
    print(f"wrote {args.out} with method_options {chosen}; grid in {args.json}")


if __name__ == "__main__":
    main()
