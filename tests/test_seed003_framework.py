"""Seed 003's end-to-end scores (pickpoint.eval.seed003_framework) on hand-built results."""

from __future__ import annotations

import json
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.eval.seed003_framework import (
    FRAMEWORK_ROWS,
    LycheeImage,
    SCMScore,
    framework_table,
    load_lychee_images,
    run_framework_command,
    score_frame,
)

A, B, C, D = [10, 40, 30, 60], [40, 40, 60, 60], [140, 40, 160, 60], [170, 40, 190, 60]
TRUTH = {
    "light": "low", "occlusion": "none",
    "fruits": [
        {"id": 0, "cluster": 0, "labelled": True, "box": A},
        {"id": 1, "cluster": 0, "labelled": True, "box": B},
        {"id": 2, "cluster": 1, "labelled": True, "box": C},
        {"id": 3, "cluster": 1, "labelled": True, "box": D},
        {"id": 4, "cluster": 2, "labelled": False, "box": None},  # background: not scored
    ],
    "clusters": [  # cut points are pixel centres at integers (+ 0.5 in the results' convention)
        {"id": 0, "labelled_fruits": 2, "branch_visible": True, "cut_point_px": [34.5, 19.5],
         "cut_point_m": [0.0, 0.0, 0.5]},
        {"id": 1, "labelled_fruits": 2, "branch_visible": True, "cut_point_px": [149.5, 19.5],
         "cut_point_m": [0.0, 0.0, 0.5]},
        {"id": 2, "labelled_fruits": 0, "branch_visible": True, "cut_point_px": [300.5, 9.5],
         "cut_point_m": [0.0, 0.0, 1.9]},
    ],
}  # fmt: skip


def fake_result() -> SimpleNamespace:
    """What the scm method returns for the frame: fruits A, B, C found, D missed, one false
    fruit F (in cluster 1); cluster targets 0 = {A, B} cut at (38, 24), 1 = {C, F} cut at
    (150, 40)."""
    F = [200, 100, 220, 120]
    xyxy = np.array([A, B, C, F, [10, 40, 60, 60], [140, 40, 220, 120]], float)
    cut_xy = np.full((6, 2), np.nan)
    cut_xy[4], cut_xy[5] = [38.0, 24.0], [150.0, 40.0]
    cut_xyz = np.full((6, 3), np.nan)
    cut_xyz[4], cut_xyz[5] = [0.01, 0.0, 0.5], [0.0, 0.0, 0.52]
    return SimpleNamespace(
        class_id=np.array([0, 0, 0, 0, 1, 1]),
        xyxy=xyxy,
        attributes={
            "cluster_id": np.array([0, 0, 1, 1, -1, -1]),
            "x_cluster": np.array([-1, -1, -1, -1, 0, 1]),
        },  # fmt: skip
        point=lambda name: {"xy": cut_xy, "xyz_camera": cut_xyz},
    )


def frame(mask=None) -> LycheeImage:
    return LycheeImage("f0", np.zeros((80, 240, 3), np.uint8), np.zeros((80, 240), np.uint16),
                       None, TRUTH, mask)  # fmt: skip


def test_hand_built_frame_gives_the_hand_computed_scores():
    gt = np.zeros((80, 240), np.uint8)
    gt[:, :10] = 1  # 800 branch pixels
    pred = np.zeros_like(gt)
    pred[:, 5:10] = 1  # 400 of them found, none wrong
    score = SCMScore()
    score_frame(score, fake_result(), frame(gt), pred)
    d = score.to_dict()
    # fruits: 3 of 4 predicted are right, 3 of 4 labelled found
    assert (d["precision"], d["recall"]) == (0.75, 0.75)
    assert d["f1"] == pytest.approx(0.75)
    rows = d["rows"]
    # ARI over the matched fruits A, B, C: truth [0, 0, 1]; grouped [0, 0, 1] -> 1; singletons
    # [0, 1, 2] -> 0 (index 0, expected 0, max (1 + 0) / 2)
    assert rows["+ segmentation"]["ari_mean"] == pytest.approx(1.0)
    assert rows["detector"]["ari_mean"] == pytest.approx(0.0)
    # cuts (true ones at (35, 20) and (150, 20)): cluster 0 off by (3, 4) -> 5 px, cluster 1 by
    # 20 px; the background cluster without labelled fruit is not scored
    assert d["clusters_scored"] == 2
    assert rows["+ segmentation"]["cut_within_tol"] == 0.5
    assert rows["+ segmentation"]["cut_median_px"] == pytest.approx(12.5)
    # naive cut: the top-centre of the rectangles, (35, 40) and (180, 40) -> 20 and sqrt(30^2+20^2)
    assert score.cut_errors_px["+ clustering"] == pytest.approx([20.0, np.hypot(30, 20)])
    assert rows["detector"]["cut_within_tol"] == 0.0 and rows["detector"]["cut_found"] == 0.0
    # 3D: 10 mm and 20 mm
    assert d["cut_median_mm_3d"] == pytest.approx(15.0)
    # branch IoU 400/800 = 0.5, background 18400/18800; mIoU their mean
    assert d["segmentation"]["iou"] == pytest.approx([18400 / 18800, 0.5])
    assert d["segmentation"]["miou"] == pytest.approx((18400 / 18800 + 0.5) / 2)
    table = framework_table(d)
    assert all(f"| {r} |" in table for r in FRAMEWORK_ROWS)


