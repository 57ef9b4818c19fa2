"""Per-frame latency of the harvest pipeline vs plain Ultralytics predict.

Same weights (the shipped default, or ``PICKPOINT_BENCH_WEIGHTS``), same 640x480 synthetic
frames (seed 2027). Reference: ``YOLO.predict(path)`` on the 4-channel PNG of each frame
(Ultralytics reads, letterboxes, infers and runs NMS). Pipeline: ``RGBDFrame.load`` of the colour
and 16-bit depth PNGs, then ``HarvestPerception`` (encoding, model, post-processing, 3D).
Target: pipeline / reference <= 1.10. With a second look stored to read each frame twice
(``tta: flip``, docs/second-look.md "Flip views") the pipeline is also timed reading it once
(``tta: none``), so the table shows what the mirror view costs.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

from benchmarks._report import machine, write_section

N_FRAMES = 12
REPEAT = 3


def main() -> None:
    from pickpoint.data.synth import SceneGenerator
    from pickpoint.models import PickpointYOLO
    from pickpoint.pipeline import HarvestPerception, PerceptionConfig, default_weights
    from pickpoint.rgbd import RGBDFrame, fuse_rgbd, write_rgbd_png

    weights = Path(os.environ.get("PICKPOINT_BENCH_WEIGHTS") or default_weights())
    tmp = Path(tempfile.mkdtemp(prefix="pp-bench-"))
    gen = SceneGenerator(seed=2027)
    stems = []
    for i in range(N_FRAMES):
        f = gen.frame(i).rgbd_frame()
        f.save(tmp / f"{i}_color.png", tmp / f"{i}_depth.png")
        write_rgbd_png(tmp / f"{i}_rgbd.png", fuse_rgbd(f))
        stems.append(str(i))
    rig = gen.frame(0).rgbd_frame().rig
    perceive = HarvestPerception(str(weights), rig)
    tta = getattr(perceive.method, "tta", "none")
    once = None
    if tta == "flip":  # the same model reading each frame once, for the cost of the mirror
        once = HarvestPerception(
            str(weights), rig, config=PerceptionConfig(method_options={"tta": "none"})
        )
    ref = PickpointYOLO(str(weights))
    imgsz = perceive.imgsz
    for s in stems[:2]:  # warm-up every path
        ref.predict(str(tmp / f"{s}_rgbd.png"), imgsz=imgsz, verbose=False)
        for hp in (perceive, once):
            if hp is not None:
                hp(RGBDFrame.load(tmp / f"{s}_color.png", tmp / f"{s}_depth.png", rig))

    ref_ms, pipe_ms, once_ms = [], [], []
    stages = {"load": [], "encode": [], "model": [], "post": [], "3d": []}
    for _ in range(REPEAT):
        for s in stems:
            t0 = time.perf_counter()
            ref.predict(str(tmp / f"{s}_rgbd.png"), imgsz=imgsz, conf=0.25, verbose=False)
            ref_ms.append((time.perf_counter() - t0) * 1e3)
            t0 = time.perf_counter()
            frame = RGBDFrame.load(tmp / f"{s}_color.png", tmp / f"{s}_depth.png", rig)
            t1 = time.perf_counter()
            res = perceive(frame)
            pipe_ms.append((time.perf_counter() - t0) * 1e3)
            stages["load"].append((t1 - t0) * 1e3)
            for k in ("encode", "model", "post", "3d"):
                stages[k].append(res.timings_ms[k])
            if once is not None:
                t0 = time.perf_counter()
                once(RGBDFrame.load(tmp / f"{s}_color.png", tmp / f"{s}_depth.png", rig))
                once_ms.append((time.perf_counter() - t0) * 1e3)
    med = {k: statistics.median(v) for k, v in stages.items()}
    second = getattr(perceive.method, "second_look", None)
    look = ("the second look (docs/second-look.md) on every candidate" if second is not None
            else "no second look (the model has none)")  # fmt: skip
    reads = (" The model's second look reads each frame and its mirror (`tta: flip`, "
             "docs/second-look.md): the model stage runs a batch of two." if tta == "flip"
             else "")  # fmt: skip
    r, p = statistics.median(ref_ms), statistics.median(pipe_ms)
    print(f"reference {r:.1f} ms, pipeline {p:.1f} ms, ratio {p / r:.3f}; stages {med}")
    once_row = []
    if once_ms:
        o = statistics.median(once_ms)
        once_row = [f"| the same pipeline reading each frame once (`tta: none`) | {o:.1f} | "
                    f"{1000 / o:.1f} |"]  # fmt: skip
    lines = [
        f"Machine: {machine()}. Weights: `{weights.name}`, imgsz {imgsz}, {N_FRAMES} frames of "
        f"640x480 x {REPEAT} passes, medians. Command: `python -m benchmarks pipeline`.",
        "",
        "| path | ms / frame | FPS |",
        "|---|---|---|",
        f"| Ultralytics `predict(path)` on the 4-channel PNG (reference) | {r:.1f} | "
        f"{1000 / r:.1f} |",
        f"| pickpoint pipeline: load colour + depth, encode, model, post, 3D | {p:.1f} | "
        f"{1000 / p:.1f} |",
        *once_row,
        "",
        f"The pipeline runs its default backend (`{perceive.backend}`; the reference is "
        'Ultralytics\' torch path, the backends compared in "Inference backends" below); '
        f"`post` includes {look}.{reads}",
        "",
        f"Ratio pipeline / reference: **{p / r:.3f}** (target <= 1.10).",
        "",
        "| stage | median ms |",
        "|---|---|",
        *[f"| {k} | {v:.2f} |" for k, v in med.items()],
    ]
    write_section("Harvest pipeline latency", "\n".join(lines))


if __name__ == "__main__":
    main()
