"""The seed 001 method on hand-made predictions: matching, fallbacks, grasp points, counts, JSON."""

from __future__ import annotations

import doctest
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from ultralytics.engine.results import Results

from pickpoint.errors import ConfigError
from pickpoint.pipeline import HarvestPerception, HarvestResult, PerceptionConfig
from pickpoint.pipeline.methods import FrameInputs, get_method, method_for_model
from pickpoint.pipeline.methods.tmppd import (
    EFFECTOR_POINTS,
    POINT_NAMES,
    TMPPD,
    TMPPDOptions,
    containment,
    match_tomatoes,
)
from pickpoint.pipeline.overlay import OTHER_POINT_COLOUR, POINT_COLOUR, draw_result
from pickpoint.rgbd import CameraRig, Intrinsics

NAMES4 = {0: "tomato_stem", 1: "stem", 2: "tomato", 3: "immature"}
S = 25.5 / math.sqrt(2)  # 0.85 x 30 px at 45 deg
NONE = [0, 0, 0]


def results(rows, kpts, shape=(480, 640)):
    """Ultralytics ``Results``: boxes ``x0 y0 x1 y1 conf cls`` and (N, 4, 3) keypoints."""
    boxes = torch.tensor(rows, dtype=torch.float32).reshape(-1, 6)
    kp = torch.tensor(kpts, dtype=torch.float32).reshape(-1, 4, 3)
    return Results(np.zeros((*shape, 3), np.uint8), path="f.png", names=NAMES4, boxes=boxes,
                   keypoints=kp)  # fmt: skip


# A scene: tomato A in its combined box with a stem box; an immature fruit; tomato B with a stem
# box just above it and no combined box. Detection order is the network's (any order works).
COMBINED_A = ([60, 10, 140, 130, 0.9, 0], [[100, 20, 0.9], [100, 70, 0.9], [100, 100, 0.9],
                                          [100, 130, 0.9]])  # fmt: skip
STEM_A = ([90, 10, 110, 72, 0.8, 1], [[101, 22, 0.95], NONE, NONE, NONE])
TOMATO_A = ([70, 70, 130, 130, 0.95, 2], [NONE, [100, 70, 0.9], [100, 100, 0.9], [100, 130, 0.9]])
IMMATURE = ([300, 100, 360, 160, 0.7, 3], [NONE] * 4)
TOMATO_B = ([400, 200, 460, 260, 0.85, 2], [NONE, [430, 200, 0.9], [430, 230, 0.8],
                                            [430, 260, 0.9]])  # fmt: skip
STEM_B = ([420, 150, 440, 198, 0.6, 1], [[430, 160, 0.8], NONE, NONE, NONE])
SCENE = [COMBINED_A, STEM_A, TOMATO_A, IMMATURE, TOMATO_B, STEM_B]


def scene(*dets):
    return results([d[0] for d in dets], [d[1] for d in dets])


def method(**options) -> TMPPD:
    cfg = PerceptionConfig(keypoint_conf=options.pop("keypoint_conf", 0.5),
                           method_options=options or None)  # fmt: skip
    return get_method("tmppd")(cfg, NAMES4)


def col(name: str) -> int:
    return POINT_NAMES.index(name)


def upright(cx, cy, r=30.0):
    """The named points of an upright fruit of radius r centred at (cx, cy) in a tight box."""
    s = 0.85 * r / math.sqrt(2)
    return {"calyx": [cx, cy - r], "centre": [cx, cy], "bottom": [cx, cy + r],
            "k5": [cx + 0.85 * r, cy], "k6": [cx - 0.85 * r, cy], "grasp_1": [cx, cy + 0.85 * r],
            "grasp_2": [cx + s, cy + s], "grasp_3": [cx - s, cy + s]}  # fmt: skip


