"""``pickpoint detect`` over a folder: frames/s with the bounded prefetch/write-behind queues
(``--prefetch 4``, the default) against one frame after another (``--prefetch 0``), and with
4 frames per network call on top (``--batch-size 4``).

Same 24 synthetic 640x480 colour/depth PNG pairs (seed 2027) and rig, the shipped StarBL
weights, overlays and JSON written as the CLI does; the two settings alternate for 3 passes and
each keeps its fastest pass (a shared machine only ever slows a pass down). The results are
checked equal (targets, classes, boxes) before anything is reported. Target: >= 1.3x.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

from benchmarks._report import machine, write_section

N_FRAMES = 24
PASSES = 3


def _load_average() -> str:
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except OSError:
        return "n/a"


def main() -> None:
    import numpy as np

    from pickpoint.data.synth import SceneGenerator
    from pickpoint.pipeline import HarvestPerception
    from pickpoint.pipeline.commands import run_detect
    from pickpoint.rgbd.sources import open_source

    tmp = Path(tempfile.mkdtemp(prefix="pp-bench-detect-"))
    frames = tmp / "frames"
    frames.mkdir()
    gen = SceneGenerator(seed=2027)
    for i in range(N_FRAMES):
        f = gen.frame(i).rgbd_frame()
        f.save(frames / f"{i:03d}_color.png", frames / f"{i:03d}_depth.png")
    f.rig.save(frames / "rig.yaml")
    perceive = HarvestPerception("default", f.rig)  # loaded once: both settings share it
    backend = getattr(perceive, "backend", "torch")

    def run(setting: tuple[int, int], k: int) -> tuple[float, list]:
        prefetch, batch = setting
        out = tmp / f"out-{prefetch}-{batch}-{k}"
        src = open_source(frames)
        t0 = time.perf_counter()
        results, failures = run_detect(src, out, model=perceive.model, quiet=True,
                                       config=perceive.config, prefetch=prefetch,
                                       batch_size=batch)  # fmt: skip
        dt = time.perf_counter() - t0
        assert not failures, failures
        shutil.rmtree(out)
        return dt, results

    settings = [(0, 1), (4, 1), (4, 4)]
    for s in settings:
        run(s, -1)  # warm-up (model, caches, the batch-4 input size)
    load0 = _load_average()
    best = {s: float("inf") for s in settings}
    results = {}
    for k in range(PASSES):
        for s in settings:
            dt, results[s] = run(s, k)
            best[s] = min(best[s], dt)
    load1 = _load_average()
    for s in settings[1:]:
        for a, b in zip(results[settings[0]], results[s], strict=True):
            assert len(a) == len(b) and np.array_equal(a.class_id, b.class_id)
            assert np.allclose(a.xyxy, b.xyxy, atol=1e-2)
    fps = {s: N_FRAMES / t for s, t in best.items()}
    ratio = fps[(4, 1)] / fps[(0, 1)]
    ratio_b = fps[(4, 4)] / fps[(0, 1)]
    print(f"frames/s {fps}; prefetch {ratio:.2f}x, prefetch + batch 4 {ratio_b:.2f}x")
    verdict = "met" if ratio >= 1.3 else "not met"
    lines = [
        f"Machine: {machine()}. {N_FRAMES} synthetic 640x480 colour + 16-bit depth PNG pairs "
        f"(seed 2027) with a rig, shipped StarBL weights (backend `{backend}`), overlays and "
        f"JSON written; fastest of {PASSES} alternating passes each. Load average "
        f"{load0} -> {load1}. Command: `python -m benchmarks detect_folder`.",
        "",
        "| `pickpoint detect` over a folder | frames/s |",
        "|---|---|",
        f"| `--prefetch 0`: read, infer, write one frame after another (reference) | "
        f"{fps[(0, 1)]:.1f} |",
        f"| `--prefetch 4` (default): decode ahead and write behind in two threads | "
        f"{fps[(4, 1)]:.1f} |",
        f"| `--prefetch 4 --batch-size 4`: and 4 frames per network call | {fps[(4, 4)]:.1f} |",
        "",
        f"Prefetch: **{ratio:.2f}x** the sequential frames/s (target >= 1.3x: {verdict}); with "
        f"batches of 4 on top: **{ratio_b:.2f}x**. Same targets and classes in every setting "
        "(boxes within 0.01 px: a batched convolution sums in another order).",
    ]
    write_section("detect over a folder: prefetch", "\n".join(lines))
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
