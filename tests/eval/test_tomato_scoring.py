"""Scoring seed 001 results against the tomato task's ground truth: hand-built results on a
hand-built scene give hand-computed numbers."""

from __future__ import annotations

import numpy as np
import pytest

from pickpoint.eval.tomato_scoring import score_tomato_results
from pickpoint.pipeline import HarvestResult
from tests.data.test_tomato_task import _frame, _one_tomato_scene

NAMES = {0: "tomato_stem", 1: "stem", 2: "tomato", 3: "immature"}
POINTS = ("cut", "calyx", "centre", "bottom", "grasp_1", "grasp_2", "grasp_3")
NAN = float("nan")


def _result(cls, boxes, cut_xy, cut_xyz, grasp_xy, immature=0) -> HarvestResult:
    n, p = len(cls), len(POINTS)
    xy = np.full((n, p, 2), np.nan)
    xyz = np.full((n, p, 3), np.nan)
    for i in range(n):
        xy[i, 0], xyz[i, 0] = cut_xy[i], cut_xyz[i]
        xy[i, 4:7] = grasp_xy[i]
    return HarvestResult(
        class_id=cls, confidence=[0.9] * n, xyxy=boxes, points_xy=xy,
        points_conf=np.where(np.isnan(xy[..., 0]), np.nan, 0.9),
        points_depth_m=np.full((n, p), np.nan), points_xyz_camera=xyz, points_xyz_base=xyz,
        distance_m=[0.5] * n, order=list(range(n)), point_names=POINTS, primary_point="centre",
        names=NAMES, pickable_ids=(2,), counts={"immature": immature},
    )  # fmt: skip


def test_a_matched_tomato_with_known_errors():
    frame = _frame(_one_tomato_scene())
    from pickpoint.data.tomato_task import tomato_targets
    from tests.data.test_tomato_task import _params

    (t,) = tomato_targets(frame, _params())
    true_p1 = t.uv[0] + 0.5
    # cut point 3 px right and 4 px down of the truth (5 px), 3D 2 mm behind it
    cut_xyz = t.record.keypoints_xyz[0] + [0.0, 0.0, 0.002]
    grasp = [[320.0, 270.0], [300.0, 250.0], [600.0, 20.0]]  # two on the fruit, one far off
    res = _result([2, 0], [list(t.tomato_box), [0, 0, 10, 10]], [true_p1 + [3, 4], [NAN, NAN]],
                  [cut_xyz, [NAN] * 3], [grasp, [[NAN, NAN]] * 3])  # fmt: skip
    s = score_tomato_results([res], [frame]).to_dict()
    # class 0 detections are not tomatoes: the far box is neither a TP nor an FP
    assert (s["tp"], s["fp"], s["fn"]) == (1, 0, 0)
    assert s["precision"] == 1.0 and s["recall"] == 1.0
    assert s["median_cut_error_px_640"] == pytest.approx(5.0, abs=1e-6)
    assert s["median_cut_error_mm"] == pytest.approx(2.0, abs=1e-6)
    assert s["pck10_px_640"] == 1.0 and s["cut_found"] == 1
    assert s["grasp_points"] == 3 and s["grasp_inside_mask"] == pytest.approx(2 / 3, abs=1e-4)
    assert s["grasp_inside_fruit"] == pytest.approx(2 / 3, abs=1e-4)
    # no immature fruit in the scene: nothing to average
    assert s["immature_count_error_mean"] is None


def test_misses_false_positives_and_immature_counts():
    frame = _frame(_one_tomato_scene())
    far = [[500.0, 400.0, 560.0, 460.0]]
    res = _result([2], far, [[NAN, NAN]], [[NAN] * 3], [[[NAN, NAN]] * 3], immature=2)
    s = score_tomato_results([res], [frame]).to_dict()
    assert (s["tp"], s["fp"], s["fn"]) == (0, 1, 1)
    assert s["cut_labelled"] == 0  # only matched tomatoes are scored for their cut point
    assert s["immature_counted"] == 2 and s["immature_true"] == 0
    green = _frame(_one_tomato_scene(stage="green"))
    res3 = _result([], np.zeros((0, 4)), [], [], [], immature=3)
    s = score_tomato_results([res3], [green]).to_dict()
    assert s["immature_true"] == 1 and s["immature_count_error_mean"] == pytest.approx(2.0)
    assert s["pickable_targets"] == 0


def test_a_missing_cut_point_counts_as_a_miss_in_pck():
    frame = _frame(_one_tomato_scene())
    from pickpoint.data.tomato_task import tomato_targets
    from tests.data.test_tomato_task import _params

    (t,) = tomato_targets(frame, _params())
    res = _result([2], [list(t.tomato_box)], [[NAN, NAN]], [[NAN] * 3], [[[NAN, NAN]] * 3])
    s = score_tomato_results([res], [frame]).to_dict()
    assert s["cut_labelled"] == 1 and s["cut_found"] == 0 and s["pck10_px_640"] == 0.0


def test_result_and_frame_counts_must_agree():
    from pickpoint.errors import ShapeError

    with pytest.raises(ShapeError, match="1 results for 0 ground-truth frames"):
        score_tomato_results([object()], [])


def test_a_grasp_point_behind_a_leaf_is_on_the_fruit_but_not_in_its_visible_mask():
    from pickpoint.data.synth.scene import LEAF, Leaflet, Material
    from pickpoint.data.tomato_task import tomato_targets
    from tests.data.test_tomato_task import _params

    scene = _one_tomato_scene()
    il = scene.add_instance(LEAF, Material((0.06, 0.17, 0.03)))  # a blade over the fruit's left
    scene.leaflets.append(Leaflet(il, np.array([-0.04, 0.0, 0.45]), np.array([1.0, 0, 0]),
                                  np.array([0, 1.0, 0]), 0.03, 0.01))  # fmt: skip
    frame = _frame(scene)
    (t,) = tomato_targets(frame, _params())
    # (300, 240): the ray at x = (299.5 - 319.5) / 614.4 = -0.033 at 1 m -> -0.015 m at the
    # leaf's 0.45 m (the blade spans x -0.04..-0.01): hidden; it meets the sphere (r 3 cm)
    grasp = [[300.0, 240.0], [340.0, 240.0], [320.0, 300.0]]  # (320, 300): 60 px below, off
    res = _result([2], [list(t.tomato_box)], [[NAN, NAN]], [[NAN] * 3], [grasp])
    s = score_tomato_results([res], [frame]).to_dict()
    assert s["grasp_inside_mask"] == pytest.approx(1 / 3, abs=1e-4)
    assert s["grasp_inside_fruit"] == pytest.approx(2 / 3, abs=1e-4)
