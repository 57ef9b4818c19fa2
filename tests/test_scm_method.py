"""The seed 003 method on a drawn scene: fake detections, a fake branch segmenter, depth, 3D."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from ultralytics.engine.results import Results

from pickpoint.errors import ConfigError, ShapeError
from pickpoint.pipeline import HarvestPerception, HarvestResult, PerceptionConfig
from pickpoint.pipeline.methods import FrameInputs, get_method
from pickpoint.pipeline.methods.scm import (
    CLUSTER_NAME,
    SCM,
    NoBranchModelWarning,
    SCMOptions,
    SCMPrediction,
)
from pickpoint.pipeline.methods.scm_picking import PICK_RULES
from pickpoint.rgbd import CameraRig, Intrinsics, RGBDFrame
from pickpoint.rgbd.geometry import back_project

H, W = 480, 640
K = Intrinsics(500.0, 500.0, 319.5, 239.5, W, H)
NAMES = {0: "lychee"}
# cluster A: three fruits under a Y-shaped branch; cluster B: two fruits under one stalk;
# fruit 5: a fruit of the next row, 1.5 m away (beyond the working distance)
FRUITS = [
    [95, 200, 125, 230, 0.9],  # centre (110, 215)
    [135, 200, 165, 230, 0.8],  # centre (150, 215)
    [115, 225, 145, 255, 0.7],  # centre (130, 240)
    [440, 150, 470, 180, 0.6],  # centre (455, 165)
    [470, 160, 500, 190, 0.5],  # centre (485, 175)
    [300, 300, 330, 330, 0.95],
]
RECT_A, RECT_B = [95, 200, 165, 255], [440, 150, 500, 190]


def results(rows=FRUITS) -> Results:
    boxes = torch.tensor([[*r, 0] for r in rows], dtype=torch.float32).reshape(-1, 6)
    return Results(np.zeros((H, W, 3), np.uint8), path="f.png", names=NAMES, boxes=boxes)


def branch_mask() -> np.ndarray:
    """(H, W) uint8 classes: 1 on a Y whose 1-px arms rise from (100, 200) and (160, 200) to
    meet at (130, 170), with a stalk to row 100; and on a stalk x = 470, rows 60..149."""
    m = np.zeros((H, W), np.uint8)
    for d in range(31):
        m[170 + d, 130 - d] = m[170 + d, 130 + d] = 1
    m[100:171, 130] = 1
    m[60:150, 470] = 1
    return m


class FakeSegmenter:
    """The duck-typed interface of ``pickpoint.models.segmentation.Segmenter``."""

    names = {0: "background", 1: "branch"}
    num_classes = 2

    def __init__(self, mask: np.ndarray) -> None:
        self.mask, self.calls = mask, 0

    def predict(self, color_rgb: np.ndarray) -> np.ndarray:
        assert color_rgb.shape == (H, W, 3) and color_rgb.dtype == np.uint8
        self.calls += 1
        return self.mask


def depth_map() -> np.ndarray:
    """Fruit at 500 mm, the far fruit at 1500 mm, branches at 480 mm, background no reading."""
    d = np.zeros((H, W), np.uint16)
    for x0, y0, x1, y1, _ in FRUITS:
        d[y0:y1, x0:x1] = 1500 if x0 == 300 else 500
    d[branch_mask() == 1] = 480
    return d


def method(segmenter=None, **options) -> SCM:
    return SCM(PerceptionConfig(method_options=options or None), dict(NAMES), segmenter)


def frame_inputs() -> FrameInputs:
    return FrameInputs(np.zeros((H, W, 3), np.uint8), depth_map(),
                       CameraRig.from_intrinsics(K))  # fmt: skip


def test_registered_with_its_points_and_adds_the_cluster_class():
    cls = get_method("scm")
    assert cls is SCM and cls.point_names == ("cut", "centre") and cls.primary_point == "cut"
    assert cls.needs_frame and cls.task == "detect"
    names = dict(NAMES)
    m = SCM(PerceptionConfig(), names)
    assert names == {0: "lychee", 1: CLUSTER_NAME} and m.cluster_class_id == 1
    assert m.pickable_ids == (1,) and m.fruit_ids == (0,)


def test_options_defaults_and_bad_values_are_named():
    o = SCMOptions()
    assert (o.grouping, o.space, o.bandwidth_px, o.k, o.priority) == (
        "meanshift", "2d", 40.0, 8, "fruits")  # fmt: skip
    with pytest.raises(ConfigError, match="unknown scm method options bogus; known: .*grouping"):
        SCMOptions.from_mapping({"bogus": 1})
    with pytest.raises(ConfigError, match="grouping: expected one of meanshift, kmeans, got 'x'"):
        SCMOptions(grouping="x")
    with pytest.raises(ConfigError, match=r"bandwidth_px: expected a number in .* got -1"):
        SCMOptions(bandwidth_px=-1)
    with pytest.raises(ConfigError, match=r"k: expected an integer in \[1, 1000\], got 0"):
        SCMOptions(k=0)


def test_clusters_membership_and_cut_points_of_the_drawn_scene():
    seg = FakeSegmenter(branch_mask())
    out = method(seg).postprocess(results(), frame=frame_inputs())
    assert seg.calls == 1  # a bare Results: the frame's colour is segmented here
    # 6 fruits, then 2 clusters; the far fruit (1.5 m) is not grouped
    assert out.class_id.tolist() == [0] * 6 + [1, 1]
    assert out.attributes["cluster_id"].tolist() == [0, 0, 0, 1, 1, -1, -1, -1]
    assert out.clusters[0]["members"] == [0, 1, 2] and out.clusters[1]["members"] == [3, 4]
    assert out.attributes["x_cluster"].tolist() == [-1] * 6 + [0, 1]
    assert out.attributes["x_fruits"].tolist() == [1] * 6 + [3, 2]
    np.testing.assert_allclose(out.xyxy[6:], [RECT_A, RECT_B])
    # A: the arms at rows 200..171 are 2 d apart; they meet in row 170 at x = 130
    # B: the rect's top row 150 is empty; row 149 holds the stalk's foot at x = 470
    np.testing.assert_allclose(out.points_xy[6:, 0], [[130.5, 170.5], [470.5, 149.5]])
    assert out.attributes["x_pick_rule"][6:].tolist() == [PICK_RULES.index("converged")] * 2
    assert np.isnan(out.points_xy[:6, 0]).all() and np.isnan(out.points_xy[6:, 1]).all()
    np.testing.assert_allclose(out.points_xy[0, 1], [110, 215])
    # the cut's depth: the branch pixels' 480 mm, not the empty background around them
    np.testing.assert_allclose(out.points_depth_m[6:, 0], [0.48, 0.48])
    assert out.actionable.tolist() == [False] * 6 + [True, True]
    assert out.confidence[6] == pytest.approx((0.9 + 0.8 + 0.7) / 3)
    assert out.attributes["x_priority"][6:].tolist() == [0, 1]  # 3 fruits before 2
    assert out.counts == {"fruits": 6, "clusters": 2}
    np.testing.assert_allclose(out.clusters[1]["xyz_camera"][2], 0.5)


def test_3d_grouping_and_kmeans_give_the_same_clusters_here():
    seg = FakeSegmenter(branch_mask())
    for opts in ({"space": "3d"}, {"grouping": "kmeans", "k": 2}):
        out = method(seg, **opts).postprocess(results(), frame=frame_inputs())
        assert out.attributes["cluster_id"].tolist() == [0, 0, 0, 1, 1, -1, -1, -1], opts


def test_a_small_bandwidth_splits_and_the_bandwidth_scales_with_the_width():
    seg = FakeSegmenter(branch_mask())
    # 40 px at 640 px width; at a reference width of 2560 it is 10 px: every fruit alone
    out = method(seg, bandwidth_ref_width_px=2560).postprocess(results(), frame=frame_inputs())
    assert out.counts["clusters"] == 5


def test_without_a_segmenter_clusters_have_no_cut_and_it_says_so():
    m = method(branch_model="off")
    with pytest.warns(NoBranchModelWarning, match="no branch model"):
        out = m.postprocess(results(), frame=frame_inputs())
    assert out.attributes["x_pick_rule"][6:].tolist() == [PICK_RULES.index("no_segmentation")] * 2
    assert not out.actionable.any() and np.isnan(out.points_xy[6:, 0]).all()


def test_empty_frames_and_a_wrong_mask_size():
    out = method(FakeSegmenter(branch_mask())).postprocess(results([]), frame=frame_inputs())
    assert len(out.class_id) == 0 and out.points_xy.shape == (0, 2, 2)
    assert out.counts == {"fruits": 0, "clusters": 0}
    with pytest.raises(ShapeError, match=r"returned a \(10, 10\) mask for a \(480, 640\)"):
        method(FakeSegmenter(np.zeros((10, 10), np.uint8))).postprocess(
            results(), frame=frame_inputs())  # fmt: skip


def fake_model(res: Results) -> SimpleNamespace:
    """What ``HarvestPerception`` reads of an Ultralytics model, returning ``res``."""
    net = SimpleNamespace(yaml={"channels": 3, "input_encoding": "rgb", "method": "scm"})
    return SimpleNamespace(model=net, names=dict(NAMES), task="detect",
                           predict=lambda x, **kw: [res])  # fmt: skip


def test_the_driver_back_projects_the_cut_and_keeps_the_clusters_valid():
    rig = CameraRig.from_intrinsics(K)
    p = HarvestPerception(fake_model(results()), rig)
    assert isinstance(p.method, SCM)
    seg = FakeSegmenter(branch_mask())
    p.method.segmenter = seg
    frame = RGBDFrame(np.zeros((H, W, 3), np.uint8), depth_map(), rig, "f")
    res = p(frame)
    assert seg.calls == 1 and isinstance(res, HarvestResult)
    assert res.method == "scm" and res.names == {0: "lychee", 1: CLUSTER_NAME}
    # the far fruit is dropped by the working distance; 5 fruits and 2 clusters remain
    assert res.dropped_out_of_range == 1 and res.counts == {"fruits": 5, "clusters": 2}
    assert res.class_id.tolist() == [0] * 5 + [1, 1]
    assert [c["members"] for c in res.clusters] == [[0, 1, 2], [3, 4]]
    # cut of A at (130.5, 170.5), depth 0.48 m: the pixel centre (130, 170) back-projected
    x, y = (130 - 319.5) * 0.48 / 500, (170 - 239.5) * 0.48 / 500
    np.testing.assert_allclose(res.xyz_camera[5], [x, y, 0.48], atol=1e-6)
    expect = back_project(np.array([[470.0, 149.0]]), np.array([0.48]), K)[0]
    np.testing.assert_allclose(res.xyz_camera[6], expect, atol=1e-6)
    # only the clusters are ordered (nearest cut first: B's is nearer the optical axis)
    assert res.order[:5].tolist() == [-1] * 5 and sorted(res.order[5:].tolist()) == [0, 1]
    assert math.isnan(res.distance_m[0])  # fruits have no cut point
    assert res.point("centre")["depth_m"][0] == pytest.approx(0.5)
    doc = res.to_dict()
    assert HarvestResult.from_dict(doc).clusters == res.clusters


def test_harvest_order_follows_the_cluster_priority():
    out = method(FakeSegmenter(branch_mask())).postprocess(results(), frame=frame_inputs())
    xyz = np.zeros((len(out.class_id), 3))
    xyz[6:, 2] = [0.6, 0.4]  # B nearer, but A has more fruit
    cand = out.actionable.copy()
    assert method().harvest_order(out, cand, xyz).tolist() == [-1] * 6 + [0, 1]
    assert method(priority="framework").harvest_order(out, cand, xyz) is None


def test_predict_runs_the_detector_at_min_conf_and_segments_the_colour():
    seen = {}

    def predict(x, **kw):
        seen.update(kw)
        return [results()]

    model = SimpleNamespace(predict=predict)
    seg = FakeSegmenter(branch_mask())
    m = method(seg, min_conf=0.3)
    bgr = np.zeros((H, W, 3), np.uint8)
    pred = m.predict(model, bgr, 640, frame=FrameInputs(None, None, None))
    assert isinstance(pred, SCMPrediction) and seen["conf"] == 0.3 and seg.calls == 1
    assert pred.branch_mask.dtype == bool and pred.branch_mask.sum() == (branch_mask() == 1).sum()


def test_the_branch_class_comes_from_the_segmenters_names_and_the_model_path_from_options():
    seg = FakeSegmenter(branch_mask() * 2)  # class 2 is the branch here
    seg.names = ["background", "leaf", "branch"]
    out = method(seg).postprocess(results(), frame=frame_inputs())
    np.testing.assert_allclose(out.points_xy[6:, 0], [[130.5, 170.5], [470.5, 149.5]])
    assert method(seg, branch_class=1).branch_class(seg) == 1
    assert method(branch_model="off").branch_model_path() is None
    assert str(method(branch_model="w/seg.pt").branch_model_path()) == "w/seg.pt"


def test_a_cut_depth_far_from_the_clusters_fruit_falls_back_to_their_depth():
    """The branches read 480 mm, 20 mm in front of their fruit (500 mm): the cut keeps the
    branch's depth (source 0). Read 1500 mm instead (the background seen through a thin
    branch), they are 1 m behind the fruit, beyond ``cut_depth_max_offset_m`` 0.2: the cut takes
    the median depth of the cluster's fruit, 0.5 m (source 1)."""
    out = method(FakeSegmenter(branch_mask())).postprocess(results(), frame=frame_inputs())
    np.testing.assert_allclose(out.points_depth_m[6:, 0], [0.48, 0.48])
    assert out.attributes["x_cut_depth_source"].tolist() == [-1] * 6 + [0, 0]
    far = frame_inputs()
    far.depth_mm[branch_mask() == 1] = 1500
    out = method(FakeSegmenter(branch_mask())).postprocess(results(), frame=far)
    np.testing.assert_allclose(out.points_depth_m[6:, 0], [0.5, 0.5])
    assert out.attributes["x_cut_depth_source"].tolist() == [-1] * 6 + [1, 1]
    # with a larger tolerance the branch's own (wrong) reading stays
    out = method(FakeSegmenter(branch_mask()), cut_depth_max_offset_m=2.0).postprocess(
        results(), frame=far)  # fmt: skip
    np.testing.assert_allclose(out.points_depth_m[6:, 0], [1.5, 1.5])
