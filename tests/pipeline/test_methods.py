"""Methods: the registry, a method defined outside pickpoint, and StarBL on the generic driver."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pickpoint.cli import main
from pickpoint.data.synth import SceneGenerator
from pickpoint.errors import ConfigError
from pickpoint.pipeline import HarvestPerception, HarvestResult, PerceptionConfig
from pickpoint.pipeline.methods import (
    METHODS,
    Method,
    MethodOutput,
    get_method,
    method_for_model,
    register_method,
)
from pickpoint.rgbd import CameraRig, Intrinsics, RGBDFrame
from pickpoint.rgbd.toyscene import ToyScene, render_toy_scene
from tests.pipeline.conftest import fake_results

REFERENCE_V1 = Path(__file__).parent / "data" / "starbl_reference_v1.json"
REFERENCE = Path(__file__).parent / "data" / "starbl_reference_v2.json"


class CentrePoint(Method):
    """A method from outside pickpoint: every box gets its centre as point ``centre`` and its
    top-centre as point ``top``; boxes wider than 50 px count as one cluster."""

    name = "test-centre"
    point_names = ("centre", "top")
    primary_point = "centre"
    task = "pose"
    cites = "a test"

    def postprocess(self, pred):
        boxes = pred.boxes
        n = 0 if boxes is None else len(boxes)
        if n == 0:
            return MethodOutput.empty(2)
        xyxy = boxes.xyxy.cpu().numpy()
        centre = np.stack([(xyxy[:, 0] + xyxy[:, 2]) / 2, (xyxy[:, 1] + xyxy[:, 3]) / 2], 1)
        top = np.stack([(xyxy[:, 0] + xyxy[:, 2]) / 2, xyxy[:, 1] + 1.0], 1)
        wide = np.flatnonzero(xyxy[:, 2] - xyxy[:, 0] > 50).tolist()
        return MethodOutput(
            boxes.cls.cpu().numpy(),
            boxes.conf.cpu().numpy(),
            xyxy,
            np.stack([centre, top], 1),
            np.ones((n, 2)),
            counts={"boxes": n},
            clusters=[{"id": 0, "members": wide}] if wide else [],
        )


def test_registry_refuses_bad_methods_and_names_the_known_ones():
    assert "starbl" in METHODS
    with pytest.raises(ConfigError, match=r"unknown method 'nope'; registered: \[.*'starbl'"):
        get_method("nope")

    class Dup(CentrePoint):
        name = "dup"
        point_names = ("a", "a")

    with pytest.raises(ConfigError, match="point_names must be unique"):
        register_method(Dup)

    class NoPrimary(CentrePoint):
        name = "noprimary"
        primary_point = "elsewhere"

    with pytest.raises(ConfigError, match="primary_point 'elsewhere' is not one of"):
        register_method(NoPrimary)
    with pytest.raises(ConfigError, match="not a pickpoint Method"):
        register_method(dict)
    with pytest.raises(ConfigError, match="cannot import"):
        get_method("tests.pipeline.nowhere:Thing")


def test_method_from_outside_runs_through_the_driver(untrained, rig):
    cls = get_method("tests.pipeline.test_methods:CentrePoint")  # imported and registered
    assert cls.name == "test-centre" and METHODS["test-centre"] is cls
    depth = np.full((480, 640), 600, np.uint16)
    depth[:, 400:] = 450
    p = HarvestPerception(untrained, rig, method="test-centre")
    assert p.point_names == ("centre", "top") and p.method.name == "test-centre"
    pred = fake_results([[100, 50, 160, 150, 0.9, 0], [420, 50, 460, 150, 0.8, 1]],
                        [[[0, 0, 0.1]], [[0, 0, 0.1]]])  # fmt: skip
    res = p.postprocess(pred, depth, rig, 640, 480, "f")
    assert res.method == "test-centre" and res.point_names == ("centre", "top")
    np.testing.assert_allclose(res.points_xy[0], [[130, 100], [130, 51]])
    np.testing.assert_allclose(res.points_depth_m[:, 0], [0.6, 0.45])
    # both points of target 0 back-projected at their own depth, pixel centres
    np.testing.assert_allclose(res.points_xyz_camera[0, 1, 2], 0.6)
    assert res.counts == {"boxes": 2} and res.clusters[0]["members"] == [0]
    assert res.order.tolist() == [0, -1]  # only class 0 is pickable
    doc = res.to_dict()
    assert set(doc["targets"][0]["points"]) == {"centre", "top"}
    assert HarvestResult.from_dict(doc).to_dict() == doc


def test_config_and_model_choose_the_method(untrained, rig):
    yaml = untrained.model.yaml
    assert yaml["method"] == "starbl" and method_for_model(untrained) == "starbl"
    p = HarvestPerception(untrained, rig, config=PerceptionConfig(method="test-centre"))
    assert p.method.name == "test-centre"
    try:
        yaml["method"] = "test-centre"
        assert method_for_model(untrained) == "test-centre"
        assert HarvestPerception(untrained, rig).method.name == "test-centre"
        del yaml["method"]  # a checkpoint from before methods: one-keypoint pose -> starbl
        assert method_for_model(untrained) == "starbl"
    finally:
        yaml["method"] = "starbl"


def test_a_method_that_needs_another_task_is_refused(untrained, rig):
    class DetectOnly(CentrePoint):
        name = "test-detect-only"
        task = "detect"

    register_method(DetectOnly)
    with pytest.raises(ConfigError, match="needs a 'detect' model"):
        HarvestPerception(untrained, rig, method="test-detect-only")


def test_detect_cli_method_flag_takes_an_outside_method(tmp_path, capsys):
    intr = Intrinsics(400.0, 400.0, 159.5, 119.5, 320, 240)
    color, depth, _ = render_toy_scene(ToyScene(), intr)
    d = tmp_path / "frames"
    d.mkdir()
    RGBDFrame(color, depth).save(d / "a_color.png", d / "a_depth.png")
    CameraRig.from_intrinsics(intr).save(d / "rig.yaml")
    out = tmp_path / "out"
    code = main(["detect", str(d), "--out", str(out), "--conf", "0.01",
                 "--method", "tests.pipeline.test_methods:CentrePoint"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    doc = json.loads((out / "a.json").read_text())
    assert doc["method"] == "test-centre" and doc["point_names"] == ["centre", "top"]


def test_v1_documents_of_the_single_method_pipeline_still_load():
    """``data/starbl_reference_v1.json`` was written by the single-method pipeline before
    methods existed (v1 documents, 8 frames, 20 targets of an earlier shipped model)."""
    docs = json.loads(REFERENCE_V1.read_text())
    results = [HarvestResult.from_dict(d) for d in docs]  # v1 migrated
    assert sum(len(r) for r in results) == 20
    assert all(r.method == "starbl" and r.point_names == ("cut",) for r in results)


@pytest.mark.slow
def test_starbl_on_the_generic_driver_reproduces_its_reference():
    """The shipped model on the first 8 held-out frames gives the targets of
    ``data/starbl_reference_v2.json`` (written by scripts/write_starbl_reference.py when the
    shipped weights last changed): a change in the encoder, the network run, the second look,
    the 3D stage or the order breaks it."""
    reference = json.loads(REFERENCE.read_text())
    gen = SceneGenerator(seed=1)
    perceive = HarvestPerception("default")
    assert perceive.method.name == "starbl" and perceive.encoding.name == "bgrd"
    n = 0
    for i, ref_doc in enumerate(reference):
        ref = HarvestResult.from_dict(ref_doc)
        res = perceive(gen.frame(i).rgbd_frame())
        assert len(res) == len(ref), i
        np.testing.assert_array_equal(res.class_id, ref.class_id)
        np.testing.assert_allclose(res.confidence, ref.confidence, rtol=1e-5)
        np.testing.assert_allclose(res.xyxy, ref.xyxy, atol=1e-3)
        np.testing.assert_allclose(res.pick_xy, ref.pick_xy, atol=1e-3)
        np.testing.assert_allclose(res.depth_m, ref.depth_m, atol=1e-6)
        np.testing.assert_allclose(res.xyz_camera, ref.xyz_camera, atol=1e-5)
        np.testing.assert_array_equal(res.order, ref.order)
        assert res.dropped_out_of_range == ref.dropped_out_of_range
        n += len(res)
    assert n >= 15


def test_models_without_a_method_of_their_own_are_told_to_choose(rig):
    """A network without post-processing of its own (seed 001's YOLOv8s-pose baseline row)
    gets no guessed method; seed 001's and seed 003's models name their own."""
    import pickpoint.models as pm

    model = pm.create("yolov8s-pose-tomato")
    with pytest.raises(ConfigError, match="names no method .* choose one with --method"):
        method_for_model(model)
    assert method_for_model(pm.create("yolo-tmppd", scale="n")) == "tmppd"
    assert method_for_model(pm.create("yolo-scm", scale="n")) == "scm"
