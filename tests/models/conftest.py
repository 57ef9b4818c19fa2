"""Fixtures for tests/models: a tiny synthetic RGB-D dataset in YOLO-pose / YOLO-detect layout.

Images are ordinary RGBA PNGs whose alpha channel holds 8-bit encoded depth (the convention of
``pickpoint.rgbd``); cv2 reads them as B, G, R, A=depth, which is the network's channel order.
Each image holds one or two "bunches": a coloured rectangle nearer the camera than the background
(larger depth value), with the picking point at the middle of its top edge.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT / "src") not in sys.path:  # allow running without an editable install
    sys.path.insert(0, str(ROOT / "src"))

NAMES = {0: "pickable", 1: "non-pickable"}


def _scene(
    rng: np.random.Generator, size: int
) -> tuple[np.ndarray, list[tuple[int, float, float, float, float, float, float]]]:
    """A (size, size, 4) uint8 B, G, R, D image and labels (cls, cx, cy, w, h, kx, ky) in 0..1."""
    img = np.empty((size, size, 4), np.uint8)
    img[..., :3] = rng.integers(20, 90, size=3, dtype=np.uint8)  # leafy background
    img[..., 3] = 40  # far background depth
    labels = []
    for _ in range(int(rng.integers(1, 3))):
        w, h = (int(v) for v in rng.integers(size // 5, size // 2, size=2))
        x0, y0 = int(rng.integers(0, size - w)), int(rng.integers(0, size - h))
        colour = rng.integers(120, 255, size=3, dtype=np.uint8)
        img[y0 : y0 + h, x0 : x0 + w, :3] = colour
        img[y0 : y0 + h, x0 : x0 + w, 3] = int(rng.integers(150, 250))
        cls = int(rng.integers(0, 2))
        labels.append(
            (
                cls,
                (x0 + w / 2) / size,
                (y0 + h / 2) / size,
                w / size,
                h / size,
                (x0 + w / 2) / size,
                y0 / size,
            )
        )
    return img, labels


def make_dataset(
    root: Path,
    task: str = "pose",
    channels: int = 4,
    n_train: int = 4,
    n_val: int = 2,
    size: int = 96,
    seed: int = 0,
) -> Path:
    """Write a tiny dataset under ``root`` and return its data.yaml path."""
    rng = np.random.default_rng(seed)
    for split, n in (("train", n_train), ("val", n_val)):
        (root / "images" / split).mkdir(parents=True, exist_ok=True)
        (root / "labels" / split).mkdir(parents=True, exist_ok=True)
        for i in range(n):
            img, labels = _scene(rng, size)
            out = img if channels == 4 else img[..., :3]
            assert cv2.imwrite(str(root / "images" / split / f"{i:03d}.png"), out)
            lines = []
            for cls, cx, cy, w, h, kx, ky in labels:
                row = f"{cls} {cx:.6f} {cy:.6f} {w:.6f} {h:.6f}"
                if task == "pose":
                    row += f" {kx:.6f} {ky:.6f} {2 if cls == 0 else 0}"
                lines.append(row)
            (root / "labels" / split / f"{i:03d}.txt").write_text("\n".join(lines) + "\n")
    data = {
        "path": str(root),
        "train": "images/train",
        "val": "images/val",
        "names": NAMES,
        "channels": channels,
    }
    if task == "pose":
        data.update(kpt_shape=[1, 3], flip_idx=[0])
    path = root / "data.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="session")
def pose_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """4-channel (B, G, R, D) YOLO-pose dataset: 2 classes, 1 keypoint."""
    return make_dataset(tmp_path_factory.mktemp("pose4"), task="pose", channels=4)


@pytest.fixture(scope="session")
def detect_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """4-channel YOLO-detect dataset (same scenes, boxes only)."""
    return make_dataset(tmp_path_factory.mktemp("det4"), task="detect", channels=4)


@pytest.fixture(scope="session")
def pose_data_rgb(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """3-channel YOLO-pose dataset."""
    return make_dataset(
        tmp_path_factory.mktemp("pose3"), task="pose", channels=3, n_train=2, n_val=1
    )


#: Training arguments that keep a 1-epoch run to seconds on 2 CPU cores.
TINY_TRAIN: dict = dict(
    epochs=1,
    imgsz=64,
    batch=2,
    workers=0,
    device="cpu",
    plots=False,
    val=True,
    amp=False,
    verbose=False,
    exist_ok=True,
    deterministic=False,
    mosaic=0.0,
)


@pytest.fixture(scope="session")
def tiny_train() -> dict:
    """A copy of :data:`TINY_TRAIN`."""
    return dict(TINY_TRAIN)