def test_registered_with_its_points_primary_and_the_model_yaml_names_it():
    cls = get_method("tmppd")
    assert cls is TMPPD and cls.primary_point == "centre" and cls.needs_frame
    assert cls.point_names == ("cut", "calyx", "centre", "bottom", "k5", "k6", "grasp_1",
                               "grasp_2", "grasp_3")  # fmt: skip
    assert set(EFFECTOR_POINTS) == {"direct_grasp", "three_finger", "suction_scissors",
                                    "grasp_and_cut"}  # fmt: skip
    assert EFFECTOR_POINTS["grasp_and_cut"] == ("grasp_1", "grasp_2", "grasp_3", "cut")
    assert all(set(p) <= set(POINT_NAMES) for p in EFFECTOR_POINTS.values())


def test_the_docstring_examples_hold():
    from pickpoint.pipeline.methods import tmppd_matching

    result = doctest.testmod(tmppd_matching, verbose=False)
    assert result.attempted >= 4 and result.failed == 0


def test_options_and_bad_values_are_named():
    o = TMPPDOptions()
    assert (o.inset, o.contain_min, o.stem_gap, o.effector, o.geometry) == (
        0.85, 0.7, 0.25, "grasp_and_cut", "cone")  # fmt: skip
    with pytest.raises(ConfigError, match="unknown tmppd method options bogus; known: .*inset"):
        TMPPDOptions.from_mapping({"bogus": 1})
    with pytest.raises(ConfigError, match=r"inset: expected \(0.0, 1.0\], got 0"):
        TMPPDOptions(inset=0)
    with pytest.raises(ConfigError, match="effector: expected one of direct_grasp, .*got 'claw'"):
        TMPPDOptions(effector="claw")
    with pytest.raises(ConfigError, match=r"stem_gap: expected \[0.0, 10.0\], got -1"):
        TMPPDOptions(stem_gap=-1)
    assert method(inset=0.5).options.inset == 0.5


def test_model_checks_refuse_other_keypoint_counts_and_class_names():
    m = method()
    m.check_model(SimpleNamespace(task="pose", model=SimpleNamespace(kpt_shape=[4, 3])), "ok")
    with pytest.raises(ConfigError, match=r"4 keypoints .*; m1 has kpt_shape \[1, 3\]"):
        m.check_model(SimpleNamespace(task="pose", model=SimpleNamespace(kpt_shape=[1, 3])), "m1")
    with pytest.raises(ConfigError, match="needs a 'pose' model"):
        m.check_model(SimpleNamespace(task="detect", model=SimpleNamespace()), "det")
    bad = get_method("tmppd")(PerceptionConfig(), {0: "0", 1: "1", 2: "2", 3: "3"})
    with pytest.raises(ConfigError, match="missing tomato_stem, stem, tomato, immature"):
        bad.check_model(SimpleNamespace(task="pose", model=SimpleNamespace(kpt_shape=[4, 3])), "u")
    assert m.pickable_ids == (2,)


def test_containment_and_hungarian_matching_beat_greedy():
    c = np.array([[0, 0, 100, 100], [50, 0, 150, 100]], float)
    t = np.array([[55, 10, 105, 60], [60, 10, 110, 60]], float)
    np.testing.assert_allclose(containment(t, c), [[0.9, 1.0], [0.8, 1.0]])
    # greedy (tomato 0 first) would take c1 (1.0) and leave tomato 1 with c0 (0.8): sum 1.8;
    # the assignment maximises the sum: 0.9 + 1.0
    comb, stem = match_tomatoes(t, c, np.zeros((0, 4)), np.zeros((2, 2)))
    assert comb.tolist() == [0, 1] and stem.tolist() == [-1, -1]
    # contain_min 0.85: tomato 1 fits c1 only; greedy would give tomato 0 c1 and leave tomato 1
    # without a box, the assignment matches both
    comb, _ = match_tomatoes(t, c, np.zeros((0, 4)), np.zeros((2, 2)), contain_min=0.85)
    assert comb.tolist() == [0, 1]
    # a pair below contain_min is never matched
    comb, _ = match_tomatoes(t[1:], c[:1], np.zeros((0, 4)), np.zeros((1, 2)), contain_min=0.85)
    assert comb.tolist() == [-1]


