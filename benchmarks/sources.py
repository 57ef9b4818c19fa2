"""Frame-source reading speed: ROS recordings vs the PNG folder path, same frames.

Same 640x480 synthetic frames (``SceneGenerator`` seed 2029) written as a PNG folder
(``<i>_color.png`` + 16-bit ``<i>_depth.png``, what ``pickpoint synth`` writes) and as
recordings made with ``rosbags``: ROS 2 mcap, ROS 2 sqlite3 and ROS 1 bags of raw ``rgb8`` +
``16UC1`` images (what realsense-ros records by default), and an mcap of ``CompressedImage``
jpeg colour + ``compressedDepth`` png depth. Timed: ``open_source`` (for a recording, the
first pass over the headers that pairs the frames) plus iterating and ``load()``-ing every
frame, from the page cache, best of ``REPEAT``. Reference: the PNG folder. Target: a raw
recording reads at least as fast as the PNG folder (ratio of frames/s >= 1).
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

from benchmarks._report import machine, write_section

N_FRAMES = 30
REPEAT = 3


def _read_all(path: Path) -> tuple[float, float, int]:
    """(seconds to open, seconds to open and load every frame, frames)."""
    from pickpoint.rgbd.sources import open_source

    t0 = time.perf_counter()
    src = open_source(path)
    t1 = time.perf_counter()
    n = 0
    for item in src:
        item.load()
        n += 1
    return t1 - t0, time.perf_counter() - t0, n


def main() -> None:
    from tests.rgbd import bagwriter as bw

    from pickpoint.data.synth import SceneGenerator

    tmp = Path(tempfile.mkdtemp(prefix="pp-bench-sources-"))
    try:
        gen = SceneGenerator(seed=2029)
        frames = [gen.frame(i).rgbd_frame() for i in range(N_FRAMES)]
        intr = frames[0].rig.color
        folder = tmp / "pngs"
        folder.mkdir()
        for i, f in enumerate(frames):
            f.save(folder / f"{i:04d}_color.png", folder / f"{i:04d}_depth.png")
        frames[0].rig.save(folder / "rig.yaml")
        stamps = [1_700_000_000 * 10**9 + i * 33_333_333 for i in range(N_FRAMES)]

        def rec(**kw):
            return bw.Recording([f.color for f in frames], stamps, [f.depth for f in frames],
                                [s + 2_000_000 for s in stamps], info=intr, **kw)  # fmt: skip

        paths = {
            "PNG folder (colour PNG + 16-bit depth PNG), reference": folder,
            "ROS 2 mcap, raw rgb8 + 16UC1": bw.write(tmp / "mcap", rec(), "mcap"),
            "ROS 2 sqlite3, raw rgb8 + 16UC1": bw.write(tmp / "sqlite", rec(), "sqlite3"),
            "ROS 1 bag, raw rgb8 + 16UC1": bw.write(tmp / "ros1.bag", rec(), "ros1"),
            "ROS 2 mcap, jpeg + compressedDepth png": bw.write(
                tmp / "mcapc", rec(color_encoding="jpeg", depth_encoding="cd16"), "mcap"
            ),
        }
        sizes = {
            k: sum(p.stat().st_size for p in ([v] if v.is_file() else v.iterdir()))
            for k, v in paths.items()
        }
        best: dict[str, tuple[float, float]] = {}
        for _ in range(REPEAT):  # interleaved, so that machine noise hits every path alike
            for name, path in paths.items():
                t_open, t_all, n = _read_all(path)
                assert n == N_FRAMES, (name, n)
                prev = best.get(name, (float("inf"), float("inf")))
                best[name] = (min(prev[0], t_open), min(prev[1], t_all))
        ref = N_FRAMES / best[next(iter(paths))][1]
        lines = [
            f"Machine: {machine()}. {N_FRAMES} synthetic frames of {intr.width}x{intr.height} "
            f"(colour + depth), page cache warm, best of {REPEAT}. Command: "
            "`python -m benchmarks sources`.",
            "",
            "| source | MB | open (pairing pass) ms | frames/s (open + load all) | ratio vs PNG |",
            "|---|---|---|---|---|",
        ]
        for name in paths:
            t_open, t_all = best[name]
            fps = N_FRAMES / t_all
            lines.append(
                f"| {name} | {sizes[name] / 1e6:.1f} | {t_open * 1e3:.1f} | {fps:.1f} | "
                f"{fps / ref:.2f} |"
            )
            print(f"{name}: open {t_open * 1e3:.1f} ms, {fps:.1f} frames/s, x{fps / ref:.2f}")
        lines += [
            "",
            "A raw recording skips PNG decoding (its pixels are copied out of the message); the "
            "pairing pass reads every colour/depth message once more, headers only.",
        ]
        write_section("Frame sources: recordings vs PNG folder", "\n".join(lines))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
