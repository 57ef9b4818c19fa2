"""The torchvision peers of seed 002 §3.3 Table 3: builders, dataset reader, train, predict."""

from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import pytest
import torch
import yaml

from pickpoint.cli import main
from pickpoint.errors import ConfigError, FileFormatError, ShapeError
from pickpoint.eval._tv_data import YoloDetectionFolder, hflip
from pickpoint.eval.torchvision_peers import (
    build_peer,
    peer_complexity,
    peer_in_channels,
    peer_latency_ms,
    predict_peer,
    train_peer,
)


@pytest.fixture(autouse=True)
def _one_thread():
    """Tiny tensors gain nothing from intra-op threads, and on a shared CPU two threads that
    wait on each other slow every op down many times over."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _write_ds(root, images, channels=4, names=("a", "b"), split="train", **extra):
    """A dataset with ``images``: stem -> (array in file order, label text or None)."""
    (root / "images" / split).mkdir(parents=True)
    (root / "labels" / split).mkdir(parents=True)
    for stem, (arr, label) in images.items():
        assert cv2.imwrite(str(root / "images" / split / f"{stem}.png"), arr)
        if label is not None:
            (root / "labels" / split / f"{stem}.txt").write_text(label)
    data = {split: f"images/{split}", "channels": channels, "names": dict(enumerate(names))}
    (root / "data.yaml").write_text(yaml.safe_dump({**data, **extra}))
    return root / "data.yaml"


def _rand(h, w, c, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (h, w, c), dtype=np.uint8)


@pytest.fixture(scope="module")
def fruit(tmp_path_factory):
    """pickpoint's detection variant: 8 train images, 4-channel B,G,R,D, 5-column labels."""
    out = tmp_path_factory.mktemp("fruit")
    assert main(["synth", "--out", str(out), "--n", "10", "--size", "64x64", "--seed", "1",
                 "--task", "fruit", "--split", "8:1:1", "--quiet"]) == 0  # fmt: skip
    return out / "data.yaml"


# --- builders --------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["fasterrcnn", "ssdlite"])
def test_rgbd_peer_has_a_4_channel_stem_and_transform(name):
    rgb = build_peer(name, 3, 2, 320)
    rgbd = build_peer(name, 4, 2, 320)
    assert peer_in_channels(rgb) == 3 and peer_in_channels(rgbd) == 4
    stem = dict(rgbd.named_parameters())
    key = "backbone.body.0.0.weight" if name == "fasterrcnn" else "backbone.features.0.0.0.weight"
    assert tuple(stem[key].shape) == (16, 4, 3, 3)
    assert tuple(dict(rgb.named_parameters())[key].shape) == (16, 3, 3, 3)
    assert rgbd.transform.image_mean == [0.5] * 4 and rgbd.transform.image_std == [0.5] * 4
    assert len(rgb.transform.image_mean) == 3
    # same seed: only the stem differs between the RGB and the RGB-D model
    a, b = rgb.state_dict(), rgbd.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a if k != key)
    if name == "fasterrcnn":
        assert rgb.roi_heads.box_predictor.cls_score.out_features == 3  # 2 classes + background
        assert rgb.transform.min_size == (320,) and rgb.transform.max_size == 320
        assert rgb.transform.image_mean == [0.485, 0.456, 0.406]
    else:
        assert rgb.head.classification_head.num_columns == 3
        assert rgb.transform.fixed_size == (320, 320)


def test_build_peer_refuses_unknown_names_and_channels():
    with pytest.raises(
        ConfigError, match=r"unknown peer 'yolo'; choose one of fasterrcnn, ssdlite"
    ):
        build_peer("yolo", 3, 1, 320)
    with pytest.raises(ConfigError, match=r"in_channels must be 3 \(RGB\) or 4 \(RGB-D\), got 1"):
        build_peer("ssdlite", 1, 1, 320)
    with pytest.raises(ConfigError, match="num_classes must be a positive integer, got 0"):
        build_peer("ssdlite", 3, 0, 320)
    with pytest.raises(ConfigError, match=r"image_mean needs 4 values, got \[0.5, 0.5, 0.5\]"):
        build_peer("ssdlite", 4, 1, 320, image_mean=[0.5] * 3)


# --- dataset ---------------------------------------------------------------------------------


def test_item_has_hand_computed_boxes_and_file_order_pixels(tmp_path):
    img = _rand(120, 160, 4)
    label = "0 0.5 0.5 0.25 0.5\n1 0.1 0.2 0.2 0.2 0.3 0.4 2\n"  # pose rows: keypoint ignored
    ds = YoloDetectionFolder(_write_ds(tmp_path, {"f": (img, label)}, kpt_shape=[1, 3]), "train")
    image, target = ds[0]
    assert target["boxes"].dtype == torch.float32 and target["labels"].dtype == torch.int64
    np.testing.assert_allclose(target["boxes"], [[60, 30, 100, 90], [0, 12, 32, 36]], atol=1e-4)
    assert target["labels"].tolist() == [1, 2]  # YOLO class + 1 (0 = background)
    assert image.dtype == torch.float32 and image.shape == (4, 120, 160)
    png = cv2.imread(str(ds.images[0]), cv2.IMREAD_UNCHANGED)  # B, G, R, A as in the file
    assert torch.equal(image, torch.from_numpy(png.transpose(2, 0, 1).astype(np.float32)) / 255)