def test_stem_by_gap_only_within_stem_gap_tomato_heights():
    t = np.array([[400, 200, 460, 260]], float)  # 60 px high
    top = np.array([[430, 200]], float)
    near = np.array([[420, 150, 440, 185]], float)  # 15 px above: 0.25 heights
    far = np.array([[420, 150, 440, 184]], float)  # 16 px: 0.267
    assert match_tomatoes(t, np.zeros((0, 4)), near, top)[1].tolist() == [0]
    assert match_tomatoes(t, np.zeros((0, 4)), far, top)[1].tolist() == [-1]
    assert match_tomatoes(t, np.zeros((0, 4)), far, top, stem_gap=0.3)[1].tolist() == [0]
    # two tomatoes, two stems: each the nearest, one-to-one
    t2 = np.array([[0, 100, 60, 160], [100, 100, 160, 160]], float)
    stems = np.array([[120, 60, 140, 95], [20, 60, 40, 98]], float)
    _, stem = match_tomatoes(t2, np.zeros((0, 4)), stems, np.array([[30, 100], [130, 100]]))
    assert stem.tolist() == [1, 0]


def test_scene_targets_points_counts_and_attributes():
    out = method().postprocess(scene(*SCENE))
    assert out.class_id.tolist() == [2, 3, 2]  # tomato A, immature, tomato B; stems consumed
    np.testing.assert_allclose(out.confidence, [0.95, 0.7, 0.85])
    np.testing.assert_array_equal(out.xyxy[1], [300, 100, 360, 160])
    assert out.counts == {"immature": 1, "pickable": 2}
    # tomato A: its own skeleton, the cut from the combined box
    a, b = out.points_xy[0], out.points_xy[2]
    np.testing.assert_allclose(a[col("cut")], [100, 20])
    for name, xy in upright(100, 100).items():
        np.testing.assert_allclose(a[col(name)], xy, atol=1e-4, err_msg=name)
    # tomato B: no combined box; the cut from the stem box 2 px above its calyx
    np.testing.assert_allclose(b[col("cut")], [430, 160])
    for name, xy in upright(430, 230).items():
        np.testing.assert_allclose(b[col(name)], xy, atol=1e-4, err_msg=name)
    # the immature fruit gets no point at all
    assert np.isnan(out.points_xy[1]).all() and np.isnan(out.points_conf[1]).all()
    # confidences: the keypoints' own; derived points the least of p2, p3, p4
    np.testing.assert_allclose(out.points_conf[0], [0.9] * 9)
    np.testing.assert_allclose(out.points_conf[2, :4], [0.8, 0.9, 0.8, 0.9])
    np.testing.assert_allclose(out.points_conf[2, 4:], [0.8] * 5)
    assert out.attributes["ripeness"].tolist() == [1, 0, 1]
    np.testing.assert_allclose(out.attributes["x_combined_conf"], [0.9, np.nan, np.nan])
    np.testing.assert_allclose(out.attributes["x_stem_conf"], [0.8, np.nan, 0.6])
    assert np.isnan(out.attributes["diameter_m"]).all()  # no depth given
    assert out.actionable.tolist() == [True, False, True]
    assert out.attributes["x_effector_ready"].tolist() == [1, 0, 1]


def test_fallbacks_combined_skeleton_and_stem_cut():
    # tomato A's centre keypoint is unsure (0.3 < 0.5): the combined box's centre is taken;
    # the combined box's pedicel is unsure: the stem box's is taken
    comb = ([60, 10, 140, 130, 0.9, 0], [[100, 20, 0.2], [100, 70, 0.9], [102, 98, 0.7],
                                         [100, 130, 0.9]])  # fmt: skip
    tom = ([70, 70, 130, 130, 0.95, 2], [NONE, [100, 70, 0.9], [100, 100, 0.3], [100, 130, 0.6]])
    out = method().postprocess(scene(comb, STEM_A, tom))
    p, c = out.points_xy[0], out.points_conf[0]
    np.testing.assert_allclose(p[col("cut")], [101, 22])
    np.testing.assert_allclose(p[col("centre")], [102, 98])
    np.testing.assert_allclose(p[col("bottom")], [100, 130])  # the tomato's own (0.6 >= 0.5)
    np.testing.assert_allclose(c[:4], [0.95, 0.9, 0.7, 0.6])
    np.testing.assert_allclose(c[4:], [0.6] * 5)
    # with keypoint_conf 0.65 the bottom comes from the combined box too (0.9)
    out = method(keypoint_conf=0.65).postprocess(scene(comb, STEM_A, tom))
    np.testing.assert_allclose(out.points_conf[0, col("bottom")], 0.9)
    # nothing confident enough anywhere: no cut, no centre, no grasp points, not actionable
    out = method(keypoint_conf=0.99).postprocess(scene(comb, STEM_A, tom))
    assert np.isnan(out.points_xy[0]).all() and out.actionable.tolist() == [False]


