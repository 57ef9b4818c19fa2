"""Seed 002's patch mode against the full frame: accuracy and time per frame, side by side.

Same weights (the shipped YOLOv7-tiny-CTD, or ``PICKPOINT_BENCH_CTD_WEIGHTS``), same 640x480
synthetic frames (generator seed 2027, never used for training), same Classness + CWD-NMS; the
rows differ only in where the detector looks (seed 002 §2.2.2): the whole frame, ROI patches at
the full-frame scale (the default), ROI patches at native resolution (the paper's motivation;
this model was trained on whole frames at 320 px, so native patches show it fruit at twice its
training size). Accuracy is scored on fully exposed ripe fruit
(:mod:`pickpoint.eval.fruit_scoring`).
"""

from __future__ import annotations

import os
import statistics
from pathlib import Path

from benchmarks._report import machine, write_section

N_FRAMES = 24

ROWS = (
    ("full frame", {"input_mode": "full"}),
    ("ROI patches, full-frame scale (default)", {"input_mode": "patch"}),
    ("ROI patches, native resolution", {"input_mode": "patch", "patch_scale": 1.0}),
)


def main() -> None:
    import numpy as np

    from pickpoint.data.synth import SceneGenerator
    from pickpoint.eval.fruit_scoring import score_fruit_results
    from pickpoint.pipeline import HarvestPerception, PerceptionConfig, default_weights

    weights = Path(os.environ.get("PICKPOINT_BENCH_CTD_WEIGHTS") or default_weights("ctd"))
    gen = SceneGenerator(seed=2027)
    synth = [gen.frame(i) for i in range(N_FRAMES)]
    frames = [s.rgbd_frame() for s in synth]
    lines = []
    base_ms = None
    for name, opts in ROWS:
        cfg = PerceptionConfig(method="ctd", method_options=opts)
        perceive = HarvestPerception(str(weights), config=cfg)
        perceive(frames[0])  # warm-up
        results, ms, model_ms, patches = [], [], [], []
        for f in frames:
            r = perceive(f)
            results.append(r)
            ms.append(sum(r.timings_ms.values()))
            model_ms.append(r.timings_ms["model"])
            patches.append(r.counts.get("patches", 0))
        s = score_fruit_results(results, synth).to_dict()
        med = statistics.median(ms)
        base_ms = base_ms or med
        lines.append(
            f"| {name} | {s['precision']:.3f} | {s['recall']:.3f} | "
            f"{s['median_diameter_error_mm']:.2f} | {s['median_centre_error_mm']:.2f} | "
            f"{np.mean(patches):.1f} | {statistics.median(model_ms):.1f} | {med:.1f} | "
            f"{med / base_ms:.2f} |"
        )
        print(lines[-1], flush=True)
    body = (
        f"Machine: {machine()}. Weights: `{weights.name}`, {N_FRAMES} frames of 640x480 "
        "(generator seed 2027), Classness + CWD-NMS in every row. Command: `python -m "
        "benchmarks ctd`. P / R on fully exposed ripe fruit within the working distance; "
        "errors are medians over the matched fruit; times are medians per frame (the model "
        "column includes the ROI mask and patch cutting of the patch rows).\n\n"
        "| detector input | precision | recall | diameter err (mm) | centre err (mm) | "
        "patches / frame | model ms | total ms | time / full frame |\n"
        "|---|---|---|---|---|---|---|---|---|\n" + "\n".join(lines) + "\n"
    )
    write_section("Seed 002: ROI patches vs full frame", body)


if __name__ == "__main__":
    main()
