"""Seed 001 model variants: counts against Tables 3-5, and which layers each variant changes.

Seed 001's figures match Ultralytics' summary of the model *as built* (unfused): e.g. the
baseline YOLOv8s with 4 classes and 4 keypoints is 11,424,416 parameters / 29.6 GFLOPs as built,
11.414 M / 29.4 GFLOPs fused; the paper prints 11.42 / 29.6 (docs/decisions.md).
"""

from __future__ import annotations

import functools

import pytest
import yaml

import pickpoint.models as pm
from pickpoint.models.complexity import measure
from pickpoint.models.factory import MODELS, resolve

# (name, paper params M, paper GFLOPs): Table 4 (v1 also Table 3: 9.87 M) and Table 3
FAITHFUL = [
    ("yolov8s-pose-tomato", 11.42, 29.6),
    ("yolo-tmppd-v1", 9.86, 25.9),
    ("yolo-tmppd-v3", 10.03, 26.2),
    ("yolo-tmppd-ghostconv", 10.65, 27.8),
]


@functools.cache
def counted(name: str):
    return measure(name)


@pytest.mark.parametrize(("name", "params", "gflops"), FAITHFUL)
def test_counts_as_built_match_the_paper_and_fused_are_within_one_percent(name, params, gflops):
    c = counted(name)
    assert MODELS[name].paper_params_m == params and MODELS[name].paper_gflops == gflops
    assert abs(c.params / 1e6 - params) <= 0.0075  # rounding of the paper's 2 decimals
    assert c.gflops == pytest.approx(gflops, abs=0.05)
    assert abs(c.fused_params / 1e6 - params) / params < 0.01
    assert c.fused_gflops == pytest.approx(gflops, abs=0.25)  # fused: 0.2 GFLOPs lower


def test_cbam_rows_are_lighter_than_the_papers_by_its_heavier_cbam():
    # Woo et al. CBAM (r = 16) at the three neck outputs adds 0.045 M; the paper's v2 - v1 is
    # +0.41 M and v4 - v3 +0.41 M (docs/decisions.md, "YOLO-TMPPD")
    names = ("yolo-tmppd-v1", "yolo-tmppd-v2", "yolo-tmppd-v3", "yolo-tmppd")
    v1, v2, v3, v4 = (counted(n).params / 1e6 for n in names)
    assert v2 - v1 == pytest.approx(0.0446, abs=0.001)
    assert v4 - v3 == pytest.approx(0.0446, abs=0.001)
    assert v3 - v1 == pytest.approx(0.165, abs=0.001)  # CARAFE: paper +0.17 M
    assert counted("yolo-tmppd-v2").gflops == pytest.approx(26.0, abs=0.05)  # paper 26.3


def _layers(name):
    return yaml.safe_load(pm.cfg_path(name).read_text())


def test_variants_differ_from_the_baseline_only_where_the_paper_says():
    base = _layers("yolov8s-pose-tomato")
    assert (base["nc"], base["kpt_shape"], base["channels"]) == (4, [4, 3], 3)
    for name, down in (("yolo-tmppd-v1", "DWConv"), ("yolo-tmppd-ghostconv", "GhostConv")):
        v = _layers(name)
        changed = [i for i, (a, b) in enumerate(zip(base["backbone"], v["backbone"], strict=True))
                   if a != b]  # fmt: skip
        assert changed == [1, 3, 5, 7] and {v["backbone"][i][2] for i in changed} == {down}
        assert v["head"] == base["head"]
    v1, v2, v3, v4 = (_layers(n) for n in ("yolo-tmppd-v1", "yolo-tmppd-v2", "yolo-tmppd-v3",
                                            "yolo-tmppd"))  # fmt: skip
    assert v1["backbone"] == v2["backbone"] == v3["backbone"] == v4["backbone"]
    mods = [[r[2] for r in v["head"]] for v in (v1, v2, v3, v4)]
    assert mods[1].count("CBAM") == 3 and "CARAFE" not in mods[1]
    assert mods[2].count("CARAFE") == 2 and "CBAM" not in mods[2]
    assert [m for m in mods[3] if m != "CBAM"] == mods[2]  # v4 = v3 + CBAM
    assert [m.replace("CARAFE", "nn.Upsample") for m in mods[3]] == mods[1]  # v4 = v2 + CARAFE
    assert v2["head"][-1][0] == v4["head"][-1][0] == [16, 20, 24]  # seed 001 §2.5


def test_dwconv_alias_names_v1():
    assert resolve("yolo-tmppd-dwconv").name == "yolo-tmppd-v1"
    assert pm.create("yolo-tmppd-dwconv").model.yaml["backbone"][1][2] == "DWConv"


# Table 5: Ultralytics' detection YAMLs with the Detect head swapped for Pose reproduce the
# paper's YOLOv3 / v5 / v6 counts; the stock yolov8s-pose.yaml is the packaged baseline
@pytest.mark.parametrize(("model", "params", "gflops", "tol_g"), [
    ("yolov3.yaml", 104.82, 286.9, 0.1),
    ("yolov5s.yaml", 9.41, 25.0, 0.1),
    ("yolov6s.yaml", 16.37, 44.5, 0.5),  # 44.1 as built
    ("yolov8s-pose.yaml", 11.42, 29.6, 0.1),
])  # fmt: skip
def test_table5_rows_built_from_ultralytics_yamls(tmp_path, model, params, gflops, tol_g):
    from ultralytics.utils.torch_utils import get_flops, get_num_params

    from pickpoint.eval.tmppd_runs import TmppdRow, build_row_model

    net = build_row_model(TmppdRow("x", "x", model), tmp_path).model
    assert type(net.model[-1]).__name__ == "Pose" and net.yaml["kpt_shape"] == [4, 3]
    assert abs(get_num_params(net) / 1e6 - params) / params < 0.001
    assert get_flops(net, 640) == pytest.approx(gflops, abs=tol_g)