def test_effector_choice_decides_actionable_when_the_cut_is_hidden():
    lone = ([70, 70, 130, 130, 0.95, 2], TOMATO_A[1])  # no combined box, no stem: no cut
    for effector, ready in (("grasp_and_cut", False), ("suction_scissors", False),
                            ("three_finger", True), ("direct_grasp", True)):  # fmt: skip
        out = method(effector=effector).postprocess(scene(lone))
        assert np.isnan(out.points_xy[0, col("cut")]).all()
        assert out.actionable.tolist() == [ready], effector
        assert out.attributes["x_effector_ready"].tolist() == [int(ready)]


def test_keypoints_outside_the_box():
    # bottom 8 px below the box: reported clipped onto the box edge, grasp points as upright
    tom = ([70, 70, 130, 130, 0.95, 2], [NONE, [100, 66, 0.9], [100, 100, 0.9], [100, 138, 0.9]])
    out = method().postprocess(scene(COMBINED_A, tom))
    for name, xy in upright(100, 100).items():
        np.testing.assert_allclose(out.points_xy[0, col(name)], xy, atol=1e-4, err_msg=name)
    # a centre outside the box: reported as predicted, but no grasp points
    off = ([70, 70, 130, 130, 0.95, 2], [NONE, [100, 40, 0.9], [100, 60, 0.9], [100, 120, 0.9]])
    out = method().postprocess(scene(COMBINED_A, off))
    np.testing.assert_allclose(out.points_xy[0, col("centre")], [100, 60])
    np.testing.assert_allclose(out.points_xy[0, col("calyx")], [100, 70])  # clipped
    assert np.isnan(out.points_xy[0, 4:]).all() and np.isnan(out.points_conf[0, 4:]).all()
    assert out.actionable.tolist() == [False]


def test_empty_frames_and_frames_of_stems_only():
    empty = method().postprocess(results(np.zeros((0, 6)), np.zeros((0, 4, 3))))
    assert empty.points_xy.shape == (0, 9, 2)
    assert empty.counts == {"immature": 0, "pickable": 0}
    stems = method().postprocess(scene(COMBINED_A, STEM_A))
    assert len(stems.class_id) == 0 and stems.counts == {"immature": 0, "pickable": 0}


def sphere_depth(k: Intrinsics, z_c: float, r: float, background_mm: int = 900) -> np.ndarray:
    """Depth (mm) of a sphere of radius r (m) centred on the optical axis at z_c (m)."""
    v, u = np.mgrid[0 : k.height, 0 : k.width].astype(np.float64)
    d = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    b = d[..., 2] * z_c
    disc = b**2 - (z_c**2 - r * r)
    z = np.where(disc > 0, (b - np.sqrt(np.maximum(disc, 0))) * d[..., 2], background_mm / 1e3)
    return np.rint(z * 1000).astype(np.uint16)


def test_diameter_from_the_box_and_the_depth():
    k = Intrinsics(600.0, 600.0, 319.5, 239.5, 640, 480)
    depth = sphere_depth(k, 0.5, 0.03)  # a 60 mm tomato 0.5 m ahead
    h = 600 * math.tan(math.asin(0.03 / 0.5))  # its image half-width: 36.06 px
    tom = ([320 - h, 240 - h, 320 + h, 240 + h, 0.9, 2],
           [NONE, [320, 240 - h, 0.9], [320, 240, 0.9], [320, 240 + h, 0.9]])  # fmt: skip
    frame = FrameInputs(None, depth, CameraRig.from_intrinsics(k))
    out = method().postprocess(scene(tom), frame=frame)
    assert out.attributes["diameter_m"][0] == pytest.approx(0.060, abs=2e-4)


