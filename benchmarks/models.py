"""Model zoo: CPU latency (PyTorch eager vs ONNX Runtime) and training throughput.

Latency: batch 1 at 640x640, fused eval model in ``torch.no_grad`` vs the Ultralytics ONNX export
(opset default, simplified) in ONNX Runtime's CPU provider, same thread count, best of 7 runs
(the minimum, because the benchmark machine may be shared and contention only adds time).
Training: images/s of the fastest of epochs 2-3 (epoch 1 warms caches) on the same synthetic
4-channel set (32 images at 320 px, batch 8, no workers), each model trained twice in interleaved
order (A B C A B C) and the better run kept, for each model and for stock Ultralytics
``yolov8n-pose`` built from its own YAML (4-channel stem and the data's classes/keypoints).
Targets: ONNX Runtime >= 1.5x faster than eager for ``starbl-yolo``; ``starbl-yolo`` training
throughput >= 0.8x the ``yolov8n-pose`` baseline's.
"""

from __future__ import annotations

import copy
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import yaml

from benchmarks._report import machine, timeit, write_section

LATENCY_MODELS = ["starbl-yolo", "yolov8n-pose-rgbd", "yolo-tmppd", "yolov7-tiny-ctd", "yolo-scm"]
TRAIN_MODELS = ["starbl-yolo", "yolov8n-pose-rgbd"]
IMGSZ = 640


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


def _train_ips(model, data: Path, project: Path, name: str) -> float:
    times: dict[int, float] = {}

    def start(trainer):
        times[trainer.epoch] = time.perf_counter()

    def end(trainer):
        times[trainer.epoch] = time.perf_counter() - times[trainer.epoch]

    model.add_callback("on_train_epoch_start", start)
    model.add_callback("on_train_epoch_end", end)
    kw = dict(
        data=str(data),
        epochs=2,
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
    return n / min(t for epoch, t in times.items() if epoch > min(times))


def main() -> None:
    from ultralytics import YOLO

    from pickpoint.models import create

    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        lat_rows = []
        for name in LATENCY_MODELS:
            eager, onnx = _latency(name, tmp)
            lat_rows.append(
                f"| `{name}` | {eager * 1e3:.1f} | {onnx * 1e3:.1f} | {eager / onnx:.2f}x |"
            )
            print(lat_rows[-1], flush=True)
        data = _dataset(tmp / "data")
        ips: dict[str, float] = {}
        for _ in range(2):  # interleaved A B C A B C, best run kept
            for name in ["yolov8n-pose", *TRAIN_MODELS]:
                model = YOLO("yolov8n-pose.yaml") if name == "yolov8n-pose" else create(name)
                ips[name] = max(ips.get(name, 0.0), _train_ips(model, data, tmp / "runs", name))
                print(name, f"{ips[name]:.2f} img/s", flush=True)
        base = ips["yolov8n-pose"]
        train_rows = [f"| `yolov8n-pose` (stock Ultralytics) | {base:.1f} | 1.00x |"]
        train_rows += [f"| `{n}` | {ips[n]:.1f} | {ips[n] / base:.2f}x |" for n in TRAIN_MODELS]
    body = (
        f"Machine: {machine()}. `python -m benchmarks models` (`benchmarks/models.py`).\n\n"
        f"CPU latency, batch 1 at {IMGSZ}x{IMGSZ}, fused model, best of 7 (target: ONNX Runtime "
        ">= 1.5x faster than eager for `starbl-yolo`):\n\n"
        "| model | PyTorch eager (ms) | ONNX Runtime (ms) | speed-up |\n|---|---|---|---|\n"
        + "\n".join(lat_rows)
        + "\n\nTraining throughput, fastest of epochs 2-3, best of two interleaved runs, 32 "
        "synthetic RGB-D images at 320 px, batch 8, CPU (target: `starbl-yolo` >= 0.8x "
        "`yolov8n-pose`):\n\n"
        "| model | train images/s | vs yolov8n-pose |\n|---|---|---|\n" + "\n".join(train_rows)
    )
    write_section("Models", body)


if __name__ == "__main__":
    main()
