"""``pickpoint detect`` over a folder: frames/s with the bounded prefetch/write-behind queues
(``--prefetch 4``, the default) against one frame after another (``--prefetch 0``).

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

    def run(prefetch: int, k: int) -> tuple[float, list]:
        out = tmp / f"out-{prefetch}-{k}"
        src = open_source(frames)
        t0 = time.perf_counter()
        results, failures = run_detect(src, out, model=perceive.model, quiet=True,
                                       config=perceive.config, prefetch=prefetch)  # fmt: skip
        dt = time.perf_counter() - t0
        assert not failures, failures
        shutil.rmtree(out)
        return dt, results

    run(4, -1)  # warm-up (model, caches)
    load0 = _load_average()
    best = {0: float("inf"), 4: float("inf")}
    results = {}
    for k in range(PASSES):
        for n in (0, 4):
            dt, results[n] = run(n, k)
            best[n] = min(best[n], dt)
    load1 = _load_average()
    for a, b in zip(results[0], results[4], strict=True):
        assert len(a) == len(b) and np.array_equal(a.class_id, b.class_id)
        assert np.allclose(a.xyxy, b.xyxy, atol=1e-3)
    fps = {n: N_FRAMES / t for n, t in best.items()}
    ratio = fps[4] / fps[0]
    print(f"sequential {fps[0]:.1f} frames/s, prefetch {fps[4]:.1f} frames/s, {ratio:.2f}x")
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
        f"{fps[0]:.1f} |",
        f"| `--prefetch 4` (default): decode ahead and write behind in two threads | "
        f"{fps[4]:.1f} |",
        "",
        f"Ratio: **{ratio:.2f}x** (target >= 1.3x: {verdict}); results identical.",
    ]
    write_section("detect over a folder: prefetch", "\n".join(lines))
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
