"""The tensor the pipeline feeds the model equals the one Ultralytics' dataloader builds."""

import cv2
import numpy as np
import pytest
import torch
import yaml

from pickpoint.models.factory import MODELS, load_cfg
from pickpoint.pipeline import HarvestPerception, PerceptionConfig
from pickpoint.rgbd import CameraRig, Intrinsics, RGBDFrame, fuse_rgbd, write_rgbd_png
from pickpoint.rgbd.encodings import (
    encoding_names,
    encoding_of_model,
    get_encoding,
    write_encoded_image,
)
from pickpoint.rgbd.toyscene import ToyScene, render_toy_scene


def test_pipeline_tensor_equals_dataloader_tensor(tmp_path, untrained):
    from ultralytics.cfg import get_cfg
    from ultralytics.data import build_yolo_dataset
    from ultralytics.models.yolo.pose import PosePredictor

    intr = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    color, depth, _ = render_toy_scene(ToyScene(), intr)
    frame = RGBDFrame(color, depth, CameraRig.from_intrinsics(intr), "toy")

    # Training side: the frame written as our dataset writer does, read by Ultralytics.
    (tmp_path / "images" / "val").mkdir(parents=True)
    (tmp_path / "labels" / "val").mkdir(parents=True)
    write_rgbd_png(tmp_path / "images" / "val" / "toy.png", fuse_rgbd(frame))
    (tmp_path / "labels" / "val" / "toy.txt").write_text("0 0.5 0.5 0.2 0.2 0.5 0.45 2\n")
    data = {"path": str(tmp_path), "train": "images/val", "val": "images/val", "channels": 4,
            "kpt_shape": [1, 3], "flip_idx": [0], "names": {0: "pickable", 1: "non-pickable"},
            "nc": 2}  # fmt: skip
    (tmp_path / "data.yaml").write_text(yaml.safe_dump(data))
    cfg = get_cfg(overrides={"imgsz": 320, "task": "pose", "cache": False})
    # As DetectionTrainer.build_dataset builds the validation set: rect batches, stride 32.
    ds = build_yolo_dataset(
        cfg, str(tmp_path / "images" / "val"), 1, data, mode="val", rect=True, stride=32
    )
    train_side = ds[0]["img"].float()[None] / 255.0  # (1, 4, H, W), as the trainer normalises

    # Inference side: the pipeline's array through Ultralytics' own predictor preprocessing.
    perceive = HarvestPerception(untrained, config=PerceptionConfig(imgsz=320))
    x, _, _ = perceive.prepare(frame)
    # The overrides Model.predict() passes (rect=True: minimal stride padding).
    pred = PosePredictor(overrides={"imgsz": 320, "device": "cpu", "verbose": False, "rect": True})
    pred.setup_model(untrained.model)
    pred.imgsz = (320, 320)
    pred.setup_source(x)
    infer_side = pred.preprocess([x])

    # Both resize the 640x480 frame to 320x240 (INTER_LINEAR) and centre it on grey (114);
    # the validation set pads rect batches by an extra half stride, the predictor minimally.
    def content(t):
        h, w = t.shape[2:]
        dh, dw = (h - 240) // 2, (w - 320) // 2
        return t[..., dh : dh + 240, dw : dw + 320], t[..., :dh, :]

    (a, pad_a), (b, pad_b) = content(infer_side), content(train_side)
    assert infer_side.shape == (1, 4, 256, 320) and train_side.shape[:3] == (1, 4, 256)
    assert torch.equal(a, b)
    assert torch.all(pad_a == 114 / 255) and torch.all(pad_b == 114 / 255)
    assert np.array_equal(x[..., 0], color[..., 2])  # channel 0 is blue: B, G, R, D
    assert np.array_equal(x[..., 3], fuse_rgbd(frame)[..., 3])  # channel 3 is the depth code
    # the pipeline's array is the bgrd encoding's, byte for byte
    cfg = perceive.config
    assert x.tobytes() == get_encoding("bgrd").encode(frame, cfg.near_mm, cfg.far_mm).tobytes()


# ---- one parity test per registered input encoding ---------------------------------------------


