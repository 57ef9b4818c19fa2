"""Synthetic scene generator speed: frames per second at 640x480 on one core.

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


def measure(n: int = N_FRAMES, width: int = 640, height: int = 480, passes: int = 5) -> dict:
    """Mean over ``n`` frames of the per-frame minimum over ``passes`` passes (ms per stage).

    The minimum over repeated runs of the same frame is the usual estimate of the uncontended
    cost on a shared machine; the mean of the first pass is reported as ``frame_first``.
    """
    from pickpoint.data.synth import SynthParams, generate_scene, make_labels

    render_mod = importlib.import_module("pickpoint.data.synth.render")
    params = SynthParams(width=width, height=height)
    generate_scene(params, np.random.default_rng(0))  # warm-up (imports, caches)
    stages = ("scene", "raster", "render", "labels")
    t = np.full((passes, n, len(stages)), np.inf)
    for rep in range(passes):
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
            t[rep, i] = (t1 - t0, t2 - t1, t3 - t2, t4 - t3)
    best = t.min(axis=0).mean(axis=0) * 1000
    res = dict(zip(stages, best.tolist(), strict=True))
    res["frame"] = res["scene"] + res["render"] + res["labels"]
    res["fps"] = 1000.0 / res["frame"]
    first = t[0].mean(axis=0) * 1000
    res["frame_first"] = float(first[0] + first[2] + first[3])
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
        "`python -m benchmarks synth`). CPU time per frame (process time, one core) of the "
        f"default `SynthParams` at 640x480: for each of {N_FRAMES} frames the minimum over 5 "
        "passes, then the mean. Load average during the run: "
        f"{load0:.1f} -> {load1:.1f} (other jobs shared the 2 cores; the mean of the first "
        f"pass alone was {r['frame_first']:.1f} ms / frame).",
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
