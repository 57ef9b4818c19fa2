"""Synthetic scene generator speed: frames per second at 640x480 on one core.

Times the three stages of :meth:`SceneGenerator.frame` (scene graph, rendering incl. the depth
sensor model, exact labels) and, separately, the dataset writer (PNG/JSON encoding included),
serial against ``--workers 2`` on the same frames, interleaved.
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


def measure_writer(n: int = 10, workers: int = 1) -> dict:
    """Wall time and CPU time (this process + its workers) of ``write_dataset`` for ``n`` frames."""
    import resource

    from pickpoint.data.writer import write_dataset

    def cpu() -> float:
        a, b = (
            resource.getrusage(resource.RUSAGE_SELF),
            resource.getrusage(resource.RUSAGE_CHILDREN),
        )
        return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime

    with tempfile.TemporaryDirectory() as tmp:
        c0, t0 = cpu(), time.perf_counter()
        write_dataset(tmp, n, seed=0, progress=False, workers=workers)
        wall, c = time.perf_counter() - t0, cpu() - c0
    return {"wall": wall, "fps": n / wall, "cpu_ms": c / n * 1000}


def measure_workers(n: int = 40, rounds: int = 2) -> dict:
    """Serial vs ``--workers 2`` on the same ``n`` frames, interleaved; best wall time of each."""
    runs: dict[int, list[dict]] = {1: [], 2: []}
    for _ in range(rounds):
        for w in (1, 2):
            runs[w].append(measure_writer(n, workers=w))
    best = {w: min(r, key=lambda x: x["wall"]) for w, r in runs.items()}
    return {"n": n, "serial": best[1], "par": best[2], "ratio": best[1]["wall"] / best[2]["wall"]}


def main() -> None:
    _single_core()
    load0 = os.getloadavg()[0]
    r = measure()
    load1 = os.getloadavg()[0]
    wk = measure_workers()
    load2 = os.getloadavg()[0]
    ser, par = wk["serial"], wk["par"]
    # cores the serial writer keeps busy (rendering + its PNG thread): 2 cores allow at most
    # 2 / that as a speed-up, whatever the number of workers
    ser_cores = ser["cpu_ms"] * wk["n"] / 1000 / ser["wall"]
    lines = [
        f"Machine: {machine()}. OpenCV threads: 1. Command: `make bench` (or "
        "`python -m benchmarks synth`). CPU time per frame (process time, one core) of the "
        f"default `SynthParams` at 640x480: for each of {N_FRAMES} frames the minimum over 5 "
        "passes, then the mean. Load average during the run: "
        f"{load0:.1f} -> {load1:.1f}"
        f"{' (other jobs shared the 2 cores)' if max(load0, load1) > 1.5 else ''}; the mean of "
        f"the first pass alone was {r['frame_first']:.1f} ms / frame (cold caches).",
        "",
        "| stage | ms / frame | before (docs, same method, load 2.4) |",
        "|---|---|---|",
        f"| scene graph (`generate_scene`) | {r['scene']:.1f} | 13.6 |",
        f"| rasterisation (z-buffer, instance buffer) | {r['raster']:.1f} | 21.2 |",
        f"| render total (rasterisation + shading + depth sensor model) | {r['render']:.1f} "
        "| 39.9 |",
        f"| labels (`make_labels`) | {r['labels']:.1f} | 7.9 |",
        f"| **frame** (scene + render + labels) | **{r['frame']:.1f}** | 61.4 |",
        "",
        f"Generator speed: **{r['fps']:.1f} frames/s** per core (target >= 20 frames/s; "
        "before: 16.3). The outputs are byte-identical to the generator's before the "
        "optimisation (`tests/data/test_synth_hashes.py`).",
        "",
        f"Dataset writer (`pickpoint synth`, default 640x480, incl. PNG encoding of 4 images and "
        f"the JSON per frame), {wk['n']} frames, wall time, serial and `--workers 2` "
        f"interleaved, best of 2 each; load average {load1:.1f} -> {load2:.1f}:",
        "",
        "| writer | wall s | frames/s | CPU ms / frame (all processes) |",
        "|---|---|---|---|",
        f"| serial (`--workers 1`: PNG encoding in one background thread) | {ser['wall']:.2f} "
        f"| {ser['fps']:.2f} | {ser['cpu_ms']:.0f} |",
        f"| `--workers 2` (2 spawned processes) | {par['wall']:.2f} | {par['fps']:.2f} "
        f"| {par['cpu_ms']:.0f} |",
        "",
        f"Ratio `--workers 2` / serial: **{wk['ratio']:.2f}x** frames/s (target >= 1.8x on "
        f"2 cores). The serial writer kept {ser_cores:.2f} cores busy (it overlaps PNG "
        "encoding with rendering in a background thread), so on a machine with 2 cores free the "
        f"ceiling is about {2 / max(ser_cores, 1e-9):.2f}x; each worker also pays its start-up "
        "(spawn + imports, in the CPU column) once per run.",
    ]
    write_section("Synthetic scenes", "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
