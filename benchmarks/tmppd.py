"""Seed 001: what each YOLO-TMPPD module costs on the CPU, side by side with YOLOv8s-pose.

Seed 001 Table 5 reports YOLO-TMPPD 12.7 % faster than YOLOv8s-pose on an RTX 4090 (336.2 vs
298.2 FPS). This measures the rows of its Table 4 on this machine's CPU: batch 1, fused eval
model in ``torch.no_grad``, at 320 px (the shipped model's input) and 640 px (the paper's),
the models interleaved round by round and each one's best of 7 kept (the minimum: a shared
machine only adds time). Ratios are against ``yolov8s-pose-tomato`` in the same run.
"""

from __future__ import annotations

import time

import torch

from benchmarks._report import machine, write_section

ROWS = (
    ("yolov8s-pose-tomato", "YOLOv8s-pose (baseline)"),
    ("yolo-tmppd-v1", "v1 +DWConv"),
    ("yolo-tmppd-v2", "v2 +DWConv +CBAM"),
    ("yolo-tmppd-v3", "v3 +DWConv +CARAFE"),
    ("yolo-tmppd", "v4 YOLO-TMPPD"),
)
SIZES = (320, 640)
ROUNDS = 7


def main() -> None:
    from pickpoint.models import create

    nets = {}
    for name, _ in ROWS:
        net = create(name).model.fuse().eval()
        nets[name] = net
    best = {(n, s): float("inf") for n, _ in ROWS for s in SIZES}
    with torch.no_grad():
        for s in SIZES:
            x = torch.rand(1, 3, s, s)
            for net in nets.values():
                net(x)  # warm-up
            for _ in range(ROUNDS):
                for name, net in nets.items():
                    t0 = time.perf_counter()
                    net(x)
                    best[(name, s)] = min(best[(name, s)], time.perf_counter() - t0)
    lines = ["| model | " + " | ".join(f"{s} px (ms) | vs baseline" for s in SIZES) + " |",
             "|---|" + "---|---|" * len(SIZES)]  # fmt: skip
    base = ROWS[0][0]
    for name, label in ROWS:
        cells = [f"{best[(name, s)] * 1e3:.1f} | {best[(name, s)] / best[(base, s)]:.2f}x"
                 for s in SIZES]  # fmt: skip
        lines.append(f"| `{name}` ({label}) | " + " | ".join(cells) + " |")
    body = (
        f"Machine: {machine()}. `python -m benchmarks tmppd` (`benchmarks/tmppd.py`).\n\n"
        "CPU latency of seed 001's Table 4 rows, batch 1, fused model, PyTorch eager, best of "
        f"{ROUNDS} interleaved rounds (seed 001 Table 5 claims YOLO-TMPPD 12.7 % faster than "
        "YOLOv8s-pose on an RTX 4090):\n\n" + "\n".join(lines)
    )
    write_section("Seed 001: YOLO-TMPPD modules on the CPU", body)
    print(body)


if __name__ == "__main__":
    main()
