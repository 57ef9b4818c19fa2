"""NMS variants of seed 002 Table 1 and CWD-NMS (Eq. 11), timed against regular NMS.

Candidate sets like a detector's raw output before NMS: 20 ground-truth boxes (20-90 px) in a
640x480 image, candidates drawn around them with corner jitter (sd 8% of the box size, 90% of
the candidates) plus uniform false positives (10%), scores uniform in [0.05, 1], one class,
seed 2027. Timed: ``pickpoint.models.nms.suppress`` per method at IoU 0.5 and the default
``max_det`` 300 (Soft-NMS: sigma 0.5, score floor 0.001), median of 7 calls after one warm-up,
one torch thread (on a shared 2-core machine, two intra-op threads made each small overlap row
~10x slower and the timings erratic).
Regular NMS is one ``torchvision.ops.nms`` call; the other variants are a Python loop that needs
one overlap row per output. Timed is the path ``suppress`` takes here, the vectorised one (every
class has at most ``VECTOR_MAX`` candidates: rows looked up from blocks of ``_BLOCK`` rows, each
block one NumPy evaluation), and, for comparison, the row-wise path (``VECTOR_MAX`` set to 0: one
torchvision call per output, Table 1's "low efficiency"), after checking that both give the same
outputs. No target.
"""

from __future__ import annotations

import numpy as np

from benchmarks._report import machine, timeit, write_section
from pickpoint.models import nms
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


def _rowwise(fn):
    """``fn()`` with every class sent down the row-wise path."""
    bound, nms.VECTOR_MAX = nms.VECTOR_MAX, 0
    try:
        return fn()
    finally:
        nms.VECTOR_MAX = bound


def _same(a, b) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__)


def main() -> None:
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # rows of <= 3000 overlaps gain nothing from intra-op threads
    rows = []
    for n in SIZES:
        boxes, scores = candidates(n)
        for method in NMS_METHODS:
            call = lambda b=boxes, s=scores, m=method: suppress(b, s, m, 0.5)  # noqa: E731
            out = call()
            if not _same(out, _rowwise(call)):
                raise AssertionError(f"{n} candidates, {method}: the two paths disagree")
            t = timeit(call, repeat=7)
            slow = t if method == "regular" else _rowwise(lambda c=call: timeit(c, repeat=7))
            rows.append((n, method, t, slow, len(out)))
            print(
                f"{n} candidates, {method}: {t * 1e3:.2f} ms (row-wise {slow * 1e3:.2f}), "
                f"{len(out)} kept"
            )
    torch.set_num_threads(threads)

    regular = {n: t for n, m, t, _, _ in rows if m == "regular"}
    lines = [
        f"Machine: {machine()}. torch threads: 1 (set by the script). "
        "Command: `make bench` (or `python -m benchmarks nms`).",
        "",
        "| candidates | method | ms per call, vectorised (median of 7) | / regular "
        "| ms per call, row-wise | row-wise / vectorised | outputs |",
        "|---|---|---|---|---|---|---|",
    ]
    for n, method, t, slow, kept in rows:
        lines.append(
            f"| {n} | {method} | {t * 1e3:.2f} | {t / regular[n]:.1f}x | "
            + ("- | -" if method == "regular" else f"{slow * 1e3:.2f} | {slow / t:.1f}x")
            + f" | {kept} |"
        )
    lines += [
        "",
        f"Candidates: {N_OBJECTS} ground-truth boxes (20-90 px) in a 640x480 image, 90% of the "
        "candidates jittered around them (corner sd 8% of the box size), 10% uniform false "
        "positives, scores uniform in [0.05, 1], one class, seed 2027; IoU threshold 0.5, "
        "`max_det` 300. `regular` is one `torchvision.ops.nms` call; `weighted`, `diou`, "
        "`ciou`, `cwd` and `soft` loop in Python over the outputs, each needing one overlap row "
        "against the current best box. The vectorised column is the path `suppress` takes for "
        f"classes of at most `VECTOR_MAX` = {nms.VECTOR_MAX} candidates (all timed sets): the "
        f"rows come from blocks of `_BLOCK` = {nms._BLOCK} rows (the next seeds), each block one "
        "NumPy evaluation of torchvision's formulas op for op (blocks, not the full N x N "
        "matrix, which at 3000 candidates costs more than the row-wise loop). The row-wise "
        "column forces the path taken above `VECTOR_MAX` (one torchvision call per output, "
        "~0.3-0.6 ms of call overhead each: Table 1's \"sequential processing, low "
        'efficiency"); the script checks that both paths give identical outputs. Soft-NMS '
        "drops nothing until a score falls below 0.001, so it runs up to `max_det` iterations. "
        "Timed with one torch thread: each overlap row is a few thousand elements, and with two "
        "intra-op threads on a shared 2-core machine the row-wise loops ran ~10x slower.",
    ]
    write_section("NMS variants (seed 002 Table 1)", "\n".join(lines))


if __name__ == "__main__":
    main()
