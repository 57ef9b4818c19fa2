"""Model zoo: CPU latency (PyTorch eager vs ONNX Runtime) and training throughput.

Latency: batch 1 at 640x640, fused eval model in ``torch.no_grad`` vs the Ultralytics ONNX export
(opset default, simplified) in ONNX Runtime's CPU provider, same thread count, best of 7 runs
(the minimum, because the benchmark machine may be shared and contention only adds time).
Training: images/s of the fastest of epochs 2-3 (epoch 1 warms caches) on the same synthetic
4-channel set (32 images at 320 px, batch 8, no workers), each model trained twice in interleaved
order (A B C A B C) and the better run kept, for each model and for stock Ultralytics
``yolov8n-pose`` built from its own YAML (4-channel stem and the data's classes/keypoints).
Training is timed twice per epoch: wall clock and the process's CPU time (``time.process_time``;
with ``workers=0`` the data loading runs in this process too). On a shared machine other jobs
inflate wall time but hardly the CPU time, so the CPU-time ratio is the steadier of the two.
Targets: ONNX Runtime >= 1.5x faster than eager for ``starbl-yolo``; ``starbl-yolo`` training
throughput >= 0.8x the ``yolov8n-pose`` baseline's.

``python -m benchmarks models`` runs both parts; ``PICKPOINT_BENCH_MODELS=train`` (or
``python -m benchmarks.models --train-only``) runs only the training part and keeps the latency
table already in docs/benchmarks.md. Why ``starbl-yolo`` used to train slower, and what changed:
docs/models.md, "Training speed".
"""

from __future__ import annotations

import copy
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import yaml

from benchmarks._report import DOC, machine, timeit, write_section

LATENCY_MODELS = ["starbl-yolo", "yolov8n-pose-rgbd", "yolo-tmppd", "yolov7-tiny-ctd", "yolo-scm"]
TRAIN_MODELS = ["starbl-yolo", "yolov8n-pose-rgbd"]
IMGSZ = 640
#: Interleaved training rounds (A B C A B C A B C); the best run of each model is kept.
TRAIN_ROUNDS = 3


