"""Throughput of archive-scale inference: the local sequential path vs Ray Data actor pools.

Same 24 synthetic 640x480 colour/depth PNG pairs (seed 2028, rig.yaml beside them), same
shipped weights (the default StarBL-YOLO, or ``PICKPOINT_BENCH_WEIGHTS``), default
``PerceptionConfig``. Local: one ``HarvestPerception`` built, then each frame read with the
folder source's loader and processed in turn (``pickpoint detect``'s per-frame work without
its files). Ray: :func:`pickpoint.scale.detect_ray` with 1 and 2 workers, batch size 4, on a
local Ray started once before both runs (its start-up is reported apart). Every wall time
includes building the model(s); the load average is printed beside the numbers because the
machine may be shared. docs/scale.md quotes the section.
"""

from __future__ import annotations

import logging
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from benchmarks._report import machine, write_section

N_FRAMES = 24
WORKERS = (1, 2)
BATCH = 4


def _load() -> str:
    return " / ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    import ray

    from pickpoint.data.synth import SceneGenerator
    from pickpoint.pipeline import HarvestPerception, default_weights
    from pickpoint.rgbd import CameraRig
    from pickpoint.rgbd.sources import FolderSource
    from pickpoint.scale import detect_ray

    weights = Path(os.environ.get("PICKPOINT_BENCH_WEIGHTS") or default_weights())
    tmp = Path(tempfile.mkdtemp(prefix="pp-bench-scale-"))
    frames = tmp / "frames"
    frames.mkdir()
    gen = SceneGenerator(seed=2028)
    for i in range(N_FRAMES):
        gen.frame(i).rgbd_frame().save(frames / f"{i:03d}_color.png", frames / f"{i:03d}_depth.png")
    CameraRig.from_intrinsics(gen.intrinsics).save(frames / "rig.yaml")
    rows = []

    load_before = _load()
    t0 = time.perf_counter()
    src = FolderSource(frames)
    perceive = HarvestPerception(str(weights), src.rig)
    ms = []
    for item in src:
        t1 = time.perf_counter()
        perceive(item.load(), frame_id=item.frame_id)
        ms.append((time.perf_counter() - t1) * 1e3)
    wall = time.perf_counter() - t0
    rows.append(("local, sequential", 1, wall, statistics.median(ms), load_before, _load()))
    print(f"local: {N_FRAMES / wall:.2f} frames/s ({wall:.1f} s)", flush=True)

    t0 = time.perf_counter()
    ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False,
             logging_level=logging.WARNING)  # fmt: skip
    ray_start = time.perf_counter() - t0
    try:
        import pyarrow.parquet as pq

        for w in WORKERS:
            load_before = _load()
            out = tmp / f"ray{w}"
            s = detect_ray(frames, out, weights=str(weights), workers=w, batch_size=BATCH)
            per = pq.read_table(out / "frames.parquet").column("total_ms").to_pylist()
            rows.append((f"Ray Data, {w} worker(s), batch {BATCH}", w, s["seconds"],
                         statistics.median(per), load_before, _load()))  # fmt: skip
            print(f"ray {w}: {s['frames_per_s']:.2f} frames/s ({s['seconds']:.1f} s)", flush=True)
    finally:
        ray.shutdown()
        shutil.rmtree(tmp, ignore_errors=True)

    local_fps = N_FRAMES / rows[0][2]
    lines = [
        f"Machine: {machine()}. Weights: `{weights.name}`, default `PerceptionConfig`, "
        f"{N_FRAMES} synthetic 640x480 colour/depth PNG pairs. Command: "
        "`python -m benchmarks scale`. Wall times include building the model (once locally, "
        f"once per Ray actor); the local Ray's own start-up ({ray_start:.1f} s) is not in "
        "them. Each Ray actor reserves 1 CPU (torch then runs one thread per actor).",
        "",
        "| path | wall s | frames/s | vs local | median ms / frame (read + perceive) "
        "| compute-bound frames/s | load avg before | after |",
        "|---|---|---|---|---|---|---|---|",
        *[
            f"| {name} | {wall:.1f} | {N_FRAMES / wall:.2f} | {N_FRAMES / wall / local_fps:.2f} "
            f"| {med:.0f} | {1000 * w / med:.1f} | {lb} | {la} |"
            for name, w, wall, med, lb, la in rows
        ],  # fmt: skip
        "",
        "Compute-bound frames/s = workers x 1000 / median ms per frame: the rate once the "
        "models are built, without start-up and Ray's scheduling.",
    ]
    write_section("Archive-scale inference (Ray Data)", "\n".join(lines))


if __name__ == "__main__":
    main()
