"""NMS variants of seed 002 Table 1 and CWD-NMS (Eq. 11): values computed by hand, and the
vectorised path against the row-wise path and against the one-loop-over-all-classes reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from torchvision import ops

from pickpoint.errors import ConfigError, DTypeError, ShapeError
from pickpoint.models import nms
from pickpoint.models.nms import NMS_METHODS, Suppressed, suppress

HARD = ("regular", "weighted", "diou", "ciou", "cwd")  # every method but soft

# Pair P: A = [0,0,10,10] s=0.9, B = [1,0,11,10] s=0.6 (B is A shifted 1 px right).
# intersection 9*10 = 90, union 100 + 100 - 90 = 110 -> IoU = 9/11 = 0.8181...
# centres (5,5), (6,5): d^2 = 1; enclosing box [0,0,11,10]: c^2 = 11^2 + 10^2 = 221
# DIoU = 9/11 - 1/221 = 0.81366; both boxes square -> v = 0 -> CIoU = DIoU.
PAIR = np.array([[0, 0, 10, 10], [1, 0, 11, 10]], np.float32)
PAIR_S = np.array([0.9, 0.6], np.float32)
IOU_P = 9 / 11
DIOU_P = 9 / 11 - 1 / 221


def _close(actual, expected, tol=1e-5):
    np.testing.assert_allclose(np.asarray(actual, np.float64), expected, rtol=tol, atol=tol)


def test_regular_pair_threshold():
    assert suppress(PAIR, PAIR_S, "regular", 0.5).index.tolist() == [0]  # 0.818 > 0.5
    out = suppress(PAIR, PAIR_S, "regular", 0.85)  # 0.818 < 0.85: both kept
    assert out.index.tolist() == [0, 1]
    _close(out.scores, [0.9, 0.6])
    _close(out.boxes, PAIR)


def test_weighted_pair_fusion():
    out = suppress(PAIR, PAIR_S, "weighted", 0.5)
    # W_A = 0.9 * IoU(A, A) = 0.9, W_B = 0.6 * 9/11; sum W = 0.9 + 5.4/11 = 15.3/11
    # x0 = (0.9*0 + 0.6*9/11*1) / (15.3/11) = 5.4/15.3 = 6/17; x1 = (0.9*10 + 0.6*9/11*11) / ... =
    # 10 + 6/17; y0 = 0, y1 = 10 (both boxes share them).
    w_a, w_b = 0.9, 0.6 * IOU_P
    assert w_b / (w_a + w_b) == pytest.approx(6 / 17)
    _close(out.boxes, [[6 / 17, 0, 10 + 6 / 17, 10]])
    _close(out.scores, [0.9])  # score of the seed M = A
    assert out.index.tolist() == [0] and out.classes.tolist() == [0]


def test_cwd_pair_fusion_uses_ciou_weights():
    out = suppress(PAIR, PAIR_S, "cwd", 0.5)
    # Eq. 11: W_A = 0.9 * CIoU(A, A) = 0.9, W_B = 0.6 * CIoU(A, B) = 0.6 * (9/11 - 1/221)
    w_b = 0.6 * DIOU_P  # = 0.488198
    x0 = w_b / (0.9 + w_b)  # = 0.351678, below weighted's 6/17 = 0.352941
    _close(out.boxes, [[x0, 0, 10 + x0, 10]])
    _close(out.scores, [0.9])
    assert out.index.tolist() == [0]
    assert x0 < 6 / 17


def test_soft_pair_decay():
    out = suppress(PAIR, PAIR_S, "soft", sigma=0.5)
    # s_B <- 0.6 * exp(-(9/11)^2 / 0.5) = 0.6 * exp(-1.338843) = 0.6 * 0.262148 = 0.157289
    decayed = 0.6 * math.exp(-(IOU_P**2) / 0.5)
    assert decayed == pytest.approx(0.157289, abs=1e-6)
    _close(out.scores, [0.9, decayed])
    assert out.index.tolist() == [0, 1]
    _close(out.boxes, PAIR)  # soft never moves boxes
    assert suppress(PAIR, PAIR_S, "soft", score_floor=0.2).index.tolist() == [0]  # 0.157 < 0.2
    # iou is unused by soft
    assert suppress(PAIR, PAIR_S, "soft", 0.0).scores.tolist() == out.scores.tolist()


# Corner pair: A = [0,0,10,10] s=0.9, C = [0,0,5,5] s=0.8: IoU = 25/100 = 0.25
# centres (5,5), (2.5,2.5): d^2 = 2.5^2 + 2.5^2 = 12.5; enclosing box = A: c^2 = 200
# DIoU = 0.25 - 12.5/200 = 0.1875; both square -> CIoU = DIoU.
# Concentric pair: A and D = [2.5,2.5,7.5,7.5]: IoU = 0.25 too, d = 0 -> DIoU = 0.25.
CORNER = np.array([[0, 0, 10, 10], [0, 0, 5, 5]], np.float32)
CONCENTRIC = np.array([[0, 0, 10, 10], [2.5, 2.5, 7.5, 7.5]], np.float32)
S2 = np.array([0.9, 0.8], np.float32)


def test_diou_keeps_what_regular_suppresses_centres_far_apart():
    assert ops.distance_box_iou(torch.tensor(CORNER[:1]), torch.tensor(CORNER[1:])).item() == (
        pytest.approx(0.1875, abs=1e-6)
    )
    assert suppress(CORNER, S2, "regular", 0.2).index.tolist() == [0]  # IoU 0.25 > 0.2
    assert suppress(CORNER, S2, "diou", 0.2).index.tolist() == [0, 1]  # DIoU 0.1875 <= 0.2
    # same IoU with coinciding centres: DIoU = IoU = 0.25 > 0.2, suppressed by both
    assert suppress(CONCENTRIC, S2, "regular", 0.2).index.tolist() == [0]
    assert suppress(CONCENTRIC, S2, "diou", 0.2).index.tolist() == [0]


def test_diou_suppresses_what_regular_keeps_through_a_chain():
    # A = [0,0,10,10] .9, B = [0,0,5,5] .8, C = [-1,-1,4,4] .7, threshold 0.2
    # IoU(A,B) = 0.25, DIoU(A,B) = 0.1875 (above); IoU(A,C) = 16/(100+25-16) = 16/109 = 0.147
    # IoU(B,C) = 16/(25+25-16) = 16/34 = 0.4706; d^2(B,C) = 1 + 1 = 2; enclosing [-1,-1,5,5]:
    # c^2 = 72; DIoU(B,C) = 16/34 - 2/72 = 0.4428 > 0.2.
    # regular: A removes B (0.25), C survives A (0.147) and B is gone -> keeps A, C.
    # DIoU: A keeps B (0.1875), keeps C (<= 0.147), then B removes C (0.4428) -> keeps A, B.
    boxes = np.array([[0, 0, 10, 10], [0, 0, 5, 5], [-1, -1, 4, 4]], np.float32)
    scores = np.array([0.9, 0.8, 0.7], np.float32)
    assert suppress(boxes, scores, "regular", 0.2).index.tolist() == [0, 2]
    assert suppress(boxes, scores, "diou", 0.2).index.tolist() == [0, 1]


# Aspect pair: A = [0,0,10,10] s=0.9, E = [0,2.5,10,7.5] s=0.8 (10 x 5, same centre)
# IoU = 50/100 = 0.5, d = 0 -> DIoU = 0.5 ("abnormal when centres coincide", Table 1).
# v = 4/pi^2 (atan(10/10) - atan(10/5))^2 = 0.405285 * (0.785398 - 1.107149)^2 = 0.041956
# alpha = v / (1 - IoU + v) = 0.041956 / 0.541956 = 0.077416; CIoU = 0.5 - alpha v = 0.496752
ASPECT = np.array([[0, 0, 10, 10], [0, 2.5, 10, 7.5]], np.float32)
V_E = 4 / math.pi**2 * (math.atan(1.0) - math.atan(2.0)) ** 2
CIOU_E = 0.5 - V_E / (0.5 + V_E) * V_E


def test_ciou_differs_from_diou_by_aspect_ratio():
    assert CIOU_E == pytest.approx(0.496752, abs=1e-6)
    got = ops.complete_box_iou(torch.tensor(ASPECT[:1]), torch.tensor(ASPECT[1:])).item()
    assert got == pytest.approx(CIOU_E, abs=1e-6)
    assert suppress(ASPECT, S2, "diou", 0.498).index.tolist() == [0]  # 0.5 > 0.498
    assert suppress(ASPECT, S2, "ciou", 0.498).index.tolist() == [0, 1]  # 0.49675 <= 0.498
    assert suppress(ASPECT, S2, "ciou", 0.49).index.tolist() == [0]


def test_cwd_fuses_aspect_pair_and_weighted_differs():
    # W_A = 0.9, W_E = 0.8 * CIoU = 0.397402; y0 = W_E*2.5 / (0.9 + W_E), y1 = (9 + W_E*7.5) / ...
    w = 0.8 * CIOU_E
    _close(
        suppress(ASPECT, S2, "cwd", 0.3).boxes,
        [[0, 2.5 * w / (0.9 + w), 10, (9 + 7.5 * w) / (0.9 + w)]],
    )
    # weighted: W_E = 0.8 * 0.5 = 0.4; y0 = 1/1.3, y1 = (9 + 3)/1.3
    _close(suppress(ASPECT, S2, "weighted", 0.3).boxes, [[0, 1 / 1.3, 10, 12 / 1.3]])


def test_weighted_fuses_corner_pair_cwd_keeps_both():
    # IoU 0.25 > 0.2 -> weighted cluster {A, C}: W_C = 0.8*0.25 = 0.2, sum W = 1.1
    # x1 = y1 = (0.9*10 + 0.2*5)/1.1 = 10/1.1 = 9.0909; x0 = y0 = 0
    out = suppress(CORNER, S2, "weighted", 0.2)
    _close(out.boxes, [[0, 0, 10 / 1.1, 10 / 1.1]])
    assert out.index.tolist() == [0]
    out = suppress(CORNER, S2, "cwd", 0.2)  # CIoU = 0.1875 <= 0.2: not in the cluster
    assert out.index.tolist() == [0, 1]
    _close(out.boxes, CORNER)
    _close(out.scores, [0.9, 0.8])


@pytest.mark.parametrize("method", NMS_METHODS)
def test_classes_never_interact(method):
    out = suppress(PAIR, PAIR_S, method, 0.5, classes=[0, 1])
    assert out.index.tolist() == [0, 1] and out.classes.tolist() == [0, 1]
    _close(out.boxes, PAIR)
    _close(out.scores, [0.9, 0.6])  # soft: IoU across classes is 0, no decay
    same = suppress(PAIR, PAIR_S, method, 0.5, classes=np.array([3, 3]))
    assert same.classes.tolist() == ([3, 3] if method == "soft" else [3])


@pytest.mark.parametrize("method", NMS_METHODS)
def test_classes_separate_with_negative_coordinates(method):
    # torchvision's batched_nms offsets class k by k * (max coordinate + 1) = k * 11 here, which
    # moves Q = [-11,-11,-1,-1] (class 1) exactly onto P = [0,0,10,10] (class 0): it drops Q.
    # suppress offsets by k * (max - min + 1), so the classes stay apart.
    boxes = np.array([[0, 0, 10, 10], [-11, -11, -1, -1]], np.float32)
    cls = np.array([0, 1])
    b, s = torch.from_numpy(boxes), torch.tensor([0.9, 0.8])
    assert ops.batched_nms(b, s, torch.from_numpy(cls), 0.5).tolist() == [0]
    out = suppress(boxes, [0.9, 0.8], method, 0.5, cls)
    assert out.index.tolist() == [0, 1]
    _close(out.boxes, boxes)
    _close(out.scores, [0.9, 0.8])


@pytest.mark.parametrize("method", NMS_METHODS)
def test_max_det_keeps_best(method):
    boxes = np.array([[10 * i, 0, 10 * i + 5, 5] for i in range(5)], np.float32)  # disjoint
    out = suppress(boxes, [0.1, 0.5, 0.3, 0.9, 0.7], method, max_det=3)
    assert out.index.tolist() == [3, 4, 1]
    _close(out.scores, [0.9, 0.7, 0.5])
    _close(out.boxes, boxes[[3, 4, 1]])


@pytest.mark.parametrize("method", NMS_METHODS)
def test_empty_one_identical(method):
    empty = suppress(np.zeros((0, 4)), np.zeros(0), method)
    assert isinstance(empty, Suppressed) and len(empty) == 0
    assert empty.boxes.shape == (0, 4) and empty.boxes.dtype == np.float32
    assert empty.scores.shape == (0,) and empty.scores.dtype == np.float32
    assert empty.classes.dtype == np.int64 and empty.index.dtype == np.int64
    one = suppress([[1, 2, 3, 4]], [0.7], method, classes=[5])
    assert one.boxes.tolist() == [[1, 2, 3, 4]] and one.classes.tolist() == [5]
    assert one.index.tolist() == [0] and one.scores.tolist() == [np.float32(0.7)]
    same = suppress([[1, 2, 3, 4]] * 3, [0.3, 0.8, 0.5], method)
    _close(same.boxes[0], [1, 2, 3, 4])
    if method == "soft":  # IoU = 1: each taken copy decays the rest by exp(-1/0.5) = e^-2
        assert same.index.tolist() == [1, 2, 0]
        _close(same.scores, [0.8, 0.5 * math.exp(-2), 0.3 * math.exp(-4)])
    else:
        assert same.index.tolist() == [1]
        _close(same.scores, [0.8])


def test_torch_input_equals_numpy():
    rng = np.random.default_rng(1)
    xy = rng.uniform(0, 100, (40, 2))
    boxes = np.concatenate([xy, xy + rng.uniform(5, 40, (40, 2))], 1).astype(np.float32)
    scores = rng.uniform(0, 1, 40).astype(np.float32)
    for method in NMS_METHODS:
        a = suppress(boxes, scores, method)
        b = suppress(torch.from_numpy(boxes), torch.from_numpy(scores), method)
        assert np.array_equal(a.boxes, b.boxes) and np.array_equal(a.index, b.index)


def test_regular_equals_torchvision_batched_nms():
    rng = np.random.default_rng(0)
    n = 600
    xy = rng.uniform(0, 300, (n, 2))
    boxes = np.concatenate([xy, xy + rng.uniform(5, 80, (n, 2))], 1).astype(np.float32)
    scores = rng.uniform(0, 1, n).astype(np.float32)
    classes = rng.integers(0, 3, n)
    for thr in (0.3, 0.5, 0.7):
        want = ops.batched_nms(
            torch.from_numpy(boxes), torch.from_numpy(scores), torch.from_numpy(classes), thr
        )
        got = suppress(boxes, scores, "regular", thr, classes, max_det=n)
        assert got.index.tolist() == want.tolist()
        assert 30 < len(got) < n


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        (
            {"method": "fancy"},
            ConfigError,
            "unknown NMS method 'fancy'; known: regular, weighted, diou, ciou, soft, cwd",
        ),
        ({"iou": 1.5}, ConfigError, r"iou must be in \[0, 1\], got 1.5"),
        ({"iou": -0.1, "method": "regular"}, ConfigError, r"iou must be in \[0, 1\], got -0.1"),
        ({"iou": float("nan")}, ConfigError, r"iou must be in \[0, 1\], got nan"),
        ({"iou": -0.1}, ConfigError, r"cwd \(seed 002 Eq. 11\) needs the threshold T = iou >= 0"),
        ({"method": "soft", "sigma": 0.0}, ConfigError, "sigma .* must be finite and > 0, got 0.0"),
        ({"method": "soft", "score_floor": -1}, ConfigError, "score_floor must be finite and >= 0"),
        ({"max_det": 0}, ConfigError, "max_det must be an integer >= 1, got 0"),
        ({"max_det": 2.5}, ConfigError, "max_det must be an integer >= 1, got 2.5"),
        (
            {"boxes": np.zeros((2, 5))},
            ShapeError,
            r"boxes must be \(N, 4\) xyxy pixels, got shape \(2, 5\)",
        ),
        ({"boxes": np.zeros(4)}, ShapeError, r"got shape \(4,\)"),
        (
            {"scores": [0.5]},
            ShapeError,
            r"scores must be \(N,\) = \(2,\) to match boxes \(2, 4\), got \(1,\)",
        ),
        (
            {"classes": [0, 1, 2]},
            ShapeError,
            r"classes must be \(N,\) = \(2,\) to match boxes \(2, 4\), got \(3,\)",
        ),
        (
            {"boxes": [[0, 0, 1, 1], [0, np.nan, 1, 1]]},
            ShapeError,
            r"boxes must be finite; row 1 is \[0.0, nan, 1.0, 1.0\]",
        ),
        ({"scores": [0.5, np.inf]}, ShapeError, "scores must be finite; index 1 is inf"),
        (
            {"boxes": [[10, 0, 0, 10], [0, 0, 1, 1]]},
            ShapeError,
            r"x1 >= x0 and y1 >= y0; row 0 is \[10.0, 0.0, 0.0, 10.0\]",
        ),
        ({"boxes": [[0, 0, 1, 1], [0, 5, 1, 1]]}, ShapeError, "row 1 is"),
        ({"scores": [0.5, -0.5]}, ShapeError, "scores must be confidences >= 0; index 1 is -0.5"),
        ({"classes": [0, 0.5]}, DTypeError, "classes must be integer labels, got dtype float64"),
    ],
)
def test_errors(kwargs, error, match):
    args = {"boxes": PAIR, "scores": PAIR_S, "method": "cwd", "iou": 0.5} | kwargs
    with pytest.raises(error, match=match):
        suppress(**args)


@st.composite
def _detections(draw):
    n = draw(st.integers(1, 12))
    coord = st.floats(-50, 200, width=32)
    size = st.one_of(st.just(0.0), st.floats(0, 80, width=32))
    x0 = np.array(draw(st.lists(coord, min_size=n, max_size=n)), np.float32)
    y0 = np.array(draw(st.lists(coord, min_size=n, max_size=n)), np.float32)
    w = np.array(draw(st.lists(size, min_size=n, max_size=n)), np.float32)
    h = np.array(draw(st.lists(size, min_size=n, max_size=n)), np.float32)
    scores = np.array(draw(st.lists(st.floats(0, 1, width=32), min_size=n, max_size=n)))
    classes = np.array(draw(st.lists(st.integers(0, 2), min_size=n, max_size=n)))
    return np.stack([x0, y0, x0 + w, y0 + h], 1), scores.astype(np.float32), classes


@given(
    det=_detections(),
    method=st.sampled_from(NMS_METHODS),
    iou=st.floats(0, 1),
    max_det=st.integers(1, 12),
)
def test_outputs_stay_in_hull_and_below_best_score(det, method, iou, max_det):
    boxes, scores, classes = det
    out = suppress(boxes, scores, method, iou, classes, max_det=max_det)
    assert 1 <= len(out) <= min(max_det, len(boxes)) or (method == "soft" and len(out) == 0)
    assert len(set(out.index.tolist())) == len(out)
    assert np.array_equal(out.classes, classes[out.index])
    assert np.all(np.diff(out.scores) <= 0)  # sorted by descending score
    assert np.all(out.scores <= scores.max()) and np.all(out.scores <= scores[out.index])
    for box, c in zip(out.boxes, out.classes, strict=True):
        own = boxes[classes == c]  # fused boxes stay inside the hull of their own class
        tol = 1e-4 * (1 + np.abs(own).max())
        assert box[0] >= own[:, 0].min() - tol and box[1] >= own[:, 1].min() - tol
        assert box[2] <= own[:, 2].max() + tol and box[3] <= own[:, 3].max() + tol
        assert box[2] >= box[0] - tol and box[3] >= box[1] - tol


@given(det=_detections(), method=st.sampled_from(NMS_METHODS), iou=st.floats(0.05, 0.95))
def test_classes_are_processed_independently(det, method, iou):
    boxes, scores, classes = det
    out = suppress(boxes, scores, method, iou, classes, max_det=100)
    for c in np.unique(classes):
        rows = np.nonzero(classes == c)[0]
        alone = suppress(boxes[rows], scores[rows], method, iou, max_det=100)
        mine = out.classes == c
        assert np.array_equal(rows[alone.index], out.index[mine])
        np.testing.assert_allclose(alone.boxes, out.boxes[mine], rtol=1e-6, atol=1e-4)
        np.testing.assert_allclose(alone.scores, out.scores[mine], rtol=1e-6)


def test_docstring_example_runs():
    import doctest

    import pickpoint.models.nms as nms

    assert doctest.testmod(nms).failed == 0


def _reference(boxes, scores, method, thr, classes, max_det=300, sigma=0.5, floor=0.001):
    """The loops as first written: one loop over all classes (offset apart), one torchvision
    overlap row per output. Returns (index, scores, fused boxes or None), float64."""
    b, s = np.asarray(boxes, np.float64), np.asarray(scores, np.float64)
    label = np.unique(classes, return_inverse=True)[1].reshape(-1)
    span = float(b.max() - b.min()) + 1.0
    geo = torch.from_numpy(b - b.min() + (label.astype(np.float64) * span)[:, None])
    raw, ts = torch.from_numpy(b), torch.from_numpy(s)
    seeds, out = [], []
    if method == "soft":
        ts = ts.clone()
        alive = torch.nonzero(ts >= floor).flatten()
        while alive.numel() and len(seeds) < max_det:
            j = int(torch.argmax(ts[alive]))
            m = alive[j]
            seeds.append(int(m))
            out.append(float(ts[m]))
            rest = torch.cat([alive[:j], alive[j + 1 :]])
            iou = ops.box_iou(geo[m][None], geo[rest])[0].nan_to_num(0.0)
            ts[rest] = ts[rest] * torch.exp(-(iou**2) / sigma)
            alive = rest[ts[rest] >= floor]
        return np.asarray(seeds, np.int64), np.asarray(out), None
    overlap = {"weighted": ops.box_iou, "diou": ops.distance_box_iou}.get(method)
    overlap = overlap or ops.complete_box_iou
    remaining = torch.argsort(ts, descending=True, stable=True)
    while remaining.numel() and len(seeds) < max_det:
        m = remaining[0]
        row = overlap(geo[m][None], geo[remaining])[0].nan_to_num(0.0)
        row[0] = 1.0
        member = row > thr
        member[0] = True
        seeds.append(int(m))
        idx = remaining[member]
        w = ts[idx] * row[member]
        total = w.sum()
        out.append((w[:, None] * raw[idx]).sum(0) / total if total > 0 else raw[m])
        remaining = remaining[~member]
    fused = torch.stack(out).numpy() if method in ("weighted", "cwd") else None
    return np.asarray(seeds, np.int64), s[seeds], fused


def _candidate_set(rng, n, n_classes, degenerate):
    """Jittered copies of a few objects plus clutter; ``degenerate``: a coarse grid, so exact
    duplicates, shared edges, zero-width / zero-area boxes and tied scores are common."""
    centre = rng.uniform(0, 300, (4, 2))[rng.integers(0, 4, n)]
    wh = rng.uniform(2, 80, (n, 2))
    xy = np.where(
        rng.random((n, 1)) < 0.8, centre + rng.normal(0, 6, (n, 2)), rng.uniform(-40, 300, (n, 2))
    )
    scores = rng.uniform(0, 1, n)
    if degenerate:
        xy, wh, scores = np.round(xy / 8) * 8, np.round(wh / 8) * 8, np.round(scores * 6) / 6
    boxes = np.concatenate([xy, xy + wh], 1).astype(np.float32)
    return boxes, scores.astype(np.float32), rng.integers(0, n_classes, n)


def _same(a, b):
    for field in ("boxes", "scores", "classes", "index"):
        x, y = getattr(a, field), getattr(b, field)
        assert x.dtype == y.dtype and np.array_equal(x, y), field


@pytest.mark.parametrize("method", [m for m in NMS_METHODS if m != "regular"])
@pytest.mark.parametrize("n", [1, 9, 80, 400])
def test_vectorised_equals_rowwise_and_reference(method, n, monkeypatch):
    rng = np.random.default_rng([n, NMS_METHODS.index(method)])
    for n_classes, degenerate, thr, max_det in [
        (1, False, 0.5, 300),
        (2, True, 0.0, 300),
        (3, False, 0.7, 300),
        (3, True, 0.3, 7),
        (1, True, 1.0, 300),
    ]:
        boxes, scores, classes = _candidate_set(rng, n, n_classes, degenerate)
        args = (boxes, scores, method, thr, classes)
        fast = suppress(*args, max_det=max_det)
        index, ref_scores, ref_boxes = _reference(*args, max_det=max_det)
        assert np.array_equal(fast.index, index)
        assert np.array_equal(fast.scores, ref_scores.astype(np.float32))
        want = boxes[index] if ref_boxes is None else ref_boxes.astype(np.float32)
        assert np.array_equal(fast.boxes, want)  # also the fused sums, to the float32 bit
        assert np.array_equal(fast.classes, classes[index])
        for bound in (0, np.bincount(classes).max() - 1):  # all / the largest class row-wise
            monkeypatch.setattr(nms, "VECTOR_MAX", bound)
            _same(suppress(*args, max_det=max_det), fast)
        monkeypatch.undo()


def test_vectorised_blocks_do_not_change_results(monkeypatch):
    boxes, scores, classes = _candidate_set(np.random.default_rng(7), 300, 2, False)
    want = {m: suppress(boxes, scores, m, 0.5, classes) for m in NMS_METHODS}
    for block in (1, 5, 1000):
        monkeypatch.setattr(nms, "_BLOCK", block)
        for method in NMS_METHODS:
            _same(suppress(boxes, scores, method, 0.5, classes), want[method])


@given(det=_detections(), method=st.sampled_from(NMS_METHODS), iou=st.floats(0, 1))
def test_vectorised_equals_rowwise_small(det, method, iou):
    boxes, scores, classes = det
    fast = suppress(boxes, scores, method, iou, classes, max_det=12)
    bound, nms.VECTOR_MAX = nms.VECTOR_MAX, 0
    try:
        slow = suppress(boxes, scores, method, iou, classes, max_det=12)
    finally:
        nms.VECTOR_MAX = bound
    _same(fast, slow)
    if method != "regular":  # regular is torchvision's nms, compared with batched_nms above
        index, _, _ = _reference(boxes, scores, method, iou, classes, max_det=12)
        assert np.array_equal(fast.index, index)


@pytest.mark.parametrize("kind", ["iou", "diou", "ciou"])
def test_vectorised_overlaps_are_torchvisions_bits(kind):
    rng = np.random.default_rng(3)
    for degenerate in (False, True):
        boxes = _candidate_set(rng, 200, 1, degenerate)[0].astype(np.float64)
        rows = nms._Rows(kind, boxes, rowwise=False)
        r, cols = [0, 5, 17, 199], np.arange(200)
        rows.fill(np.ones(200, bool), r)
        t = torch.from_numpy(boxes)
        want = nms._OVERLAP[kind](t[r], t).nan_to_num(0.0).numpy()
        got = np.stack([rows.cache[p][1] for p in r])
        assert np.array_equal(got, want) and all(np.array_equal(rows.cache[p][0], cols) for p in r)
