"""Seed 003 end to end with the shipped YOLO-SCM and branch segmenter: contract, 3D, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pickpoint.cli import main
from pickpoint.data.lychee_task import LycheeGenerator, lychee_gt, lychee_targets
from pickpoint.data.synth import SynthParams
from pickpoint.data.synth.lychee_scene import LYCHEE_PARAMS
from pickpoint.pipeline import HarvestPerception, HarvestResult, PerceptionConfig
from pickpoint.pipeline.methods.scm import BRANCH_WEIGHTS, WORKING_DISTANCE_MM
from pickpoint.pipeline.methods.scm_picking import PICK_RULES
from pickpoint.pipeline.weights import default_weights
from pickpoint.rgbd.geometry import back_project

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def scene():
    gen = LycheeGenerator(SynthParams().replace(**LYCHEE_PARAMS), 2026)
    return gen.frame(0)  # the demo's first frame (not a training, calibration or held-out seed)


@pytest.fixture(scope="module")
def perceive():
    near, far = WORKING_DISTANCE_MM
    return HarvestPerception("default", config=PerceptionConfig(method="scm", near_mm=near,
                                                                 far_mm=far))  # fmt: skip


@pytest.fixture(scope="module")
def result(perceive, scene):
    return perceive(scene.rgbd_frame())


def test_default_with_method_scm_loads_both_shipped_networks(perceive):
    assert perceive.model_name == "yolo-scm-synth" and perceive.method.name == "scm"
    assert perceive.encoding.name == "rgb"
    assert perceive.names == {0: "lychee", 1: "lychee_cluster"}
    o = perceive.method.options  # the operating point travels in the detector's weights
    assert o.min_conf is not None and o.grouping == "meanshift" and o.scan == "tracked"
    seg = perceive.method.segmenter
    assert seg.num_classes == 2 and list(seg.names) == ["background", "branch"]


def test_clusters_group_fruit_targets_and_carry_a_cut_on_the_branch(perceive, result, scene):
    fruit = np.flatnonzero(result.class_id == 0)
    clusters = np.flatnonzero(result.class_id == 1)
    assert len(fruit) >= 5 and len(clusters) >= 2
    members = sorted(m for c in result.clusters for m in c["members"])
    grouped = fruit[result.attributes["cluster_id"][fruit] >= 0]
    assert members == sorted(grouped.tolist())  # every grouped fruit in exactly one cluster
    mask = perceive.method.segmenter.predict(scene.color) == 1
    cut = result.point("cut")
    for k in clusters:
        rule = PICK_RULES[int(result.attributes["x_pick_rule"][k])]
        xy = cut["xy"][k]
        if rule == "none":
            assert np.isnan(xy).all()
            continue
        c, r = int(xy[0]), int(xy[1])
        assert mask[r, max(c - 1, 0) : c + 2].any()  # the cut lies on the branch mask
        # 3D: the cut's own depth, back-projected (corner-origin pixels -> centre convention)
        z = cut["depth_m"][k]
        if np.isfinite(z):
            expect = back_project(xy[None] - 0.5, np.array([z]), scene.rgbd_frame().rig.color)[0]
            np.testing.assert_allclose(cut["xyz_camera"][k], expect, atol=1e-6)


def test_the_demo_frame_is_found_and_ordered_by_fruit_count(result, scene):
    truth = lychee_gt(lychee_targets(scene))
    labelled = [f for f in truth["fruits"] if f["labelled"]]
    n_fruit = int((result.class_id == 0).sum())
    assert abs(n_fruit - len(labelled)) <= 0.25 * len(labelled)
    seq = result.harvest_sequence
    fruits = result.attributes["x_fruits"][seq]
    assert len(seq) >= 1 and (np.diff(fruits) <= 0).all()  # more fruits first


def test_json_round_trip_keeps_clusters_and_attributes(result, tmp_path):
    path = tmp_path / "r.json"
    result.to_json(path)
    back = HarvestResult.from_json(path)
    assert back.method == "scm" and back.point_names == ("cut", "centre")
    assert back.clusters == json.loads(path.read_text())["clusters"]
    np.testing.assert_array_equal(back.attributes["x_fruits"], result.attributes["x_fruits"])


def test_detect_cli_runs_the_method_and_refuses_a_bad_option(scene, tmp_path):
    frame = scene.rgbd_frame()
    d = tmp_path / "in"
    d.mkdir()
    frame.save(d / "a_color.png", d / "a_depth.png")
    frame.rig.save(d / "rig.yaml")
    out = tmp_path / "out"
    rc = main(["detect", str(d), "--out", str(out), "--method", "scm", "--quiet",
               "--method-option", "scan=paper"])  # fmt: skip
    assert rc == 0
    doc = json.loads((out / "a.json").read_text())
    assert doc["method"] == "scm" and doc["counts"]["clusters"] >= 1
    rc = main(["detect", str(d), "--out", str(tmp_path / "o2"), "--method", "scm",
               "--method-option", "scan=sideways"])  # fmt: skip
    assert rc == 2


def test_shipped_weights_stay_under_the_size_bar():
    assert default_weights("scm").stat().st_size <= 60 * 1000 * 1000
    branch = default_weights("scm").with_name(BRANCH_WEIGHTS)
    assert branch.stat().st_size <= 60 * 1000 * 1000
