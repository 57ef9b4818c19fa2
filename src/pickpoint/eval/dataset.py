"""Reading an Ultralytics pose dataset split for pickpoint's own evaluation."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from pickpoint.errors import FileFormatError
from pickpoint.eval.instances import Instances
from pickpoint.files import read_yaml
from pickpoint.rgbd.images import image_size, read_image

__all__ = ["SplitData", "load_split", "resolve_data_yaml"]

_IMG = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def resolve_data_yaml(path: str | Path) -> tuple[dict[str, Any], Path]:
    """Read ``data.yaml``; returns the dict and the dataset root.

    A relative ``path`` (including ``.``) is taken relative to the YAML's own folder - the
    meaning pickpoint's writer gives it; Ultralytics would resolve it against the working
    directory, so :func:`absolute_data_yaml` writes a copy with the root made absolute.
    """
    path = Path(path)
    data = read_yaml(path, "data.yaml")
    if not isinstance(data, dict):
        raise FileFormatError(f"{path}: expected a mapping")
    root = Path(data.get("path") or ".")
    if not root.is_absolute():
        root = (path.parent / root).resolve()
    return data, root


def absolute_data_yaml(src: str | Path, dst: str | Path, channels: int | None = None) -> Path:
    """Copy ``data.yaml`` with an absolute ``path`` and optionally another ``channels``.

    ``channels: 3`` on a 4-channel RGBA dataset makes Ultralytics read the colour only
    (``cv2.IMREAD_COLOR`` drops alpha), which is how the RGB rows of seed 000 Table 1 train on
    the same images as the RGB-D rows.
    """
    data, root = resolve_data_yaml(src)
    data = dict(data)
    data["path"] = str(root)
    if channels is not None:
        data["channels"] = int(channels)
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_text(yaml.safe_dump(data, sort_keys=False))
    return dst


@dataclass
class SplitData:
    """Images of one split with their ground truth (corner-origin pixels, as the labels)."""

    images: list[Path]
    ground_truth: list[Instances]
    names: dict[int, str]
    kpt_shape: tuple[int, int]
    channels: int

    def read(self, i: int, channels: int | None = None) -> np.ndarray:
        """Image ``i`` as the network sees it: B, G, R[, D] uint8 (Ultralytics' loader order)."""
        ch = channels or self.channels
        flag = cv2.IMREAD_UNCHANGED if ch == 4 else cv2.IMREAD_COLOR
        img = read_image(self.images[i], flag, "test image")  # bounded (docs/trust.md)
        if ch == 4 and (img.ndim != 3 or img.shape[2] != 4):
            raise FileFormatError(f"{self.images[i]}: expected 4 channels, got {img.shape}")
        return img


def load_split(data_yaml: str | Path, split: str = "test") -> SplitData:
    """Images and YOLO labels of ``split`` (``train``/``val``/``test``): pose labels when the
    data.yaml has ``kpt_shape``, detection labels (boxes only) when it has none.

    The split is one image folder or, as Ultralytics allows, a list of folders (relative to
    the data set's root); the images of all of them are read in the order of their file names
    (a folder of links to the same files reads the same). Two images of one name are refused.
    """
    from ultralytics.data.utils import img2label_paths

    from pickpoint.data.formats.yolo_pose import DETECTION, read_labels

    data, root = resolve_data_yaml(data_yaml)
    if split not in data:
        raise FileFormatError(f"{data_yaml}: no {split!r} split")
    folders = data[split] if isinstance(data[split], list) else [data[split]]
    if not folders or not all(isinstance(f, str) and f for f in folders):
        raise FileFormatError(f"{data_yaml}: split {split!r} must be a folder or a list of "
                              f"folders, got {data[split]!r}")  # fmt: skip
    images = []
    for folder in folders:
        img_dir = root / folder
        if not img_dir.is_dir():
            raise FileFormatError(f"{img_dir}: image folder of split {split!r} not found")
        images += [p for p in img_dir.iterdir() if p.suffix.lower() in _IMG]
    images.sort(key=lambda p: (p.name, str(p)))
    same = next((a for a, b in zip(images, images[1:], strict=False) if a.name == b.name), None)
    if same is not None:
        raise FileFormatError(f"{data_yaml}: split {split!r} has two images named {same.name} "
                              "(in two of its folders)")  # fmt: skip
    names = data.get("names", {})
    names = (
        dict(enumerate(names)) if isinstance(names, list) else {int(k): v for k, v in names.items()}
    )
    # a detection dataset (no kpt_shape) has boxes only: zero keypoints per object
    detection = "kpt_shape" not in data
    kpt_shape = (0, 3) if detection else tuple(data["kpt_shape"])
    gts = []
    for p, label in zip(images, map(Path, img2label_paths([str(p) for p in images])), strict=True):
        w, h = image_size(p)  # from the header, no decoding
        if not label.is_file():
            gts.append(Instances.empty(kpt_shape[0]))
            continue
        ann = read_labels(label, w, h, DETECTION if detection else kpt_shape)
        if not ann.objects:
            gts.append(Instances.empty(kpt_shape[0]))
            continue
        kp = np.stack([o.keypoints for o in ann.objects])
        gts.append(
            Instances(
                np.array([o.box for o in ann.objects]),
                np.array([o.cls for o in ann.objects]),
                None,
                kp[..., :2],
                kp[..., 2] > 0,
            )
        )
    return SplitData(images, gts, names, kpt_shape, int(data.get("channels", 3)))
