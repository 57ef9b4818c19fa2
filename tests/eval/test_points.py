import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from pickpoint.errors import ShapeError
from pickpoint.eval import (
    Instances,
    clustering_ari,
    detection_counts,
    match_instances,
    point_errors,
    segmentation_iou,
)
from pickpoint.rgbd import Intrinsics, back_project


def _gt():
    boxes = [[0, 0, 100, 100], [200, 0, 300, 100], [0, 200, 100, 300], [400, 400, 500, 500]]
    kp = [[[50, 10]], [[250, 10]], [[50, 210]], [[450, 410]]]
    return Instances(boxes, [0, 0, 1, 1], None, kp, [[True], [True], [True], [False]])


def test_shifted_keypoint_gives_rmse_d():
    gt = _gt()
    d = 7.0
    shift = np.array([d * 0.6, d * 0.8])  # Euclidean length d
    pred = Instances(gt.boxes, gt.classes, np.ones(4), gt.keypoints + shift)
    err = point_errors([pred], [gt])
    assert err.rmse_px == pytest.approx(d)
    assert err.error_px.shape == (3,)  # the invisible keypoint is not scored
    assert err.num_gt == 3
    assert err.within(40) == 1.0 and err.within(5) == 0.0
    counts, edges = err.histogram()
    assert counts.tolist()[:2] == [3, 0] and edges[-1] == np.inf


def test_r2_matches_definition():
    gt = _gt()
    rng = np.random.default_rng(0)
    noise = rng.normal(0, 5, gt.keypoints.shape)
    pred = Instances(gt.boxes, gt.classes, np.ones(4), gt.keypoints + noise)
    err = point_errors([pred], [gt])
    g, p = err.gt_xy, err.pred_xy
    r2 = np.mean([1 - np.sum((g[:, i] - p[:, i]) ** 2) / np.sum((g[:, i] - g[:, i].mean()) ** 2)
                  for i in range(2)])  # fmt: skip
    assert err.r2 == pytest.approx(r2)


def test_pairs_need_class_and_iou():
    gt = _gt()
    wrong_class = Instances(gt.boxes[:1], [1], [0.9], gt.keypoints[:1])
    assert point_errors([wrong_class], [gt]).error_px.size == 0
    loose = Instances([[0, 0, 100, 210]], [0], [0.9], gt.keypoints[:1])  # IoU 0.476
    assert len(match_instances(loose, gt).pred) == 0


def test_missed_box_lowers_recall_by_hand_computed_amount():
    gt = _gt()
    pred_all = Instances(gt.boxes, gt.classes, np.full(4, 0.9))
    assert detection_counts([pred_all], [gt]).recall == 1.0
    pred_miss = pred_all.select(np.array([True, True, True, False]))
    c = detection_counts([pred_miss], [gt])
    assert (c.tp, c.fp, c.fn) == (3, 0, 1) and c.recall == 0.75 and c.precision == 1.0
    assert c.f1 == pytest.approx(2 * 0.75 / 1.75) and c.accuracy == 0.75
    low = Instances(gt.boxes, gt.classes, [0.9, 0.9, 0.1, 0.1])
    assert detection_counts([low], [gt], conf=0.25).recall == 0.5
    only0 = detection_counts([pred_all], [gt], class_ids=[0])
    assert (only0.tp, only0.fn) == (2, 0)


def test_3d_error_after_back_projection():
    intr = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    depth = np.full((480, 640), 600, np.uint16)
    uv = np.array([[320.0, 200.0]])  # corner-origin (Instances' convention)
    xyz = back_project(uv - 0.5, [0.6], intr)  # intrinsics: pixel centres at integers
    gt = Instances([[300, 180, 340, 220]], [0], None, uv[None], None, xyz[None])
    pred = Instances([[300, 180, 340, 220]], [0], [0.9], (uv + [5, 0])[None])
    err = point_errors([pred], [gt], depths_mm=[depth], intrinsics=intr)
    assert err.error_mm.shape == (1,)
    assert err.median_mm == pytest.approx(5 * 600 / 500, abs=1e-6)  # 5 px at 0.6 m, f = 500
    exact = Instances([[300, 180, 340, 220]], [0], [0.9], uv[None])
    err = point_errors([exact], [gt], depths_mm=[depth], intrinsics=intr)
    assert err.median_mm == pytest.approx(0.0, abs=1e-9)  # no half-pixel offset left


def test_pck_counts_unmatched_labelled_points_as_misses():
    boxes = [[0, 0, 40, 40], [100, 0, 140, 40], [200, 0, 240, 40], [300, 0, 340, 40]]
    kp = np.array([[[20.0, 20.0]], [[120.0, 20.0]], [[220.0, 20.0]], [[320.0, 20.0]]])
    gt = Instances(boxes, [0, 0, 0, 0], None, kp, np.ones((4, 1), bool))
    # predictions for the first three only, off by 3, 8 and 15 px
    pkp = kp[:3] + np.array([[[3.0, 0.0]], [[0.0, 8.0]], [[9.0, 12.0]]])
    pred = Instances(boxes[:3], [0, 0, 0], [0.9, 0.8, 0.7], pkp)
    err = point_errors([pred], [gt])
    assert err.num_gt == 4 and err.error_px.tolist() == pytest.approx([3.0, 8.0, 15.0])
    assert (err.pck(5), err.pck(10), err.pck(20)) == (0.25, 0.5, 0.75)
    assert err.pck(3) == 0.25  # <= k
    assert err.within(40) == 1.0  # the matched-only share does not see the miss


def test_ari_equals_sklearn_and_known_values():
    a = [0, 0, 1, 1, 2, 2]
    assert clustering_ari(a, [5, 5, 7, 7, 9, 9]) == 1.0
    b = [0, 0, 1, 1, 1, 2]
    assert clustering_ari(a, b) == pytest.approx(adjusted_rand_score(a, b))
    with pytest.raises(ShapeError):
        clustering_ari(a, b[:-1])


def test_miou_and_fwiou_on_known_masks():
    gt = np.array([[0, 0, 1, 1], [0, 0, 1, 1]])
    pred = np.array([[0, 1, 1, 1], [0, 0, 1, 1]])
    out = segmentation_iou(gt, pred, 2)
    # class 0: inter 3, union 4 -> 0.75; class 1: inter 4, union 5 -> 0.8; freq 0.5 / 0.5
    np.testing.assert_allclose(out["iou"], [0.75, 0.8])
    assert out["miou"] == pytest.approx(0.775) and out["fwiou"] == pytest.approx(0.775)
    gt3 = np.array([0, 0, 0, 1, 255])
    out3 = segmentation_iou(gt3, np.array([0, 0, 1, 1, 0]), 3)
    assert np.isnan(out3["iou"][2]) and out3["iou"][0] == pytest.approx(2 / 3)
    assert out3["fwiou"] == pytest.approx(0.75 * 2 / 3 + 0.25 * 0.5)