def _dataset(root: Path, n: int = 32, size: int = 320, seed: int = 0) -> Path:
    """Rectangles ("bunches") on a textured background, depth in alpha; YOLO-pose labels."""
    rng = np.random.default_rng(seed)
    for split, count in (("train", n), ("val", 4)):
        (root / "images" / split).mkdir(parents=True, exist_ok=True)
        (root / "labels" / split).mkdir(parents=True, exist_ok=True)
        for i in range(count):
            img = rng.integers(0, 80, size=(size, size, 4), dtype=np.uint8)
            rows = []
            for _ in range(int(rng.integers(1, 4))):
                w, h = (int(v) for v in rng.integers(size // 8, size // 3, size=2))
                x0, y0 = int(rng.integers(0, size - w)), int(rng.integers(0, size - h))
                img[y0 : y0 + h, x0 : x0 + w, :3] = rng.integers(120, 255, size=3)
                img[y0 : y0 + h, x0 : x0 + w, 3] = int(rng.integers(150, 250))
                cls = int(rng.integers(0, 2))
                cx, cy = (x0 + w / 2) / size, (y0 + h / 2) / size
                rows.append(f"{cls} {cx:.5f} {cy:.5f} {w / size:.5f} {h / size:.5f} {cx:.5f} "
                            f"{y0 / size:.5f} {2 if cls == 0 else 0}")  # fmt: skip
            cv2.imwrite(str(root / "images" / split / f"{i:03d}.png"), img)
            (root / "labels" / split / f"{i:03d}.txt").write_text("\n".join(rows) + "\n")
    data = {
        "path": str(root),
        "train": "images/train",
        "val": "images/val",
        "channels": 4,
        "names": {0: "pickable", 1: "non-pickable"},
        "kpt_shape": [1, 3],
        "flip_idx": [0],
    }
    (root / "data.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    return root / "data.yaml"


def _best(fn, repeat: int = 7, warmup: int = 2) -> float:
    """Minimum wall time of ``fn()`` over ``repeat`` runs after ``warmup`` runs."""
    return timeit(fn, repeat, warmup, reduce=min)


def _latency(name: str, tmp: Path) -> tuple[float, float]:
    import onnxruntime as ort
    import torch

    from pickpoint.models import create

    yolo = create(name)
    ch = yolo.model.yaml["channels"]
    net = copy.deepcopy(yolo.model).fuse(verbose=False).eval()
    x = torch.rand(1, ch, IMGSZ, IMGSZ)
    with torch.no_grad():
        eager = _best(lambda: net(x))
    ckpt = tmp / f"{name}.pt"
    yolo.save(ckpt)
    onnx_path = create(str(ckpt)).export(format="onnx", imgsz=IMGSZ, verbose=False)
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = torch.get_num_threads()
    sess = ort.InferenceSession(onnx_path, opts, providers=["CPUExecutionProvider"])
    feed = {sess.get_inputs()[0].name: x.numpy()}
    onnx = _best(lambda: sess.run(None, feed))
    return eager, onnx


def _train_ips(model, data: Path, project: Path, name: str) -> tuple[float, float]:
    """(images per wall second, images per CPU second) of the fastest epoch after the first."""
    times: dict[int, float] = {}
    cpu: dict[int, float] = {}

    def start(trainer):
        times[trainer.epoch] = time.perf_counter()
        cpu[trainer.epoch] = time.process_time()

    def end(trainer):
        times[trainer.epoch] = time.perf_counter() - times[trainer.epoch]
        cpu[trainer.epoch] = time.process_time() - cpu[trainer.epoch]

    model.add_callback("on_train_epoch_start", start)
    model.add_callback("on_train_epoch_end", end)
    kw = dict(
        data=str(data),
        epochs=3,
        imgsz=320,
        batch=8,
        workers=0,
        device="cpu",
        plots=False,
        val=False,
        amp=False,
        project=str(project),
        name=name,
        exist_ok=True,
        verbose=False,
    )
    from pickpoint.models import PickpointYOLO

    if isinstance(model, PickpointYOLO):
        kw["recipe"] = False  # same Ultralytics defaults for every model
    model.train(**kw)
    n = len(model.trainer.train_loader.dataset)
    later = [epoch for epoch in times if epoch > min(times)]
    return n / min(times[e] for e in later), n / min(cpu[e] for e in later)


def _previous_latency_rows() -> list[str]:
    """The latency table rows of the current docs/benchmarks.md "Models" section (train-only)."""
    text = DOC.read_text() if DOC.exists() else ""
    m = re.search(r"^## Models\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    rows = re.findall(r"^\| `[^`]+` \| [\d.]+ \| [\d.]+ \| [\d.]+x \|$", m.group(1) if m else "",
                      re.M)  # fmt: skip
    return rows or ["| (latency not measured in this run) | – | – | – |"]


def main(parts: tuple[str, ...] | None = None) -> None:
    """Run the latency and/or training parts (default: both, or ``PICKPOINT_BENCH_MODELS``)."""
    from ultralytics import YOLO

    from pickpoint.models import create

    if parts is None:
        parts = tuple(os.environ.get("PICKPOINT_BENCH_MODELS", "latency,train").split(","))
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        lat_rows = []
        if "latency" in parts:
            for name in LATENCY_MODELS:
                eager, onnx = _latency(name, tmp)
                lat_rows.append(
                    f"| `{name}` | {eager * 1e3:.1f} | {onnx * 1e3:.1f} | {eager / onnx:.2f}x |"
                )
                print(lat_rows[-1], flush=True)
        else:
            lat_rows = _previous_latency_rows()
        data = _dataset(tmp / "data")
        ips: dict[str, float] = {}
        cps: dict[str, float] = {}
        for _ in range(TRAIN_ROUNDS):  # interleaved A B C A B C ..., best run kept
            for name in ["yolov8n-pose", *TRAIN_MODELS]:
                model = YOLO("yolov8n-pose.yaml") if name == "yolov8n-pose" else create(name)
                wall, cpu = _train_ips(model, data, tmp / "runs", name)
                ips[name] = max(ips.get(name, 0.0), wall)
                cps[name] = max(cps.get(name, 0.0), cpu)
                print(name, f"{wall:.2f} img/s, {cpu:.2f} img/CPU-s", flush=True)
        base, cbase = ips["yolov8n-pose"], cps["yolov8n-pose"]
        train_rows = [
            f"| `yolov8n-pose` (stock Ultralytics) | {base:.1f} | 1.00x | {cbase:.1f} | 1.00x |"
        ]
        train_rows += [
            f"| `{n}` | {ips[n]:.1f} | {ips[n] / base:.2f}x | {cps[n]:.1f} | "
            f"{cps[n] / cbase:.2f}x |"
            for n in TRAIN_MODELS
        ]
    latency_note = "" if "latency" in parts else " (kept from the previous full run)"
    body = (
        f"Machine: {machine()}. `python -m benchmarks models` (`benchmarks/models.py`).\n\n"
        f"CPU latency, batch 1 at {IMGSZ}x{IMGSZ}, fused model, best of 7 (target: ONNX Runtime "
        ">= 1.5x faster than eager for `starbl-yolo`)"
        f"{latency_note}:\n\n"
        "| model | PyTorch eager (ms) | ONNX Runtime (ms) | speed-up |\n|---|---|---|---|\n"
        + "\n".join(lat_rows)
        + f"\n\nTraining throughput, fastest of epochs 2-3, best of {TRAIN_ROUNDS} interleaved "
        "runs, 32 synthetic RGB-D images at 320 px, batch 8, CPU; images per wall second and per "
        "CPU second of this process (target: `starbl-yolo` >= 0.8x `yolov8n-pose`):\n\n"
        "| model | train images/s | vs yolov8n-pose | train images/CPU-s | vs yolov8n-pose |\n"
        "|---|---|---|---|---|\n" + "\n".join(train_rows)
    )
    write_section("Models", body)


if __name__ == "__main__":
    main(("train",) if "--train-only" in sys.argv[1:] else None)
