"""Seed 002 end to end with the shipped YOLOv7-tiny-CTD: driver contract, CLI, parity."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pickpoint.cli import main
from pickpoint.data.synth import SceneGenerator
from pickpoint.eval.fruit_scoring import score_fruit_results
from pickpoint.pipeline import HarvestPerception, PerceptionConfig
from pickpoint.pipeline.weights import default_weights


@pytest.fixture(scope="module")
def scene():
    return SceneGenerator(seed=2026).frame(0)  # the demo's first frame (not a training seed)


@pytest.fixture(scope="module")
def perceive():
    return HarvestPerception("default", config=PerceptionConfig(method="ctd"))


@pytest.fixture(scope="module")
def result(perceive, scene):
    return perceive(scene.rgbd_frame())


def test_default_with_method_ctd_loads_the_shipped_seed_002_model(perceive):
    assert perceive.model_name == "yolov7-tiny-ctd-synth" and perceive.method.name == "ctd"
    assert perceive.encoding.name == "ctd" and perceive.names == {0: "ripe"}
    o = perceive.method.options  # the operating point travels in the weights
    assert o.min_score is not None and o.candidate_conf > 0
    assert (o.input_mode, o.classness, o.nms, o.geometry) == ("patch", "replace", "cwd", "sphere")


def test_every_target_carries_centre_diameter_opening_and_exposure(result, scene):
    assert len(result) > 0 and result.point_names == ("centre",)
    a = result.attributes
    np.testing.assert_allclose(a["gripper_opening_m"], a["diameter_m"] + 0.01, atol=1e-6)
    assert np.all((a["diameter_m"] > 0.015) & (a["diameter_m"] < 0.035))  # 20-30 mm fruit
    assert set(np.unique(a["x_fully_exposed"])) <= {0, 1}
    # the point is the projection of the 3D centre, whose depth is the method's own
    k = scene.intrinsics
    xyz = result.xyz_camera
    ok = np.isfinite(xyz[:, 2])
    u = k.fx * xyz[ok, 0] / xyz[ok, 2] + k.cx + 0.5
    v = k.fy * xyz[ok, 1] / xyz[ok, 2] + k.cy + 0.5
    np.testing.assert_allclose(result.points_xy[ok, 0, 0], u, atol=1e-3)
    np.testing.assert_allclose(result.points_xy[ok, 0, 1], v, atol=1e-3)
    assert result.counts["patches"] >= 1


def test_only_fully_exposed_fruit_enter_the_harvest_order_nearest_first(result):
    seq = result.harvest_sequence
    assert len(seq) > 0
    assert np.all(result.attributes["x_fully_exposed"][seq] == 1)
    not_ordered = np.setdiff1d(np.arange(len(result)), seq)
    assert np.all(result.attributes["x_fully_exposed"][not_ordered] == 0) or np.all(
        ~np.isfinite(result.xyz_camera[not_ordered, 0])
    )
    d = np.linalg.norm(result.xyz_camera[seq], axis=1)
    assert np.all(np.diff(d) >= 0)


def test_the_demo_frame_meets_the_geometry_bars(result, scene):
    s = score_fruit_results([result], [scene])
    assert s.tp >= 5
    assert s.median("diameter_err_mm") <= 2.0 and s.median("centre_err_mm") <= 5.0


def test_json_round_trip_keeps_the_seed_002_attributes(result, tmp_path):
    from pickpoint.pipeline import HarvestResult

    path = tmp_path / "r.json"
    result.to_json(path)
    back = HarvestResult.from_json(path)
    np.testing.assert_allclose(back.attributes["diameter_m"], result.attributes["diameter_m"])
    assert back.method == "ctd"


def test_detect_cli_takes_the_method_and_its_options(scene, tmp_path):
    frame = scene.rgbd_frame()
    d = tmp_path / "in"
    d.mkdir()
    frame.save(d / "a_color.png", d / "a_depth.png")
    frame.rig.save(d / "rig.yaml")
    out = tmp_path / "out"
    rc = main(["detect", str(d), "--out", str(out), "--method", "ctd", "--quiet",
               "--method-option", "input_mode=full", "--method-option", "nms=ciou"])  # fmt: skip
    assert rc == 0
    doc = json.loads((out / "a.json").read_text())
    assert doc["method"] == "ctd" and doc["point_names"] == ["centre"]
    assert doc["counts"]["patches"] == 0  # full-frame mode ran no patches
    rc = main(["detect", str(d), "--out", str(tmp_path / "o2"), "--method", "ctd",
               "--method-option", "nms=bogus"])  # fmt: skip
    assert rc == 2


def test_raw_candidates_then_nms_equal_ultralytics_predict(perceive, scene):
    """Away from the image border (where Ultralytics clips boxes only after its NMS), the
    candidates of :func:`raw_candidates` suppressed by torchvision's NMS are exactly
    Ultralytics' own predictions."""
    import torch
    import torchvision

    from pickpoint.models.candidates import raw_candidates

    x, _, _ = perceive.prepare(scene.rgbd_frame())
    model = perceive.model
    cand = raw_candidates(model, [x], 320, conf=0.25)[0]
    keep = torchvision.ops.nms(torch.from_numpy(cand.boxes), torch.from_numpy(cand.scores), 0.7)
    ours = cand.boxes[keep.numpy()]
    ref = model.predict(x, imgsz=320, conf=0.25, iou=0.7, verbose=False)[0].boxes.xyxy.numpy()
    h, w = x.shape[:2]

    def inner(b):
        b = b[(b[:, 0] > 2) & (b[:, 1] > 2) & (b[:, 2] < w - 2) & (b[:, 3] < h - 2)]
        return b[np.lexsort(b.T[::-1])]

    assert len(inner(ref)) > 3
    np.testing.assert_allclose(inner(ours), inner(ref), atol=1e-3)


def test_shipped_weights_stay_under_the_size_bar():
    assert default_weights("ctd").stat().st_size <= 40 * 1024 * 1024
