"""Seed 003 §3.2's grouping study on hand-built frames with hand-computed ARIs."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from ultralytics.engine.results import Results

from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.eval.seed003_grouping import (
    PAPER_MEANSHIFT_ARI,
    load_lychee_frames,
    run_grouping_study,
)
from pickpoint.rgbd import CameraRig, Intrinsics

K = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)


def fruit(fid, cluster, cx, cy, labelled=True, half=5.0):
    return {"id": fid, "cluster": cluster, "labelled": labelled,
            "box": [cx - half, cy - half, cx + half, cy + half], "center_px": [cx, cy],
            "center_m": [cx / 1000, cy / 1000, 0.5]}  # fmt: skip


# a: two groups 300 px apart, 0-10-30 px along x within each (true clusters 0, 0, 0, 1, 1, 1)
# b: one cluster of four fruits 10 px apart; c: one labelled fruit (skipped)
FRAMES = {
    "a": [fruit(i, i // 3, 50 + dx + 300 * (i // 3), 100) for i, dx in enumerate([0, 10, 30] * 2)],
    "b": [fruit(i, 7, 100 + 10 * (i % 2), 200 + 10 * (i // 2)) for i in range(4)],
    "c": [fruit(0, 0, 50, 50), fruit(1, 0, 70, 50, labelled=False)],
}


@pytest.fixture
def lychee_data(tmp_path):
    (tmp_path / "raw").mkdir()
    (tmp_path / "images" / "test").mkdir(parents=True)
    for fid, fruits in FRAMES.items():
        doc = {"lychee": {"fruits": fruits, "clusters": [], "light": "sun", "occlusion": 0}}
        (tmp_path / "raw" / f"{fid}.json").write_text(json.dumps(doc))
        (tmp_path / "images" / "test" / f"{fid}.png").write_bytes(b"")
    CameraRig.from_intrinsics(K).save(tmp_path / "raw" / "rig.yaml")
    return tmp_path


def cfg(study, **kw):
    return next(c for c in study["configs"] if all(c.get(k) == v for k, v in kw.items()))


def test_loading_keeps_the_labelled_fruits_with_boxes(lychee_data):
    frames = load_lychee_frames(lychee_data, "test")
    assert [f.frame_id for f in frames] == ["a", "b", "c"]
    assert frames[0].clusters.tolist() == [0, 0, 0, 1, 1, 1] and len(frames[2].boxes) == 1
    np.testing.assert_allclose(frames[0].centres_px[2], [80, 100])
    with pytest.raises(FileFormatError, match="no such split folder"):
        load_lychee_frames(lychee_data, "val")


def test_the_study_gives_the_hand_computed_aris(lychee_data, tmp_path):
    out = tmp_path / "out"
    s = run_grouping_study(lychee_data, out, n_init=10)
    assert (s["frames"], s["scored"], s["skipped"]) == (3, 2, ["c"])
    ms = cfg(s, algorithm="meanshift", space="2d", bandwidth=40.0)
    assert ms["per_frame"] == {"a": 1.0, "b": 1.0} and ms["ari_std"] == 0.0
    # k = 4 on a: the best split is {0, 10} {30} per group. Contingency [[2, 1, 0, 0],
    # [0, 0, 2, 1]]: sum C(n_ij, 2) = 2, rows 3 + 3 = 6, columns 1 + 1 = 2, C(6, 2) = 15:
    # ARI = (2 - 6 * 2 / 15) / ((6 + 2) / 2 - 6 * 2 / 15) = 1.2 / 3.2 = 0.375.
    # On b (one true cluster, four singletons): (0 - 0) / (3 - 0) = 0.
    k4 = cfg(s, algorithm="kmeans", space="2d", k=4, init="k-means++")
    assert k4["per_frame"] == pytest.approx({"a": 0.375, "b": 0.0})
    assert (k4["ari_mean"], k4["ari_std"]) == pytest.approx((0.1875, 0.1875))
    k16 = cfg(s, algorithm="kmeans", space="2d", k=16, init="random")
    assert k16["per_frame"] == {"a": 0.0, "b": 0.0} and k16["k_lowered"] == 2
    ms3 = cfg(s, algorithm="meanshift", space="3d", bandwidth=0.04)
    assert ms3["per_frame"] == {"a": 1.0, "b": 1.0} and ms3["fell_back_2d"] == 0
    table = (out / "table.md").read_text()
    assert "| 4 | 0.188 ± 0.188 |" in table and str(PAPER_MEANSHIFT_ARI) in table
    assert "| ARI | " in table and "estimated" in table
    records = json.loads((out / "records.json").read_text())
    assert len(records) == len(s["configs"]) and records[0]["source"] == "truth"


class FakeDetector:
    """Returns each frame's true boxes shifted by 1 px, and one false positive."""

    def predict(self, path, conf, verbose):
        fid = path.rsplit("/", 1)[-1][:-4]
        rows = [[*(np.array(f["box"]) + 1.0), 0.9, 0] for f in FRAMES[fid] if f["labelled"]]
        rows.append([600, 400, 620, 420, 0.8, 0])
        boxes = torch.tensor(rows, dtype=torch.float32)
        return [Results(np.zeros((480, 640, 3), np.uint8), path=path, names={0: "lychee"},
                        boxes=boxes)]  # fmt: skip


def test_the_model_source_scores_matched_detections(lychee_data):
    s = run_grouping_study(lychee_data, None, source="model", model=FakeDetector(), n_init=10,
                           spaces=("2d", "3d"))  # fmt: skip
    assert s["detections"] == 14 and s["fruits"] == 11  # the false positives have no cluster
    k4 = cfg(s, algorithm="kmeans", space="2d", k=4, init="k-means++")
    assert k4["per_frame"] == pytest.approx({"a": 0.375, "b": 0.0})
    ms3 = cfg(s, algorithm="meanshift", space="3d", bandwidth=0.04)
    assert ms3["per_frame"] == {"a": 1.0, "b": 1.0} and ms3["fell_back_2d"] == 0
    with pytest.raises(ConfigError, match="needs a model"):
        run_grouping_study(lychee_data, None, source="model")
    with pytest.raises(ConfigError, match="'truth' or 'model'"):
        run_grouping_study(lychee_data, None, source="both")