@pytest.fixture(scope="module")
def tmppd_model():
    """A randomly initialised yolo-tmppd (n scale) with the tomato task's class names."""
    import pickpoint.models as pm

    torch.manual_seed(0)
    model = pm.create("yolo-tmppd", scale="n")
    model.model.names = dict(NAMES4)
    return model


def test_driver_back_projects_every_point_and_orders_the_pickable_tomatoes(tmppd_model, rig):
    assert method_for_model(tmppd_model) == "tmppd"  # the YAML's `method:` key
    p = HarvestPerception(tmppd_model, rig, config=PerceptionConfig(keypoint_conf=0.5))
    assert p.method.name == "tmppd" and p.point_names == POINT_NAMES
    depth = np.full((480, 640), 600, np.uint16)
    depth[:, 400:] = 450  # tomato B stands nearer
    res = p.postprocess(scene(*SCENE), depth, rig, 640, 480, "f")
    assert res.method == "tmppd" and res.primary_point == "centre"
    assert res.order.tolist() == [1, -1, 0]  # nearest first; the immature fruit has no place
    assert res.counts == {"immature": 1, "pickable": 2}
    assert res.pickable.tolist() == [True, False, True]
    # pinhole f = 500, c = 319.5, 239.5; corner-origin pixel (100, 125.5) at 0.6 m
    g1 = res.point("grasp_1")["xyz_camera"][0]
    np.testing.assert_allclose(g1, [(99.5 - 319.5) * 0.6 / 500, (125 - 239.5) * 0.6 / 500, 0.6])
    c = res.xyz_camera[0]
    np.testing.assert_allclose(c, [-0.264, -0.168, 0.6], atol=1e-9)
    assert res.distance_m[0] == pytest.approx(math.sqrt(0.264**2 + 0.168**2 + 0.36), abs=1e-6)
    np.testing.assert_allclose(res.points_depth_m[2, :], 0.45)  # every point of B measured
    assert np.isnan(res.points_xyz_camera[1]).all()
    assert res.depth_m[1] == pytest.approx(0.6)  # the immature fruit: its box depth (filter)
    assert np.isfinite(res.attributes["diameter_m"]).all()  # a flat "fruit", still a number
    # strict JSON: missing points are null, and the document reads back the same
    doc = res.to_dict()
    text = json.dumps(doc, allow_nan=False)  # raises on any NaN / inf number
    immature = doc["targets"][1]
    assert immature["points"]["cut"]["xy"] in (None, [None, None])
    assert HarvestResult.from_dict(json.loads(text)).to_dict() == doc
    # the overlay: the primary point (centre) as the red cross, the grasp points as yellow discs
    vis = draw_result(np.zeros((480, 640, 3), np.uint8), res)
    assert tuple(vis[100, 100]) == POINT_COLOUR and tuple(vis[125, 100]) == OTHER_POINT_COLOUR


def test_driver_with_a_hidden_cut_keeps_the_target_out_of_the_order(tmppd_model, rig):
    lone = ([70, 70, 130, 130, 0.95, 2], TOMATO_A[1])
    p = HarvestPerception(tmppd_model, rig, config=PerceptionConfig(keypoint_conf=0.5))
    depth = np.full((480, 640), 600, np.uint16)
    res = p.postprocess(scene(lone, TOMATO_B, STEM_B), depth, rig, 640, 480, "f")
    assert res.order.tolist() == [-1, 0]  # the lone tomato has no cut for grasp_and_cut
    assert np.isfinite(res.xyz_camera[0]).all()  # but its centre is still located
    json.dumps(res.to_dict(), allow_nan=False)
    p3 = HarvestPerception(
        tmppd_model, rig,
        config=PerceptionConfig(keypoint_conf=0.5, method_options={"effector": "three_finger"}),
    )  # fmt: skip
    res = p3.postprocess(scene(lone, TOMATO_B, STEM_B), depth, rig, 640, 480, "f")
    # both ordered; same depth, B nearer the optical axis: 0.614 m against 0.677 m
    assert res.order.tolist() == [1, 0]
    want = [math.hypot(0.264, 0.168, 0.6), math.hypot(0.132, 0.012, 0.6)]
    np.testing.assert_allclose(res.distance_m, want, rtol=1e-6)


