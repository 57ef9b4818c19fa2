"""Inference backends: the pipeline on PyTorch vs ONNX Runtime, and how near each is to the
FLOP floor of the CPU.

Same weights as ``benchmarks.pipeline`` (the shipped StarBL-YOLO, or
``PICKPOINT_BENCH_WEIGHTS``), same twelve 640x480 synthetic frames (seed 2027), passes
interleaved frame by frame, medians:

(a) reference: Ultralytics ``predict(path)`` on the 4-channel PNG of each frame;
(b) the pipeline (load colour + depth, encode, model, post, 3D) with ``backend="torch"``;
(c) the same with ``backend="onnx"`` (``pickpoint.pipeline.backends``).
Targets: (c)/(a) <= 0.67; (b)/(a) is reported.

(d) Model latency, network only (batch 1, best of 15 after warm-up: the machine is shared and
contention only adds time): StarBL-YOLO and the YOLOv8n-pose-rgbd baseline (untrained; latency
does not depend on the weights), fused PyTorch eager under ``no_grad`` vs ONNX Runtime, at
640x640 and at the pipeline's input (imgsz 256 rect-letterboxes a 640x480 frame to 192x256).
(e) FLOP floor: fused GFLOPs at that input (Ultralytics' count, scaled by the input area from
640x640) / the fp32 matmul rate measured in this run (NumPy 2048x2048 @ 2048x2048, best of 5);
target: ONNX model time / floor <= 1.5.

ORT levers, each on StarBL-YOLO at the pipeline's input, one change from the backend's settings
(ORT_ENABLE_ALL, intra-op threads = cores, no spinning, dynamic axes, onnxslim, fp32): graph
optimisation level, thread count, spinning on, a static-shape export, an export without onnxslim.
"""

from __future__ import annotations

import copy
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks._report import machine, timeit, write_section

N_FRAMES = 12
REPEAT = 3
BEST_OF = 15


def _best(fn, repeat: int = BEST_OF) -> float:
    return timeit(fn, repeat, warmup=3, reduce=min) * 1e3


def _matmul_gflops() -> float:
    a = np.random.default_rng(0).standard_normal((2048, 2048)).astype(np.float32)
    b = a.T.copy()
    t = timeit(lambda: a @ b, repeat=5, warmup=1, reduce=min)
    return 2 * 2048**3 / t / 1e9


def _session(path, threads: int, level=None, spinning: bool = False):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.graph_optimization_level = level or ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.add_session_config_entry("session.intra_op.allow_spinning", "1" if spinning else "0")
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def _frames(tmp: Path):
    from pickpoint.data.synth import SceneGenerator
    from pickpoint.rgbd import fuse_rgbd, write_rgbd_png

    gen = SceneGenerator(seed=2027)
    for i in range(N_FRAMES):
        f = gen.frame(i).rgbd_frame()
        f.save(tmp / f"{i}_color.png", tmp / f"{i}_depth.png")
        write_rgbd_png(tmp / f"{i}_rgbd.png", fuse_rgbd(f))
    return [str(i) for i in range(N_FRAMES)], gen.frame(0).rgbd_frame().rig


def _pipeline_section(weights: Path, tmp: Path):
    from pickpoint.models import PickpointYOLO
    from pickpoint.pipeline import HarvestPerception
    from pickpoint.rgbd import RGBDFrame

    stems, rig = _frames(tmp)
    ref = PickpointYOLO(str(weights))
    pipes = {b: HarvestPerception(str(weights), rig, backend=b) for b in ("torch", "onnx")}
    imgsz = pipes["torch"].imgsz

    def load(s):
        return RGBDFrame.load(tmp / f"{s}_color.png", tmp / f"{s}_depth.png", rig)

    for s in stems[:2]:  # warm-up every path
        ref.predict(str(tmp / f"{s}_rgbd.png"), imgsz=imgsz, conf=0.25, verbose=False)
        for p in pipes.values():
            p(load(s))
    ms = {"ref": [], "torch": [], "onnx": []}
    model_ms = {"torch": [], "onnx": []}
    for _ in range(REPEAT):
        for s in stems:
            t0 = time.perf_counter()
            ref.predict(str(tmp / f"{s}_rgbd.png"), imgsz=imgsz, conf=0.25, verbose=False)
            ms["ref"].append((time.perf_counter() - t0) * 1e3)
            for b, p in pipes.items():
                t0 = time.perf_counter()
                res = p(load(s))
                ms[b].append((time.perf_counter() - t0) * 1e3)
                model_ms[b].append(res.timings_ms["model"])
    med = {k: statistics.median(v) for k, v in ms.items()}
    mod = {k: statistics.median(v) for k, v in model_ms.items()}
    return med, mod, imgsz, pipes