def test_3_channel_images_are_reversed_to_rgb_and_alpha_dropped(tmp_path):
    bgr = _rand(8, 10, 3)
    ds = YoloDetectionFolder(_write_ds(tmp_path / "a", {"f": (bgr, "")}, channels=3), "train")
    np.testing.assert_array_equal(ds.read(0), bgr)  # file order, as cv2.imread gives it
    assert torch.equal(ds[0][0], torch.from_numpy(bgr[..., ::-1].transpose(2, 0, 1).copy()) / 255.0)
    bgra = _rand(8, 10, 4, seed=1)  # channels: 3 on a 4-channel PNG: IMREAD_COLOR drops alpha
    ds = YoloDetectionFolder(_write_ds(tmp_path / "b", {"f": (bgra, "")}, channels=3), "train")
    np.testing.assert_array_equal(ds.read(0), bgra[..., :3])


def test_empty_and_missing_label_files_give_no_boxes(tmp_path):
    ds = YoloDetectionFolder(
        _write_ds(tmp_path, {"e": (_rand(6, 6, 4), ""), "m": (_rand(6, 6, 4), None)}), "train"
    )
    for i in range(2):
        _, target = ds[i]
        assert target["boxes"].shape == (0, 4) and target["labels"].shape == (0,)


def test_synth_images_match_what_the_yolo_side_reads(tmp_path, fruit):
    from pickpoint.eval.dataset import load_split

    assert main(["synth", "--out", str(tmp_path), "--n", "3", "--size", "64x48", "--seed", "2",
                 "--split", "2:1:0", "--quiet"]) == 0  # fmt: skip
    for yml in (tmp_path / "data.yaml", fruit):  # pose labels (keypoints ignored), detection
        ds, split = YoloDetectionFolder(yml, "train"), load_split(yml, "train")
        assert len(ds) == len(split.images) and sum(len(t[0]) for t in ds.labels) > 0
        _same_as_yolo_side(ds, split)


def _same_as_yolo_side(ds, split):
    for i in range(len(ds)):
        np.testing.assert_array_equal(ds.read(i), split.read(i))
        np.testing.assert_allclose(ds[i][1]["boxes"], split.ground_truth[i].boxes, atol=1e-3)
        assert (ds[i][1]["labels"].numpy() - 1).tolist() == split.ground_truth[i].classes.tolist()


def test_dataset_errors_name_the_file_and_field(tmp_path):
    yml = _write_ds(tmp_path / "a", {"f": (_rand(6, 6, 3), "")}, channels=4)
    with pytest.raises(FileFormatError, match=r"data\.yaml: field 'test' missing"):
        YoloDetectionFolder(yml, "test")
    with pytest.raises(
        FileFormatError, match=r"f\.png: image has 3 channel.*field 'channels' is 4"
    ):
        YoloDetectionFolder(yml, "train")
    yml = _write_ds(tmp_path / "b", {"f": (_rand(6, 6, 3), "")}, channels=2)
    with pytest.raises(FileFormatError, match=r"field 'channels' must be 3 \(RGB\) or 4"):
        YoloDetectionFolder(yml, "train")
    yml = _write_ds(tmp_path / "c", {"f": (_rand(6, 6, 4), "5 0.5 0.5 0.1 0.1\n")})
    with pytest.raises(FileFormatError, match=r"f\.txt:1: class id '5' outside names \(0\.\.1\)"):
        YoloDetectionFolder(yml, "train")
    yml = _write_ds(tmp_path / "d", {"f": (_rand(6, 6, 4), "0 0.5 0.5 0.1\n")})
    with pytest.raises(FileFormatError, match=r"f\.txt:1: expected 5 columns"):
        YoloDetectionFolder(yml, "train")


def test_hflip_mirrors_boxes():
    image = torch.arange(2 * 3 * 100, dtype=torch.float32).reshape(2, 3, 100)
    out, t = hflip(
        image, {"boxes": torch.tensor([[10.0, 5.0, 30.0, 20.0]]), "labels": torch.ones(1)}
    )
    assert t["boxes"].tolist() == [[70.0, 5.0, 90.0, 20.0]]
    assert torch.equal(out[:, :, 0], image[:, :, 99])


# --- training, prediction, cost ----------------------------------------------------------------


class _Stop(Exception):
    pass


