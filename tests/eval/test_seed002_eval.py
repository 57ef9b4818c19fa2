"""Seed 002 evaluation: detection metrics on hand-built boxes, fruit scoring, depth lookup."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from pickpoint.data.fruit_task import fruit_targets
from pickpoint.data.synth import SceneGenerator, SynthParams
from pickpoint.errors import FileFormatError, ShapeError
from pickpoint.eval.dataset import SplitData
from pickpoint.eval.fruit_scoring import score_fruit_results
from pickpoint.eval.instances import Instances
from pickpoint.eval.seed002 import NMS_ROWS, detection_metrics, split_depths


def test_detection_metrics_take_the_best_f1_operating_point():
    gt = [Instances(np.array([[0, 0, 10, 10], [20, 20, 30, 30]], float), np.array([0, 0]))]
    pred = [Instances(np.array([[0, 0, 10, 10], [50, 50, 60, 60]], float), np.array([0, 0]),
                      np.array([0.9, 0.8]))]  # fmt: skip
    m = detection_metrics(pred, gt)
    # conf <= 0.80: TP 1, FP 1, FN 1 -> F1 0.5; conf 0.85..0.90: TP 1, FP 0, FN 1 -> F1 2/3
    assert m["conf"] == 0.85
    assert (m["precision"], m["recall"], m["accuracy"]) == (1.0, 0.5, 0.5)
    assert m["f1"] == pytest.approx(2 / 3, abs=1e-4)
    # AP: recall 0.5 reached at precision 1, never more -> 51 of the 101 recall points
    assert m["map50"] == pytest.approx(51 / 101, abs=1e-4)


def test_the_nms_rows_cover_seed_002_table_1_and_the_ctd_post_processing():
    assert [r.nms for r in NMS_ROWS[:6]] == ["regular", "weighted", "diou", "ciou", "soft", "cwd"]
    assert {r.classness for r in NMS_ROWS[:6]} == {"off"}
    assert ("cwd", "replace") in {(r.nms, r.classness) for r in NMS_ROWS}


def test_missing_depth_for_classness_is_named(tmp_path: Path):
    (tmp_path / "images" / "test").mkdir(parents=True)
    (tmp_path / "data.yaml").write_text("test: images/test\nnames: {0: ripe}\n")
    img = tmp_path / "images" / "test" / "a.png"
    split = SplitData([img], [Instances.empty(0)], {0: "ripe"}, (0, 3), 4)
    with pytest.raises(FileFormatError, match=r"raw/a_depth.png: depth of test image a.png not"
                       r" found \(1 of 1 missing\)"):  # fmt: skip
        split_depths(split, tmp_path / "data.yaml")
    (tmp_path / "raw").mkdir()
    (tmp_path / "raw" / "a_depth.png").write_bytes(b"x")
    assert split_depths(split, tmp_path / "data.yaml") == [tmp_path / "raw" / "a_depth.png"]


def _result(boxes, diam, xyz):
    n = len(boxes)
    return SimpleNamespace(
        xyxy=np.asarray(boxes, np.float32).reshape(n, 4), point_names=("centre",),
        primary_point="centre", attributes={"diameter_m": np.asarray(diam, np.float32)},
        points_xyz_camera=np.asarray(xyz, np.float64).reshape(n, 1, 3))  # fmt: skip


def test_fruit_scoring_counts_fully_exposed_targets_and_measures_their_errors():
    params = SynthParams(width=320, height=240)
    frame = SceneGenerator(params, seed=3).frame(0)
    labelled = [t for t in fruit_targets(frame, params) if t.labelled]
    exposed = [t.fruit for t in labelled if t.fully_exposed]
    partial = [t.fruit for t in labelled if not t.fully_exposed]
    assert len(exposed) >= 2 and partial
    hit = exposed[:-1]  # the last exposed fruit is missed
    boxes = [f.box_xyxy for f in hit] + [partial[0].box_xyxy, (0.0, 0.0, 4.0, 4.0)]
    diam = [2 * f.radius_m + 0.001 for f in hit] + [0.02, 0.02]  # 1 mm too wide
    xyz = [np.add(f.center_xyz_m, (0, 0, 0.002)) for f in hit] + [[0, 0, 0.5]] * 2  # 2 mm deep
    s = score_fruit_results([_result(boxes, diam, xyz)], [frame], params)
    assert (s.tp, s.fp, s.fn, s.ignored) == (len(hit), 1, 1, 1)
    np.testing.assert_allclose(s.diameter_err_mm, 1.0, atol=1e-3)
    np.testing.assert_allclose(s.centre_err_mm, 2.0, atol=1e-6)
    d = s.to_dict()
    assert d["recall"] == round(len(hit) / len(exposed), 4)
    assert d["precision"] == round(len(hit) / (len(hit) + 1), 4)
    with pytest.raises(ShapeError, match="1 results for 2 ground-truth frames"):
        score_fruit_results([_result(boxes, diam, xyz)], [frame, frame])
