"""Synthetic scene generator speed (issue 3): frames per second at 640x480 on one core.

Times the three stages of :meth:`SceneGenerator.frame` (scene graph, rendering incl. the depth
sensor model, exact labels) and, separately, the dataset writer (PNG/JSON encoding included).
Results go to the "Synthetic scenes" section of docs/benchmarks.md; nothing is asserted.
"""

from __future__ import annotations

import importlib
import os
import tempfile
import time

import numpy as np

from benchmarks._report import machine, write_section

N_FRAMES = 30


def _single_core() -> None:
    import cv2

    cv2.setNumThreads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def measure(n: int = N_FRAMES, width: int = 640, height: int = 480) -> dict[str, float]:
    from pickpoint.data.synth import SynthParams, generate_scene, make_labels

    render_mod = importlib.import_module("pickpoint.data.synth.render")
    params = SynthParams(width=width, height=height)
    generate_scene(params, np.random.default_rng(0))  # warm-up (imports, caches)
    t = {"scene": 0.0, "raster": 0.0, "render": 0.0, "labels": 0.0}
    for i in range(n):
        rng = np.random.default_rng([0, i])
        t0 = time.process_time()
        scene = generate_scene(params, rng)
        t1 = time.process_time()
        render_mod.rasterize(scene)
        t2 = time.process_time()
        out = render_mod.render(scene, params, rng)  # rasterises again, then shades
        t3 = time.process_time()
        make_labels(scene, out, params)
        t4 = time.process_time()
        t["scene"] += t1 - t0
        t["raster"] += t2 - t1
        t["render"] += t3 - t2
        t["labels"] += t4 - t3
    res = {k: v / n * 1000 for k, v in t.items()}
    res["frame"] = res["scene"] + res["render"] + res["labels"]
    res["fps"] = 1000.0 / res["frame"]
    return res


def measure_writer(n: int = 10) -> float:
    from pickpoint.data.writer import write_dataset

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        write_dataset(tmp, n, seed=0, progress=False)
        return n / (time.perf_counter() - t0)


def main() -> None:
    _single_core()
    load0 = os.getloadavg()[0]
    r = measure()
    w = measure_writer()
    load1 = os.getloadavg()[0]
    lines = [
        f"Machine: {machine()}. OpenCV threads: 1. Command: `make bench` (or "
        "`python -m benchmarks synth`). CPU time per frame (process time, one core), mean of "
        f"{N_FRAMES} frames of the default `SynthParams` at 640x480. Load average during the "
        f"run: {load0:.1f} -> {load1:.1f} (other jobs share the cores; an idle machine is "
        "faster).",
        "",
        "| stage | ms / frame |",
        "|---|---|",
        f"| scene graph (`generate_scene`) | {r['scene']:.1f} |",
        f"| rasterisation (z-buffer, instance buffer) | {r['raster']:.1f} |",
        f"| render total (rasterisation + shading + depth sensor model) | {r['render']:.1f} |",
        f"| labels (`make_labels`) | {r['labels']:.1f} |",
        f"| **frame** (scene + render + labels) | **{r['frame']:.1f}** |",
        "",
        f"Generator speed: **{r['fps']:.1f} frames/s** (target >= 20 frames/s). Dataset writer "
        f"(`pickpoint synth`, incl. PNG encoding of 4 images and the JSON per frame, wall "
        f"time): {w:.1f} frames/s.",
    ]
    write_section("Synthetic scenes", "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
