"""Packaged configs: build at scales n and s, parameter counts vs the papers, factory errors."""

from __future__ import annotations

import copy
import functools

import pytest
import torch
import yaml
from ultralytics import YOLO

import pickpoint.models as pm
from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.models.complexity import measure
from pickpoint.models.factory import MODELS, load_cfg
from pickpoint.models.nets import PickpointDetectionModel, PickpointPoseModel

NAMES = list(MODELS)


@functools.cache
def counted(name: str):
    """Each model is counted once per session (building + THOP at 640 takes seconds)."""
    return measure(name)


@pytest.mark.parametrize("scale", ["n", "s"])
@pytest.mark.parametrize("name", NAMES)
def test_every_config_builds_and_runs_at_scales_n_and_s(name, scale):
    y = pm.create(name, scale=scale)
    net = y.model.eval()
    card = MODELS[name]
    assert isinstance(net, PickpointPoseModel if card.task == "pose" else PickpointDetectionModel)
    ch = net.yaml["channels"]
    assert ch == len(net.yaml["input_order"])
    with torch.no_grad():
        out = net(torch.zeros(1, ch, 64, 64))[0]
    nc = net.yaml["nc"]
    extra = 4 + nc + (3 * net.yaml["kpt_shape"][0] if card.task == "pose" else 0)
    assert out.shape == (1, extra, 8 * 8 + 4 * 4 + 2 * 2)


# (name, paper params M, tolerance on the model as built, tolerance on the fused model)
PAPER_COUNTS = [
    ("starbl-yolo", 2.721, 0.005, 0.001),
    ("yolov8n-pose-rgbd", 3.078, 0.005, 0.001),
    ("yolov8n-pose-rgb", 3.078, 0.005, 0.001),
    ("yolov8n-pose-s-rgb", 2.715, 0.005, 0.001),
    ("yolov8n-pose-c-rgb", 3.084, 0.005, 0.001),
    ("yolov8n-pose-c-rgbd", 3.085, 0.005, 0.001),
    ("yolov8n-pose-sc-rgb", 2.721, 0.005, 0.001),
    ("yolo-tmppd", 10.44, 0.05, 0.05),
]


@pytest.mark.parametrize(("name", "paper", "tol", "tol_fused"), PAPER_COUNTS)
def test_parameter_counts_match_the_papers(name, paper, tol, tol_fused):
    c = counted(name)
    assert abs(c.params / 1e6 - paper) / paper <= tol, c
    assert abs(c.fused_params / 1e6 - paper) / paper <= tol_fused, c


def test_gflops_at_640():
    assert counted("starbl-yolo").fused_gflops == pytest.approx(7.7, abs=0.05)
    assert counted("yolov8n-pose-rgb").fused_gflops == pytest.approx(8.3, abs=0.05)
    assert counted("yolo-tmppd").gflops == pytest.approx(26.6, rel=0.05)
    assert counted("yolo-scm").gflops == pytest.approx(23.0, abs=0.5)


def test_starbl_count_needs_stacked_c2fstar_not_blocks_inside_one_c2f():
    cfg, _ = load_cfg("starbl-yolo")
    inner = copy.deepcopy(cfg)
    for row in inner["backbone"] + inner["head"]:
        if row[2] == "C2fStar":
            row[2] = "C2fStarInner"
    n_inner = sum(p.numel() for p in PickpointPoseModel(inner, ch=4, verbose=False).parameters())
    n_stacked = sum(p.numel() for p in PickpointPoseModel(cfg, ch=4, verbose=False).parameters())
    assert 2.67e6 < n_inner < 2.69e6  # n StarBlocks inside one C2f: 2.68 M (docs/decisions.md)
    assert abs(n_stacked / 1e6 - 2.721) / 2.721 < 0.005


def test_rgb_and_rgbd_variants_differ_only_in_input():
    for suffix in ("", "-s", "-c", "-sc"):
        a = yaml.safe_load(pm.cfg_path(f"yolov8n-pose{suffix}-rgb").read_text())
        b = yaml.safe_load(pm.cfg_path(f"yolov8n-pose{suffix}-rgbd").read_text())
        assert (a.pop("channels"), a.pop("input_order"), a.pop("input_encoding")) == (
            3,
            "BGR",
            "rgb",
        )
        assert (b.pop("channels"), b.pop("input_order"), b.pop("input_encoding")) == (
            4,
            "BGRD",
            "bgrd",
        )
        assert a == b
    full = yaml.safe_load(pm.cfg_path("starbl-yolo").read_text())
    sc = yaml.safe_load(pm.cfg_path("yolov8n-pose-sc-rgbd").read_text())
    assert full.pop("kpt_loss") == "l1" and sc.pop("kpt_loss") == "oks" and full == sc


def test_stock_yolo_loads_packaged_yaml_after_import():
    y = YOLO(str(pm.cfg_path("starbl-yolo")))  # stock Ultralytics: builds 3-channel
    layers = [type(m).__name__ for m in y.model.model]
    assert "CoordAtt" in layers and "Sequential" in layers
    assert y.model.yaml["channels"] == 3


def test_table1_aliases_and_yaml_paths_resolve(tmp_path):
    assert pm.create("+d+s+c+l").model.yaml["kpt_loss"] == "l1"
    assert pm.create("+D+S").model.yaml["channels"] == 4
    path = tmp_path / "mine.yaml"
    path.write_text(pm.cfg_path("yolov8n-pose-c-rgb").read_text())
    assert pm.create(path).model.yaml["channels"] == 3


def test_channel_override_builds_rgbd_from_rgb_config():
    y = pm.create("yolo-tmppd", scale="n", channels=4)
    assert y.model.model[0].conv.in_channels == 4 and y.model.yaml["input_order"] == "BGRD"


def test_factory_errors_name_the_bad_value(tmp_path):
    with pytest.raises(ConfigError, match="unknown model 'starbl-yolov9'"):
        pm.create("starbl-yolov9")
    with pytest.raises(ConfigError, match="scale 'x' is not defined"):
        pm.create("starbl-yolo", scale="x")
    with pytest.raises(ConfigError, match="channels must be 3"):
        pm.create("starbl-yolo", channels=5)
    with pytest.raises(ConfigError, match="kpt_loss='mse'"):
        pm.create("starbl-yolo", kpt_loss="mse")
    with pytest.raises(FileFormatError, match="does not exist"):
        pm.create(tmp_path / "missing.yaml")
    with pytest.raises(FileFormatError, match="never downloads"):
        pm.create(tmp_path / "missing.pt")
    bad = tmp_path / "bad.yaml"
    bad.write_text("nc: 1\n")
    with pytest.raises(FileFormatError, match="backbone"):
        pm.create(bad)