def _model_for(name: str):
    """(model, task, declares it): a randomly initialised model taking encoding ``name``, the
    first packaged model that declares it, else a pose model with its channel count."""
    from pickpoint.models import create

    torch.manual_seed(0)
    for card in MODELS.values():
        if load_cfg(card.name)[0]["input_encoding"] == name:
            return create(card.name, scale="n"), card.task, True
    ch = get_encoding(name).channels
    return create("yolov8n-pose-rgb", scale="n", channels=ch), "pose", False


@pytest.mark.parametrize("name", encoding_names())
def test_dataloader_tensor_equals_predictor_tensor_for_every_encoding(tmp_path, name):
    """Train/inference parity per encoding: the file the synth writer writes
    (``write_encoded_image(encode(frame))``), read by Ultralytics' dataloader, gives the tensor
    Ultralytics' predictor builds from ``encode(frame)``, the array the pipeline passes."""
    from ultralytics.cfg import get_cfg
    from ultralytics.data import build_yolo_dataset
    from ultralytics.models.yolo.detect import DetectionPredictor
    from ultralytics.models.yolo.pose import PosePredictor

    enc = get_encoding(name)
    model, task, declared = _model_for(name)
    if declared:
        assert encoding_of_model(model) is enc
    assert model.model.yaml["channels"] == enc.channels
    intr = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    color, depth, _ = render_toy_scene(ToyScene(), intr)
    frame = RGBDFrame(color, depth, CameraRig.from_intrinsics(intr), "toy")
    near, far = 300.0, 1000.0
    x = enc.encode(frame, near, far)

    # Training side: the file as the synth writer writes it, read by Ultralytics' dataloader.
    (tmp_path / "images" / "val").mkdir(parents=True)
    (tmp_path / "labels" / "val").mkdir(parents=True)
    write_encoded_image(tmp_path / "images" / "val" / "toy.png", x, enc, near, far)
    row = "0 0.5 0.5 0.2 0.2" + (" 0.5 0.45 2" if task == "pose" else "")
    (tmp_path / "labels" / "val" / "toy.txt").write_text(row + "\n")
    data = {"path": str(tmp_path), "train": "images/val", "val": "images/val",
            "channels": enc.channels, "encoding": name, "names": model.model.names,
            "nc": len(model.model.names)}  # fmt: skip
    if task == "pose":
        data.update(kpt_shape=[1, 3], flip_idx=[0])
    (tmp_path / "data.yaml").write_text(yaml.safe_dump(data))
    cfg = get_cfg(overrides={"imgsz": 320, "task": task, "cache": False})
    ds = build_yolo_dataset(
        cfg, str(tmp_path / "images" / "val"), 1, data, mode="val", rect=True, stride=32
    )
    train_side = ds[0]["img"].float()[None] / 255.0

    # Inference side: the encoded array through Ultralytics' own predictor preprocessing.
    predictor = PosePredictor if task == "pose" else DetectionPredictor
    pred = predictor(overrides={"imgsz": 320, "device": "cpu", "verbose": False, "rect": True})
    pred.setup_model(model.model)
    pred.imgsz = (320, 320)
    pred.setup_source(x)
    infer_side = pred.preprocess([x])

    def content(t):
        h, w = t.shape[2:]
        dh, dw = (h - 240) // 2, (w - 320) // 2
        return t[..., dh : dh + 240, dw : dw + 320], t[..., :dh, :]

    (a, pad_a), (b, pad_b) = content(infer_side), content(train_side)
    assert infer_side.shape == (1, enc.channels, 256, 320)
    assert train_side.shape[:3] == (1, enc.channels, 256)
    assert torch.equal(a, b)
    assert torch.all(pad_a == 114 / 255) and torch.all(pad_b == 114 / 255)
    # What the network sees, channel by channel (Ultralytics reverses 3-channel input to RGB).
    seen = (a[0] * 255).round().byte().permute(1, 2, 0).numpy()
    small = cv2.resize(x, (320, 240), interpolation=cv2.INTER_LINEAR)
    np.testing.assert_array_equal(seen, small[..., ::-1] if enc.channels == 3 else small)