def test_one_fruit_seen_as_two_stages_is_counted_once():
    from pickpoint.pipeline.methods.tmppd import ripeness_duplicates

    boxes = np.array([[0, 0, 40, 40], [1, 0, 40, 41], [100, 0, 140, 40], [100, 0, 120, 40.0]])
    conf = np.array([0.5, 0.8, 0.9, 0.7])
    ripe = np.array([True, False, True, False])
    # pair 0/1: IoU 39*40 / (1600 + 1599 - 1560) = 0.952 -> the immature (0.8) wins;
    # pair 2/3: IoU 800 / 1600 = 0.5 < 0.7 -> both kept
    assert ripeness_duplicates(boxes, conf, ripe, 0.7).tolist() == [False, True, True, True]
    assert ripeness_duplicates(boxes, conf, ripe, 1.0).all()
    assert ripeness_duplicates(boxes, conf, ripe, 0.45).tolist() == [False, True, True, False]


def test_min_conf_is_the_models_operating_point():
    from pickpoint.errors import ConfigError as CE
    from pickpoint.pipeline.methods.tmppd import TMPPDOptions

    assert TMPPDOptions.from_mapping({"min_conf": 0.25}).min_conf == 0.25
    assert TMPPDOptions().min_conf is None
    with pytest.raises(CE, match=r"min_conf: expected \(0.0, 1.0\], got 0"):
        TMPPDOptions(min_conf=0)

    class Model:
        def predict(self, x, **kw):
            self.kw = kw
            return ["r"]

    from pickpoint.pipeline import PerceptionConfig
    from pickpoint.pipeline.methods.tmppd import TMPPD

    names = dict(enumerate(("tomato_stem", "stem", "tomato", "immature")))
    m, model = TMPPD(PerceptionConfig(conf=0.4), names), Model()
    m.predict(model, np.zeros((4, 4, 3), np.uint8), 320)
    assert model.kw["conf"] == 0.4
    m = TMPPD(PerceptionConfig(conf=0.4, method_options={"min_conf": 0.15}), names)
    m.predict(model, np.zeros((4, 4, 3), np.uint8), 320)
    assert model.kw["conf"] == 0.15 and model.kw["imgsz"] == 320


def test_yield_counts_only_the_fruit_inside_the_working_distance(tmppd_model, rig):
    p = HarvestPerception(tmppd_model, rig, config=PerceptionConfig(keypoint_conf=0.5))
    depth = np.full((480, 640), 600, np.uint16)
    depth[:, 400:] = 1500  # tomato B behind the working distance (300-1000 mm)
    res = p.postprocess(scene(*SCENE), depth, rig, 640, 480, "f")
    assert res.dropped_out_of_range == 1
    assert res.counts == {"immature": 1, "pickable": 1}  # the method itself saw 2 pickable
    depth[:, :] = 1500  # nothing in reach: nothing counted
    res = p.postprocess(scene(*SCENE), depth, rig, 640, 480, "f")
    assert res.counts == {"immature": 0, "pickable": 0} and len(res) == 0


def test_a_trained_models_operating_point_is_the_default_and_the_config_wins(tmppd_model, rig):
    yaml = tmppd_model.model.yaml
    yaml["method_options"] = {"min_conf": 0.2}
    try:
        p = HarvestPerception(tmppd_model, rig)
        assert p.method.options.min_conf == 0.2
        cfg = PerceptionConfig(method_options={"min_conf": 0.3, "inset": 0.5})
        p = HarvestPerception(tmppd_model, rig, config=cfg)
        assert (p.method.options.min_conf, p.method.options.inset) == (0.3, 0.5)
        yaml["method_options"] = {"min_conf": 7}
        with pytest.raises(ConfigError, match=r"method_options of the model: tmppd method "
                           r"option min_conf: expected \(0.0, 1.0\], got 7"):  # fmt: skip
            HarvestPerception(tmppd_model, rig)
    finally:
        yaml.pop("method_options")
