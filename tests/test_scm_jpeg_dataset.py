"""YOLO-SCM (seed 003 §3.1) trains on an ordinary Ultralytics detection dataset of RGB JPEGs.

Nothing pickpoint-specific in the data: 3 classes, JPEG photos, a ``data.yaml`` with only
``path``/``train``/``val``/``names`` (no ``channels``, ``encoding`` or other pickpoint keys).
``pickpoint train --model yolo-scm`` must train it for an epoch, keep the dataset's classes and
names in the checkpoint, train with the model's MPDIoU box loss, and predict class ids of the
dataset on a JPEG.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from pickpoint.cli import main

pytestmark = pytest.mark.slow

NAMES = {0: "a", 1: "b", 2: "c"}
SIZE = 96


def _photo(rng: np.random.Generator) -> tuple[np.ndarray, list[str]]:
    """An RGB uint8 photo of noise with 1-3 shapes and its YOLO label lines: class 0 = red
    rectangle, 1 = green disc, 2 = blue square outline."""
    img = rng.integers(0, 120, (SIZE, SIZE, 3), dtype=np.uint8)  # RGB noise
    lines = []
    for _ in range(int(rng.integers(1, 4))):
        cls = int(rng.integers(0, 3))
        w = h = int(rng.integers(SIZE // 5, SIZE // 2))
        x0, y0 = int(rng.integers(0, SIZE - w)), int(rng.integers(0, SIZE - h))
        colour = [(230, 30, 30), (30, 220, 40), (40, 60, 240)][cls]
        if cls == 0:
            cv2.rectangle(img, (x0, y0), (x0 + w - 1, y0 + h - 1), colour, -1)
        elif cls == 1:
            cv2.circle(img, (x0 + w // 2, y0 + h // 2), w // 2, colour, -1)
        else:
            cv2.rectangle(img, (x0, y0), (x0 + w - 1, y0 + h - 1), colour, 3)
        lines.append(f"{cls} {(x0 + w / 2) / SIZE:.6f} {(y0 + h / 2) / SIZE:.6f} "
                     f"{w / SIZE:.6f} {h / SIZE:.6f}")  # fmt: skip
    return img, lines


def write_jpeg_dataset(root: Path, n_train: int = 8, n_val: int = 4, seed: int = 0) -> Path:
    """A plain Ultralytics detection set of RGB JPEGs under ``root``; returns its data.yaml."""
    rng = np.random.default_rng(seed)
    for split, n in (("train", n_train), ("val", n_val)):
        (root / "images" / split).mkdir(parents=True)
        (root / "labels" / split).mkdir(parents=True)
        for i in range(n):
            img, lines = _photo(rng)
            path = root / "images" / split / f"photo_{i:02d}.jpg"
            # cv2 writes B, G, R: reverse the RGB array at the I/O boundary
            assert cv2.imwrite(str(path), img[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 92])
            (root / "labels" / split / f"photo_{i:02d}.txt").write_text("\n".join(lines) + "\n")
    data = root / "data.yaml"
    doc = {"path": str(root), "train": "images/train", "val": "images/val", "names": NAMES}
    data.write_text(yaml.safe_dump(doc, sort_keys=False))
    return data


def test_dataset_is_plain_rgb_jpeg(tmp_path):
    data = write_jpeg_dataset(tmp_path / "jpeg")
    doc = yaml.safe_load(data.read_text())
    assert set(doc) == {"path", "train", "val", "names"}  # no pickpoint keys
    first = sorted((tmp_path / "jpeg" / "images" / "train").iterdir())[0]
    assert first.read_bytes()[:3] == b"\xff\xd8\xff"  # a JPEG, not a PNG renamed
    assert cv2.imread(str(first), cv2.IMREAD_UNCHANGED).shape == (SIZE, SIZE, 3)


def test_yolo_scm_trains_on_a_three_class_jpeg_dataset(tmp_path, capsys):
    import torch

    from pickpoint.models import PickpointYOLO
    from pickpoint.models.losses import MPDIoUBboxLoss, PickpointDetectionLoss

    data = write_jpeg_dataset(tmp_path / "jpeg")
    argv = ["train", "--model", "yolo-scm", "--data", str(data), "--epochs", "1",
            "--imgsz", str(SIZE), "--batch", "4", "--workers", "0", "--device", "cpu",
            "--project", str(tmp_path / "runs"), "--name", "scm", "--seed", "0",
            "--set", "plots=False", "--set", "amp=False", "--set", "mosaic=0.0",
            "--set", "exist_ok=True"]  # fmt: skip
    assert main(argv) == 0
    assert "best weights:" in capsys.readouterr().out
    best = tmp_path / "runs" / "scm" / "weights" / "best.pt"
    model = PickpointYOLO(str(best))  # restricted loading, as a user would load it
    net = model.model
    head = net.model[-1]
    assert type(head).__name__ == "Detect" and head.nc == 3 and head.no == 3 + 4 * head.reg_max
    assert net.yaml["nc"] == 3 and net.yaml["channels"] == 3
    assert model.names == NAMES  # the checkpoint's names are the dataset's
    assert net.yaml["box_loss"] == "mpdiou"  # the YAML's MPDIoU, recorded in the checkpoint
    criterion = net.init_criterion()
    assert isinstance(criterion, PickpointDetectionLoss)
    assert isinstance(criterion.bbox_loss, MPDIoUBboxLoss)
    layers = {type(m).__name__ for m in net.model}
    assert {"SimAM", "CMUNeXt"} <= layers

    with torch.no_grad():  # raw head output: 4 box + 3 class rows per anchor
        raw = net.float().eval()(torch.zeros(1, 3, SIZE, SIZE))[0]
    assert raw.shape == (1, 4 + 3, (SIZE // 8) ** 2 + (SIZE // 16) ** 2 + (SIZE // 32) ** 2)

    photo = sorted((tmp_path / "jpeg" / "images" / "val").glob("*.jpg"))[0]
    res = model.predict(str(photo), imgsz=SIZE, conf=1e-4, max_det=50, verbose=False)[0]
    assert res.names == NAMES
    assert res.orig_shape == (SIZE, SIZE)
    boxes = res.boxes
    assert len(boxes) > 0  # at conf 1e-4 an epoch-old head still ranks candidates
    cls = boxes.cls.cpu().numpy()
    assert set(np.unique(cls).astype(int)) <= {0, 1, 2}
    assert np.array_equal(cls, np.round(cls))
    xyxy = boxes.xyxy.cpu().numpy()
    assert (xyxy >= -1e-3).all() and (xyxy <= SIZE + 1e-3).all()
    assert (xyxy[:, 2:] >= xyxy[:, :2]).all()
    conf = boxes.conf.cpu().numpy()
    assert ((conf >= 1e-4) & (conf <= 1.0)).all()
