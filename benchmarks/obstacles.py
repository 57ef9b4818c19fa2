"""Obstacle monitor latency per 640x480 frame vs plain references (seed 002 §2.2.1).

Frames: five generated greenhouse aisles (``render_aisle``, seeds 0-4) at the TOF30 resolution.
Timed per frame: pickpoint's ``ObstacleMonitor.update`` (input checks, median filter, cloud,
floor refit, floor colours, masks, components, per-obstacle measures, hysteresis); reference 1,
the organised point cloud alone (``pickpoint.rgbd.point_cloud``); reference 2, the crudest
obstacle detector, ``cv2.connectedComponentsWithStats`` on a plain depth threshold (valid and
nearer than 2 m). The ratios say what the floor model, colour saliency and measurements cost
over those. The seed's platform (Jetson TX1) is not available; absolute times are this machine's.
"""

from __future__ import annotations

import cv2
import numpy as np

from benchmarks._report import machine, timeit, write_section
from pickpoint.rgbd import point_cloud
from pickpoint.robot.obstacles import ObstacleMonitor, render_aisle, tof30_intrinsics


def _threshold_components(depth: np.ndarray) -> int:
    mask = ((depth > 0) & (depth < 2000)).view(np.uint8)
    return cv2.connectedComponentsWithStats(mask, connectivity=8)[0]


def main() -> None:
    intr = tof30_intrinsics()
    frames = [render_aisle(np.random.default_rng(s))[:2] for s in range(5)]
    monitor = ObstacleMonitor(None, intr)

    def run_monitor() -> None:
        for color, depth in frames:
            monitor.reset()
            monitor.update(color, depth)

    t_mon = timeit(run_monitor, repeat=7) / len(frames)
    t_cloud = timeit(lambda: [point_cloud(d, intr) for _, d in frames], repeat=7) / len(frames)
    t_cc = timeit(lambda: [_threshold_components(d) for _, d in frames], repeat=7) / len(frames)
    print(f"monitor {t_mon * 1e3:.1f} ms, point cloud {t_cloud * 1e3:.2f} ms, "
          f"threshold + components {t_cc * 1e3:.2f} ms per frame")  # fmt: skip
    lines = [
        f"Machine: {machine()}. Command: `python -m benchmarks obstacles`. OpenCV threads: "
        f"{cv2.getNumThreads()}.",
        "",
        "| per 640x480 frame | ms | monitor / this |",
        "|---|---|---|",
        f"| `ObstacleMonitor.update` (pickpoint) | {t_mon * 1e3:.1f} | 1.0x |",
        f"| `point_cloud` alone | {t_cloud * 1e3:.2f} | {t_mon / t_cloud:.1f}x |",
        f"| depth < 2 m + `cv2.connectedComponentsWithStats` | {t_cc * 1e3:.2f} | "
        f"{t_mon / t_cc:.1f}x |",
        "",
        "Five generated aisles (seeds 0-4), median of 7 runs. At the AGV's 1 m/s (seed 002 "
        "§2.1.1) the latency is also the distance travelled before the decision: "
        f"{t_mon * 1e3:.0f} ms = {t_mon * 100:.1f} cm of the 1 m red zone. "
        "The references see no floor, colour or size; `docs/obstacles.md` gives what the "
        "monitor's extra work buys (its 200-frame evaluation).",
    ]
    write_section("Obstacle monitor (robot)", "\n".join(lines))


if __name__ == "__main__":
    main()