def _latency(yolo, onnx_path: Path, shape: tuple[int, ...], threads: int) -> tuple[float, float]:
    import torch

    net = copy.deepcopy(yolo.model).fuse(verbose=False).eval()
    x = torch.rand(*shape)
    with torch.no_grad():
        eager = _best(lambda: net(x))
    sess = _session(onnx_path, threads)
    feed = {sess.get_inputs()[0].name: x.numpy()}
    return eager, _best(lambda: sess.run(None, feed))


def _gflops_640(yolo) -> float:
    fused = copy.deepcopy(yolo.model).fuse(verbose=False)
    return float(fused.info(verbose=True, imgsz=640)[3])


def _export_variant(ckpt: Path, tmp: Path, name: str, **kw) -> Path:
    from pickpoint.models import PickpointYOLO

    folder = tmp / name
    folder.mkdir()
    copy_ = folder / ckpt.name
    shutil.copy(ckpt, copy_)
    return Path(PickpointYOLO(str(copy_)).export(format="onnx", verbose=False, **kw))


def main() -> None:
    import onnxruntime as ort
    import torch

    from pickpoint.models import PickpointYOLO, create
    from pickpoint.pipeline import default_weights
    from pickpoint.pipeline.backends.onnx_export import SETTINGS
    from pickpoint.pipeline.backends.onnx_runtime import OnnxYOLO, _cores

    weights = Path(os.environ.get("PICKPOINT_BENCH_WEIGHTS") or default_weights())
    tmp = Path(tempfile.mkdtemp(prefix="pp-bench-backends-"))
    cores = _cores()
    med, mod, imgsz, pipes = _pipeline_section(weights, tmp)
    r_onnx, r_torch = med["onnx"] / med["ref"], med["torch"] / med["ref"]
    print(f"pipeline: ref {med['ref']:.1f} torch {med['torch']:.1f} onnx {med['onnx']:.1f} ms")

    rate = _matmul_gflops()
    h, w = 192 * imgsz // 256, imgsz  # the rect letterbox of a 640x480 frame
    h = -(-h // 32) * 32
    base = PickpointYOLO(str(weights))
    untrained = create("yolov8n-pose-rgbd")
    base_ckpt = tmp / "yolov8n-pose-rgbd.pt"
    untrained.save(base_ckpt)
    models = {
        "StarBL-YOLO (shipped)": (base, pipes["onnx"].model.onnx_path),
        "YOLOv8n-pose-rgbd (baseline)": (
            untrained,
            OnnxYOLO(PickpointYOLO(str(base_ckpt))).onnx_path,
        ),
    }
    rows, floors = [], {}
    for label, (yolo, path) in models.items():
        ch = int(yolo.model.yaml["channels"])
        g640 = _gflops_640(yolo)
        for shape in ((1, ch, 640, 640), (1, ch, h, w)):
            g = g640 * shape[2] * shape[3] / 640**2
            floor = g / rate * 1e3
            eager, onnx = _latency(yolo, path, shape, cores)
            floors[(label, shape[2:])] = (floor, onnx)
            rows.append(
                f"| {label} | {shape[2]}x{shape[3]} | {g:.2f} | {eager:.1f} | {onnx:.1f} | "
                f"{floor:.1f} | {eager / floor:.2f} | {onnx / floor:.2f} |"
            )
            print(rows[-1], flush=True)

    # ORT levers on the shipped model at the pipeline's input
    x = np.random.default_rng(0).random((1, 4, h, w), dtype=np.float32)
    dyn = pipes["onnx"].model.onnx_path
    levers = []

    def run(label, sess):
        levers.append((label, _best(lambda: sess.run(None, {sess.get_inputs()[0].name: x}))))
        print(levers[-1], flush=True)

    label = f"backend settings: ORT_ENABLE_ALL, {cores} threads, no spinning, dynamic, onnxslim"
    run(label, _session(dyn, cores))
    run("ORT_ENABLE_BASIC", _session(dyn, cores, ort.GraphOptimizationLevel.ORT_ENABLE_BASIC))
    run("ORT_DISABLE_ALL", _session(dyn, cores, ort.GraphOptimizationLevel.ORT_DISABLE_ALL))
    run("1 thread", _session(dyn, 1))
    run("spinning on", _session(dyn, cores, spinning=True))
    kw = {k: v for k, v in SETTINGS.items() if k != "format"}
    static = _export_variant(weights, tmp, "static", **{**kw, "dynamic": False, "imgsz": [h, w]})
    run(f"static {h}x{w} export", _session(static, cores))
    plain = _export_variant(weights, tmp, "plain", **{**kw, "simplify": False, "imgsz": imgsz})
    run("export without onnxslim", _session(plain, cores))
    shutil.rmtree(tmp, ignore_errors=True)

    best_floor = floors[("StarBL-YOLO (shipped)", (h, w))]
    f640 = floors[("StarBL-YOLO (shipped)", (640, 640))]
    ok = lambda v, t: "reached" if v <= t else "not reached"  # noqa: E731
    lines = [
        f"Machine: {machine()}; {cores} cores for ORT/torch (torch threads "
        f"{torch.get_num_threads()}), onnxruntime {ort.__version__}. Weights: `{weights.name}`, "
        f"imgsz {imgsz}, {N_FRAMES} frames of 640x480 x {REPEAT} interleaved passes, medians. "
        "Command: `python -m benchmarks backends`.",
        "",
        "| path | ms / frame | FPS | ratio to (a) |",
        "|---|---|---|---|",
        f"| (a) Ultralytics `predict(path)` on the 4-channel PNG (reference) | {med['ref']:.1f} | "
        f"{1000 / med['ref']:.1f} | 1.000 |",
        f'| (b) pipeline, `backend="torch"` | {med["torch"]:.1f} | {1000 / med["torch"]:.1f} | '
        f"{r_torch:.3f} |",
        f'| (c) pipeline, `backend="onnx"` | {med["onnx"]:.1f} | {1000 / med["onnx"]:.1f} | '
        f"**{r_onnx:.3f}** |",
        "",
        f"(c)/(a) = **{r_onnx:.3f}** (target <= 0.67: {ok(r_onnx, 0.67)}); (b)/(a) = "
        f"{r_torch:.3f}. Median `model` stage (predict incl. pre/post-processing and NMS): "
        f"torch {mod['torch']:.1f} ms, onnx {mod['onnx']:.1f} ms.",
        "",
        f"Model latency, network only, batch 1, best of {BEST_OF}; fp32 matmul rate "
        f"{rate:.1f} GFLOP/s (NumPy 2048^3, best of 5); floor = fused GFLOPs / that rate.",
        "",
        "| model | input | fused GFLOPs | torch ms | ORT ms | floor ms | torch / floor | "
        "ORT / floor |",
        "|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        f"StarBL-YOLO ORT / floor at the pipeline's input {h}x{w}: "
        f"**{best_floor[1] / best_floor[0]:.2f}**, at 640x640: **{f640[1] / f640[0]:.2f}** "
        f"(target <= 1.5: {ok(best_floor[1] / best_floor[0], 1.5)} / "
        f"{ok(f640[1] / f640[0], 1.5)}).",
        "",
        f"ORT levers (StarBL-YOLO, 1x4x{h}x{w}, best of {BEST_OF}, one change each):",
        "",
        "| variant | ms | vs backend settings |",
        "|---|---|---|",
        *[f"| {k} | {v:.2f} | {v / levers[0][1]:.2f} |" for k, v in levers],
    ]
    write_section("Inference backends", "\n".join(lines))


if __name__ == "__main__":
    main()
