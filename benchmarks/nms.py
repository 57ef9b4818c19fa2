"""NMS variants of seed 002 Table 1 and CWD-NMS (Eq. 11), timed against regular NMS.

Candidate sets like a detector's raw output before NMS: 20 ground-truth boxes (20-90 px) in a
640x480 image, candidates drawn around them with corner jitter (sd 8% of the box size, 90% of
the candidates) plus uniform false positives (10%), scores uniform in [0.05, 1], one class,
seed 2027. Timed: ``pickpoint.models.nms.suppress`` per method at IoU 0.5 and the default
``max_det`` 300 (Soft-NMS: sigma 0.5, score floor 0.001), median of 7 calls after one warm-up,
one torch thread (on a shared 2-core machine, two intra-op threads made each small overlap row
~10x slower and the timings erratic).
Regular NMS is one ``torchvision.ops.nms`` call; the other variants are a Python loop that
computes one overlap row per output, so their cost grows with the number of outputs. No target:
the numbers show what Table 1 calls "low efficiency".
"""

from __future__ import annotations

import numpy as np

from benchmarks._report import machine, timeit, write_section
from pickpoint.models.nms import NMS_METHODS, suppress

SIZES = (300, 3000)
N_OBJECTS = 20
IMAGE_WH = (640, 480)


def candidates(n: int, seed: int = 2027) -> tuple[np.ndarray, np.ndarray]:
    """(n, 4) float32 xyxy candidates around ``N_OBJECTS`` ground-truth boxes, (n,) scores."""
    rng = np.random.default_rng(seed)
    w, h = IMAGE_WH
    size = rng.uniform(20, 90, (N_OBJECTS, 2))
    xy = rng.uniform(0, 1, (N_OBJECTS, 2)) * ([w, h] - size)
    gt = np.concatenate([xy, xy + size], 1)
    n_true = int(0.9 * n)
    pick = rng.integers(0, N_OBJECTS, n_true)
    jitter = rng.normal(0, 0.08, (n_true, 4)) * np.tile(size[pick], 2)
    true = gt[pick] + jitter
    fxy = rng.uniform(0, 1, (n - n_true, 2)) * [w - 90, h - 90]
    false = np.concatenate([fxy, fxy + rng.uniform(20, 90, (n - n_true, 2))], 1)
    boxes = np.concatenate([true, false])
    boxes = np.concatenate([boxes[:, :2], np.maximum(boxes[:, 2:], boxes[:, :2] + 1)], 1)
    return boxes.astype(np.float32), rng.uniform(0.05, 1, n).astype(np.float32)


def main() -> None:
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # rows of <= 3000 overlaps gain nothing from intra-op threads
    rows = []
    for n in SIZES:
        boxes, scores = candidates(n)
        for method in NMS_METHODS:
            t = timeit(lambda b=boxes, s=scores, m=method: suppress(b, s, m, 0.5), repeat=7)
            kept = len(suppress(boxes, scores, method, 0.5))
            rows.append((n, method, t, kept))
            print(f"{n} candidates, {method}: {t * 1e3:.2f} ms, {kept} kept")
    torch.set_num_threads(threads)

    regular = {n: t for n, m, t, _ in rows if m == "regular"}
    lines = [
        f"Machine: {machine()}. torch threads: 1 (set by the script). "
        "Command: `make bench` (or `python -m benchmarks nms`).",
        "",
        "| candidates | method | ms per call (median of 7) | / regular | outputs |",
        "|---|---|---|---|---|",
    ]
    for n, method, t, kept in rows:
        lines.append(f"| {n} | {method} | {t * 1e3:.2f} | {t / regular[n]:.1f}x | {kept} |")
    lines += [
        "",
        f"Candidates: {N_OBJECTS} ground-truth boxes (20-90 px) in a 640x480 image, 90% of the "
        "candidates jittered around them (corner sd 8% of the box size), 10% uniform false "
        "positives, scores uniform in [0.05, 1], one class, seed 2027; IoU threshold 0.5, "
        "`max_det` 300. `regular` is one `torchvision.ops.nms` call; `weighted`, `diou`, "
        "`ciou`, `cwd` and `soft` loop in Python over the outputs, one overlap row against the "
        'current best box per output (Table 1\'s "sequential processing, low efficiency"). '
        "Soft-NMS drops nothing until a score falls below 0.001, so it runs up to `max_det` "
        "iterations. Timed with one torch thread: each overlap row is a few thousand elements, "
        "and with two intra-op threads on a shared 2-core machine the loops ran ~10x slower.",
    ]
    write_section("NMS variants (seed 002 Table 1)", "\n".join(lines))


if __name__ == "__main__":
    main()
