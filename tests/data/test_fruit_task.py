"""``pickpoint synth --task fruit``: seed 002's single-fruit labels, ground truth and layout."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from pickpoint.cli import main
from pickpoint.data.check import check_dataset
from pickpoint.data.fruit_task import (
    FULLY_EXPOSED_FRACTION,
    MIN_VISIBLE_FRACTION,
    fruit_annotation,
    fruit_targets,
)
from pickpoint.data.synth import SceneGenerator, SynthParams
from pickpoint.eval.dataset import load_split


@pytest.fixture(scope="module")
def fruit_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fruit") / "ds"
    rc = main(["synth", "--task", "fruit", "--encoding", "ctd", "--out", str(out), "--n", "4",
               "--seed", "3", "--size", "320x240", "--quiet", "--coco",
               "--contact-sheet"])  # fmt: skip
    assert rc == 0
    return out


def test_rules_label_visible_ripe_fruit_within_the_working_distance():
    params = SynthParams(width=320, height=240)
    frame = SceneGenerator(params, seed=3).frame(0)
    targets = fruit_targets(frame, params)
    assert len(targets) == len(frame.labels.fruits)
    lo, hi = params.working_distance_m
    for t in targets:
        f = t.fruit
        expected = (f.ripeness == "red" and lo <= f.center_xyz_m[2] <= hi and f.visible_px >= 12
                    and f.visible_fraction >= MIN_VISIBLE_FRACTION)  # fmt: skip
        assert t.labelled == expected, t.reason
        assert t.fully_exposed == (
            f.visible_px > 0 and f.visible_fraction >= FULLY_EXPOSED_FRACTION
        )
        if not t.labelled:
            assert t.reason  # every unlabelled fruit says why
    labelled = [t for t in targets if t.labelled]
    assert labelled, "seed 3 frame 0 has ripe fruit in reach"
    ann = fruit_annotation(frame, params)
    assert [o.box for o in ann.objects] == [t.fruit.box_xyxy for t in labelled]
    assert all(o.cls == 0 and o.keypoints.shape == (0, 3) for o in ann.objects)


def test_dataset_is_a_detection_set_whose_labels_match_the_ground_truth(fruit_set: Path):
    data = yaml.safe_load((fruit_set / "data.yaml").read_text())
    assert data["names"] == {0: "ripe"} and data["task"] == "detect"
    assert "kpt_shape" not in data and "flip_idx" not in data
    assert data["encoding"] == "ctd" and data["channels"] == 4
    meta = yaml.safe_load((fruit_set / "synth.yaml").read_text())
    assert meta["task"] == "fruit"
    split = load_split(fruit_set / "data.yaml", "train")
    for img, gt in zip(split.images, split.ground_truth, strict=True):
        doc = json.loads((fruit_set / "raw" / f"{img.stem}.json").read_text())
        assert doc["task"] == "fruit" and doc["fruit_classes"] == ["ripe"]
        boxes = [f["box_xyxy"] for f in doc["fruits"] if f["fruit_task"]["labelled"]]
        np.testing.assert_allclose(gt.boxes, np.array(boxes).reshape(-1, 4), atol=1e-3)
        for line in (fruit_set / "labels" / "train" / f"{img.stem}.txt").read_text().splitlines():
            assert len(line.split()) == 5  # class + box, no keypoints
        for f in doc["fruits"]:
            assert set(f["fruit_task"]) == {"labelled", "reason", "fully_exposed"}
            assert f["radius_m"] > 0 and len(f["center_xyz_m"]) == 3
    assert (fruit_set / "contact_sheet.png").is_file()
    coco = json.loads((fruit_set / "annotations" / "train.json").read_text())
    assert [c["name"] for c in coco["categories"]] == ["ripe"]


def test_check_labels_accepts_the_fruit_set(fruit_set: Path):
    assert check_dataset(fruit_set) == []


def test_x7_augmentation_is_refused_for_the_fruit_task(tmp_path: Path, capsys):
    rc = main(["synth", "--task", "fruit", "--augment", "x7", "--out", str(tmp_path / "x"),
               "--n", "1", "--quiet"])  # fmt: skip
    assert rc == 2
    assert "--augment x7 (seed 001 §2.3) relabels bunches" in capsys.readouterr().err
    assert not (tmp_path / "x" / "data.yaml").exists()


def test_ultralytics_reads_the_fruit_set_as_detection(fruit_set: Path):
    from ultralytics.data.utils import check_det_dataset

    data = check_det_dataset(str(fruit_set / "data.yaml"))
    assert data["nc"] == 1 and data["channels"] == 4
