"""Model efficiency as the papers report it: parameters, GFLOPs, weight-file size, latency, FPS.

Parameters and GFLOPs come from Ultralytics' own ``model.info()`` (as seeds 000/001/003 counted
them); latency is measured on the machine at hand and only means something beside a reference
run on the same machine.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from pickpoint.errors import FileFormatError

__all__ = [
    "Complexity",
    "complexity",
    "weight_size_mb",
    "Latency",
    "measure_latency",
    "machine_description",
]


@dataclass(frozen=True)
class Complexity:
    """Parameter count (millions) and GFLOPs at ``imgsz`` as Ultralytics counts them."""

    params_m: float
    gflops: float
    imgsz: int


def complexity(model, imgsz: int = 640) -> Complexity:
    """Complexity of an Ultralytics ``YOLO`` or ``nn.Module`` model, fused (Conv + BN).

    Uses ``ultralytics.utils.torch_utils.get_num_params`` and ``get_flops`` on a fused copy:
    the numbers ``model.info()`` prints after ``fuse()``, as Ultralytics reports at validation
    and as the papers quote them.
    """
    import copy

    from ultralytics.utils.torch_utils import get_flops, get_num_params

    net = copy.deepcopy(getattr(model, "model", model)).eval()
    if hasattr(net, "fuse"):
        net = net.fuse(verbose=False)
    return Complexity(get_num_params(net) / 1e6, float(get_flops(net, imgsz)), imgsz)


def weight_size_mb(path: str | Path) -> float:
    """Size of a weight file in MB (10^6 bytes, as the papers' "model size")."""
    path = Path(path)
    if not path.is_file():
        raise FileFormatError(f"{path}: weight file not found")
    return path.stat().st_size / 1e6


@dataclass(frozen=True)
class Latency:
    """Median latency in milliseconds over ``runs`` calls, and the FPS it implies."""

    median_ms: float
    runs: int

    @property
    def fps(self) -> float:
        return 1000.0 / self.median_ms if self.median_ms > 0 else float("inf")


def measure_latency(fn: Callable[[], object], runs: int = 20, warmup: int = 3) -> Latency:
    """Time ``fn()`` ``runs`` times after ``warmup`` calls; wall clock, median."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1000.0)
    return Latency(statistics.median(times), runs)


def machine_description() -> str:
    """One line naming this machine: CPU model, logical cores, GPU (if any), Python, torch."""
    import os
    import platform

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    text = f"{cpu}, {os.cpu_count()} logical cores, Python {platform.python_version()}"
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is a dependency
        return text
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return f"{text}, torch {torch.__version__}, {gpu}"
