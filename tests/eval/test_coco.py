import numpy as np
import pytest

from pickpoint.errors import ConfigError, ShapeError
from pickpoint.eval import Instances, average_precision, box_iou, oks
from tests.eval.conftest import make_dataset


def _pycoco(preds, gts, kind, n_classes, n_kpts, sigmas):
    pycocotools = pytest.importorskip("pycocotools")
    del pycocotools
    import contextlib
    import io

    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    images, anns, res = [], [], []
    aid = 1
    for i, (p, g) in enumerate(zip(preds, gts, strict=True)):
        images.append({"id": i + 1, "width": 640, "height": 640})
        for b, c, k, v in zip(g.boxes, g.classes, g.keypoints, g.keypoint_visible, strict=True):
            w, h = b[2] - b[0], b[3] - b[1]
            kp = np.c_[k, np.where(v, 2, 0)].ravel().tolist()
            area = 0.53 * w * h if kind == "keypoints" else w * h
            anns.append({"id": aid, "image_id": i + 1, "category_id": int(c) + 1, "iscrowd": 0,
                         "bbox": [b[0], b[1], w, h], "area": area, "keypoints": kp,
                         "num_keypoints": int(v.sum())})  # fmt: skip
            aid += 1
        for b, c, s, k in zip(p.boxes, p.classes, p.scores, p.keypoints, strict=True):
            r = {"image_id": i + 1, "category_id": int(c) + 1, "score": float(s)}
            if kind == "bbox":
                r["bbox"] = [b[0], b[1], b[2] - b[0], b[3] - b[1]]
            else:
                r["keypoints"] = np.c_[k, np.ones(n_kpts)].ravel().tolist()
            res.append(r)
    cats = [{"id": c + 1, "name": str(c), "keypoints": [str(j) for j in range(n_kpts)]}
            for c in range(n_classes)]  # fmt: skip
    with contextlib.redirect_stdout(io.StringIO()):
        coco = COCO()
        coco.dataset = {"images": images, "annotations": anns, "categories": cats}
        coco.createIndex()
        dt = coco.loadRes(res)
        ev = COCOeval(coco, dt, kind)
        if kind == "keypoints":
            ev.params.kpt_oks_sigmas = np.asarray(sigmas)
        ev.evaluate()
        ev.accumulate()
    prec = ev.eval["precision"][:, :, :, 0, -1]  # (T, R, K) area all, largest maxDets
    ap = np.full((n_classes, prec.shape[0]), np.nan)
    for c in range(n_classes):
        for t in range(prec.shape[0]):
            q = prec[t, :, c]
            if (q > -1).any():
                ap[c, t] = q[q > -1].mean()
    return ap


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_box_ap_agrees_with_pycocotools(seed):
    preds, gts = make_dataset(seed)
    ours = average_precision(preds, gts, "bbox", class_ids=[0, 1])
    ref = _pycoco(preds, gts, "bbox", 2, 1, None)
    np.testing.assert_allclose(ours.ap, ref, atol=0.005)
    assert 0.2 < ours.map50() < 1.0  # a non-trivial case


@pytest.mark.parametrize("seed,n_kpts", [(0, 1), (3, 4)])
def test_keypoint_ap_agrees_with_pycocotools(seed, n_kpts):
    preds, gts = make_dataset(seed, n_kpts=n_kpts)
    sigmas = np.full(n_kpts, 1.0 / n_kpts) if n_kpts == 1 else np.array([0.05, 0.07, 0.1, 0.12])
    ours = average_precision(preds, gts, "keypoints", class_ids=[0, 1], sigmas=sigmas)
    ref = _pycoco(preds, gts, "keypoints", 2, n_kpts, sigmas)
    np.testing.assert_allclose(ours.ap, ref, atol=0.005)


def test_perfect_predictions_score_one(dataset):
    _, gts = dataset
    gts = [Instances(g.boxes, g.classes, None, g.keypoints) for g in gts]  # all visible
    perfect = [Instances(g.boxes, g.classes, np.ones(len(g)), g.keypoints) for g in gts]
    box = average_precision(perfect, gts, "bbox")
    kpt = average_precision(perfect, gts, "keypoints")
    assert box.map50() == 1.0 and box.map50_95() == 1.0
    assert kpt.map50() == 1.0 and kpt.map50_95() == 1.0


def test_hand_computed_ap_with_one_miss_and_one_false_positive():
    gt = Instances([[0, 0, 10, 10], [20, 0, 30, 10]], [0, 0])
    # score 0.9 hits gt 0, score 0.8 is a false positive, gt 1 is missed.
    pred = Instances([[0, 0, 10, 10], [50, 50, 60, 60]], [0, 0], [0.9, 0.8])
    res = average_precision([pred], [gt], "bbox")
    # PR: (r=0.5, p=1) then (r=0.5, p=0.5); recall never passes 0.5 -> 51 of 101 points at p=1.
    assert res.map50() == pytest.approx(51 / 101)
    assert res.num_gt.tolist() == [2]