def test_train_lowers_the_loss_and_resumes_where_it_stopped(fruit, tmp_path, monkeypatch):
    import pickpoint.eval.torchvision_peers as tvp

    kw = {"batch": 4, "lr": 0.05, "seed": 0, "imgsz": 64}
    whole = train_peer(build_peer("ssdlite", 4, 1, 64), fruit, 4, out_dir=tmp_path / "a", **kw)
    assert len(whole["losses"]) == 4 and whole["losses"][-1] < whole["losses"][0]

    def interrupted(path, obj):  # the process dies once epoch 2 is saved
        save(path, obj)
        if path.name == "results.csv" and len(obj) == 2:
            raise _Stop

    save = tvp._save
    monkeypatch.setattr(tvp, "_save", interrupted)
    with pytest.raises(_Stop):
        train_peer(build_peer("ssdlite", 4, 1, 64), fruit, 4, out_dir=tmp_path / "b", **kw)
    monkeypatch.undo()
    assert json.loads((tmp_path / "b/state.json").read_text())["epoch"] == 2
    again = train_peer(build_peer("ssdlite", 4, 1, 64), fruit, 4, out_dir=tmp_path / "b", **kw)
    assert again["start_epoch"] == 2
    np.testing.assert_allclose(again["losses"], whole["losses"], rtol=1e-5)  # as if never stopped
    rows = list(csv.DictReader((tmp_path / "b/results.csv").open()))
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3, 4] and {"loss", "lr"} <= set(rows[0])
    assert set(torch.load(tmp_path / "b/last.pt", weights_only=True)) == set(
        build_peer("ssdlite", 4, 1, 64).state_dict()
    )
    with pytest.raises(
        ConfigError, match="resuming with lr=0.01 but the run was started with 0.05"
    ):
        train_peer(build_peer("ssdlite", 4, 1, 64), fruit, 5, 4, 0.01, 0, 64, tmp_path / "b")


def test_faster_rcnn_trains_on_the_same_data(fruit, tmp_path):
    model = build_peer("fasterrcnn", 4, 1, 64, box_batch_size_per_image=32)
    res = train_peer(model, fruit, 3, batch=4, lr=0.02, seed=0, imgsz=64, out_dir=tmp_path)
    rows = list(csv.DictReader((tmp_path / "results.csv").open()))
    assert res["losses"][-1] < res["losses"][0] and "loss_objectness" in rows[0]


def test_a_last_batch_of_one_image_is_dropped(fruit, tmp_path):
    res = train_peer(build_peer("ssdlite", 4, 1, 64), fruit, 1, 7, 0.01, 0, 64, tmp_path)
    assert np.isfinite(res["losses"]).all()  # 8 images, batch 7: one step, not a BatchNorm error


@pytest.mark.parametrize("name", ["fasterrcnn", "ssdlite"])
def test_predict_returns_pixel_boxes_and_0_based_classes(name):
    model = build_peer(name, 4, 2, 64)
    images = [_rand(48, 64, 4, seed=s) for s in range(3)]
    out = predict_peer(model, images, conf=0.001)
    assert len(out) == 3 and model.training  # mode restored
    for boxes, scores, classes in out:
        assert (
            boxes.dtype == np.float32 and scores.dtype == np.float32 and classes.dtype == np.int64
        )
        assert boxes.shape == (len(scores), 4) and classes.shape == scores.shape and len(scores)
        assert set(classes.tolist()) <= {0, 1} and (scores >= 0.001).all()
        assert (boxes[:, [0, 2]] <= 64 + 1e-3).all() and (boxes[:, [1, 3]] <= 48 + 1e-3).all()
    with pytest.raises(ShapeError, match=r"images\[0\]: expected \(H, W, 4\)"):
        predict_peer(model, [_rand(8, 8, 3)])


def test_predict_maps_torchvision_labels_back_to_yolo_classes():
    model = build_peer("ssdlite", 3, 2, 64)
    fixed = {"boxes": torch.tensor([[1.0, 2.0, 3.0, 4.0]] * 2), "scores": torch.tensor([0.9, 0.5]),
             "labels": torch.tensor([2, 1])}  # fmt: skip
    model.forward = lambda images: [fixed for _ in images]
    (boxes, scores, classes), _ = predict_peer(model, [_rand(8, 8, 3)] * 2)
    assert classes.tolist() == [1, 0] and boxes.tolist()[0] == [1, 2, 3, 4]
    np.testing.assert_allclose(scores, [0.9, 0.5])


def test_complexity_and_latency_are_counted():
    model = build_peer("ssdlite", 4, 1, 64)
    cx = peer_complexity(model, 4, 64)
    assert cx["params"] == sum(p.numel() for p in model.parameters()) and cx["gflops"] > 0
    rgb = peer_complexity(build_peer("ssdlite", 3, 1, 64), 3, 64)
    assert rgb["params"] == cx["params"] - 16 * 3 * 3  # one more input channel in the stem
    assert 0 < rgb["gflops"] < cx["gflops"]
    assert peer_latency_ms(model, 4, 64, repeats=2) > 0
    with pytest.raises(ConfigError, match="in_channels=3 but the peer takes 4"):
        peer_complexity(model, 3, 64)