def test_a_cluster_whose_fruits_were_all_missed_is_a_miss():
    res = fake_result()
    res.xyxy[2] = [0, 0, 5, 5]  # C no longer matches: cluster 1 has no matched fruit
    score = SCMScore()
    score_frame(score, res, frame(), None)
    d = score.to_dict()
    assert score.cut_errors_px["+ segmentation"][1] == np.inf
    assert d["rows"]["+ segmentation"]["cut_found"] == 0.5
    assert d["segmentation"] is None


def _write_dataset(root, fid="f0", truth=TRUTH):
    from pickpoint.rgbd import CameraRig, Intrinsics

    (root / "raw").mkdir(parents=True)
    (root / "images" / "test").mkdir(parents=True)
    (root / "masks" / "test").mkdir(parents=True)
    CameraRig.from_intrinsics(Intrinsics(200.0, 200.0, 119.5, 39.5, 240, 80)).save(
        root / "raw" / "rig.yaml")  # fmt: skip
    img = np.full((80, 240, 3), 40, np.uint8)
    img[..., 2] = 200  # red in RGB = last channel in BGR
    cv2.imwrite(str(root / "images" / "test" / f"{fid}.png"), img)
    cv2.imwrite(str(root / "raw" / f"{fid}_color.png"), img)
    cv2.imwrite(str(root / "raw" / f"{fid}_depth.png"), np.full((80, 240), 500, np.uint16))
    cv2.imwrite(str(root / "masks" / "test" / f"{fid}.png"), np.ones((80, 240), np.uint8))
    (root / "raw" / f"{fid}.json").write_text(json.dumps({"task": "lychee", "lychee": truth}))


def test_load_lychee_images_reads_raw_colour_as_rgb_and_refuses_bad_folders(tmp_path):
    _write_dataset(tmp_path / "d")
    (img,) = load_lychee_images(tmp_path / "d" / "data.yaml")
    assert img.frame_id == "f0" and img.color[0, 0].tolist() == [200, 40, 40]
    assert img.depth_mm.dtype == np.uint16 and img.branch_mask.sum() == 80 * 240
    assert img.rig.color.fx == 200.0 and img.truth["light"] == "low"
    with pytest.raises(FileFormatError, match="no raw/ folder"):
        load_lychee_images(tmp_path)
    with pytest.raises(FileFormatError, match="no images of split 'val'"):
        load_lychee_images(tmp_path / "d", "val")
    (tmp_path / "d" / "raw" / "f0.json").write_text(json.dumps({"task": "bunch"}))
    with pytest.raises(FileFormatError, match="not lychee ground truth"):
        load_lychee_images(tmp_path / "d")


def test_framework_command_needs_a_model():
    args = SimpleNamespace(model=None, data="d", out=None, split="test", device="cpu")
    with pytest.raises(ConfigError, match="--model"):
        run_framework_command(args)


def test_truth_segmenter_returns_each_frames_own_mask_and_refuses_strangers():
    from pickpoint.eval.seed003_framework import TruthSegmenter

    a, b = frame(np.ones((80, 240), np.uint8)), frame(np.zeros((80, 240), np.uint8))
    b.color = np.full((80, 240, 3), 7, np.uint8)
    seg = TruthSegmenter([a, b])
    assert seg.predict(a.color).sum() == 80 * 240 and seg.predict(b.color).sum() == 0
    with pytest.raises(ConfigError, match="not in the dataset"):
        seg.predict(np.full((80, 240, 3), 9, np.uint8))


def test_scoring_reads_the_mask_the_method_used_without_segmenting_again():
    from pickpoint.eval.seed003_framework import RecordingSegmenter, score_scm_frames

    class Seg:
        names, num_classes, calls = ("background", "branch"), 2, 0

        def predict(self, rgb):
            Seg.calls += 1
            m = np.zeros(rgb.shape[:2], np.uint8)
            m[:, 5:10] = 1
            return m

    class Perceive:  # the driver: the method segments once per frame
        names = {0: "lychee", 1: "lychee_cluster"}
        method = SimpleNamespace(segmenter=Seg())

        def __call__(self, frame, frame_id):
            self.method.segmenter.predict(frame.color)
            return fake_result()

    gt = np.zeros((80, 240), np.uint8)
    gt[:, :10] = 1
    f = frame(gt)
    f.depth_mm = np.full((80, 240), 500, np.uint16)
    p = Perceive()
    score, _ = score_scm_frames(p, [f, f], progress=False)
    assert Seg.calls == 2 and isinstance(p.method.segmenter, RecordingSegmenter)
    assert p.method.segmenter.names == ("background", "branch")
    assert score.to_dict()["segmentation"]["iou"][1] == pytest.approx(0.5)
    assert RecordingSegmenter.install(p) is p.method.segmenter  # not wrapped twice