def test_keypoint_ap_ignores_gt_without_visible_keypoints():
    gt = Instances([[0, 0, 10, 10], [20, 0, 30, 10]], [0, 1], None, [[[5, 5]], [[25, 5]]],
                   [[True], [False]])  # fmt: skip
    pred = Instances([[0, 0, 10, 10], [20, 0, 30, 10]], [0, 1], [0.9, 0.9], [[[5, 5]], [[0, 0]]])
    res = average_precision([pred], [gt], "keypoints", class_ids=[0, 1])
    assert res.map50(0) == 1.0 and np.isnan(res.map50(1)) and res.map50() == 1.0


def test_oks_of_known_offset():
    gt = Instances([[0, 0, 100, 100]], [0], None, [[[50, 50]]])
    d = 20.0
    val = oks(np.array([[[50 + d, 50]]]), gt, np.array([1.0]))
    area = 0.53 * 100 * 100
    assert val[0, 0] == pytest.approx(np.exp(-(d**2) / (2 * area * 4.0)))


def test_box_iou_values():
    iou = box_iou([[0, 0, 10, 10]], [[5, 0, 15, 10], [20, 20, 30, 30], [0, 0, 10, 10]])
    np.testing.assert_allclose(iou, [[50 / 150, 0.0, 1.0]])
    # an inverted box has area 0: it overlaps nothing, and does not shrink the other's union
    np.testing.assert_allclose(box_iou([[10, 10, 0, 0]], [[0, 0, 10, 10]]), [[0.0]])
    np.testing.assert_allclose(box_iou([[0, 0, 10, 10]], [[5, 5, 4, 4]]), [[0.0]])


def test_bad_inputs():
    gt = Instances([[0, 0, 10, 10]], [0])
    with pytest.raises(ShapeError, match="scores"):
        average_precision([gt], [gt])
    with pytest.raises(ShapeError, match="1 prediction sets for 2"):
        average_precision([gt], [gt, gt])
    with pytest.raises(ConfigError, match="kind"):
        average_precision([gt], [gt], "mask")
    with pytest.raises(ShapeError, match=r"\(N, 4\)"):
        Instances([[0, 0, 10]], [0])
    with pytest.raises(ShapeError, match="x1 >= x0"):
        Instances([[10, 0, 0, 10]], [0])
    with pytest.raises(ShapeError, match="classes"):
        Instances([[0, 0, 10, 10]], [0, 1])


def test_strict_sigma_and_seed001_eq2_on_hand_built_points():
    """A 40 x 40 px box (OKS area 0.53 x 1600 = 848): with sigma 1, OKS > 0.5 holds up to
    sqrt(ln 2 x 2 x 4 x 848) = 68.6 px; with sigma 0.035 only up to 2.40 px."""
    from pickpoint.eval.coco import STRICT_SIGMA, oks_share_above
    from pickpoint.eval.experiments import table_metrics

    box = [[0.0, 0.0, 40.0, 40.0]]
    gt = Instances(box, [0], None, [[[20.0, 20.0]]], [[True]])
    off = Instances(box, [0], [0.9], [[[30.0, 20.0]]])  # 10 px off
    assert average_precision([off], [gt], "keypoints").map50(0) == 1.0
    strict = average_precision([off], [gt], "keypoints", sigmas=[STRICT_SIGMA])
    assert strict.map50(0) == 0.0
    near = Instances(box, [0], [0.9], [[[22.0, 20.0]]])  # 2 px off: OKS exp(-4/8.31) = 0.618
    assert average_precision([near], [gt], "keypoints", sigmas=[STRICT_SIGMA]).map50(0) == 1.0
    m, _ = table_metrics([off], [gt])
    assert (m["pp_map50"], m["pp_strict_map50"]) == (1.0, 0.0)
    assert (m["pck5"], m["pck10"], m["pck20"]) == (0.0, 1.0, 1.0)
    # seed 001 Eq. 2: share of predictions with OKS > 0.5 (one prediction has no ground truth)
    three = Instances(box * 3, [0, 0, 1], [0.9, 0.8, 0.7],
                      [[[20.0, 20.0]], [[30.0, 20.0]], [[20.0, 20.0]]])  # fmt: skip
    assert oks_share_above([three], [gt]) == pytest.approx(2 / 3)
    assert oks_share_above([three], [gt], sigmas=[STRICT_SIGMA]) == pytest.approx(1 / 3)
    assert oks_share_above([three], [gt], class_ids=[0]) == 1.0
