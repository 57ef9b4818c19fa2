"""pickpoint's YOLO-format detection datasets as a torch ``Dataset`` for the torchvision peers.

:class:`YoloDetectionFolder` reads a split of a dataset written by ``pickpoint synth`` or
``pickpoint convert`` (``data.yaml`` with ``train``/``val``/``test`` image folders relative to
the YAML, ``channels``, ``names``; labels in ``labels/<split>/<stem>.txt``) so that the
torchvision peers of seed 002 §3.3 Table 3 (:mod:`pickpoint.eval.torchvision_peers`) train on
the same pixels as the YOLO models:

* images are read with the flag Ultralytics' dataloader uses (``cv2.IMREAD_COLOR`` for
  ``channels: 3``, ``cv2.IMREAD_UNCHANGED`` for 4), 16-bit samples reduced to their high byte
  as Ultralytics does; when ``data.yaml`` names a registered ``encoding`` with that channel
  count the file goes through :func:`~pickpoint.rgbd.encodings.read_encoded_image` (same array,
  plus the marker check);
* :func:`image_to_tensor` then does what Ultralytics' ``Format`` does: a 3-channel array is
  reversed (B, G, R -> R, G, B), a 4-channel one stays in file order (``bgrd``: B, G, R, D;
  ``ctd``: L, a, b, N); values are divided by 255;
* label rows are ``cls cx cy w h`` normalised, optionally followed by the keypoint columns of
  a pose dataset (``5 + K * D`` columns for ``kpt_shape: [K, D]``), which are ignored; each box
  is validated like every pickpoint label reader
  (:func:`~pickpoint.data.formats.common.validate_object`); a missing or empty label file is a
  frame without objects.

Targets follow torchvision's detection convention: ``boxes`` (N, 4) float32 ``x0, y0, x1, y1``
pixels, ``labels`` (N,) int64 = YOLO class + 1 (0 is background).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from pickpoint.data.formats.common import ObjectAnn, validate_object
from pickpoint.data.formats.yolo_pose import read_data_yaml
from pickpoint.errors import DTypeError, FileFormatError, ShapeError
from pickpoint.files import check_complete
from pickpoint.rgbd.images import image_size, read_image

__all__ = ["YoloDetectionFolder", "collate", "hflip", "image_to_tensor", "read_network_image"]

_IMG = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
_NO_KPTS = np.zeros((0, 3))


def read_network_image(
    path: str | Path, channels: int, encoding: str | None = None, data_yaml: str = "data.yaml"
) -> np.ndarray:
    """Read ``path`` as Ultralytics' dataloader does for ``channels`` -> (H, W, C) uint8 in
    file order (B, G, R for 3 channels; the file's order, e.g. B, G, R, D, for 4).

    Raises:
        FileFormatError: unreadable file, or a channel count other than ``data_yaml``'s
            field ``channels`` (both named).
    """
    from pickpoint.rgbd.encodings import encoding_names, get_encoding, read_encoded_image

    path = Path(path)
    flag = cv2.IMREAD_COLOR if channels == 3 else cv2.IMREAD_UNCHANGED
    try:
        if encoding in encoding_names() and get_encoding(encoding).channels == channels:
            img = read_encoded_image(path, encoding)
        else:
            img = read_image(path, flag, f"{channels}-channel image")
    except ShapeError as exc:
        raise FileFormatError(f"{exc} ({data_yaml}: field 'channels' is {channels})") from None
    if img.dtype == np.uint16:  # Ultralytics' imread keeps the high byte
        img = (img >> 8).astype(np.uint8)
    got = img.shape[2] if img.ndim == 3 else 1
    if got != channels or img.dtype != np.uint8:
        raise FileFormatError(
            f"{path}: image has {got} channel(s) of {img.dtype} but {data_yaml}: field "
            f"'channels' is {channels} (8-bit expected)"
        )
    return img


def image_to_tensor(img: np.ndarray) -> torch.Tensor:
    """(H, W, C) uint8 in file order -> (C, H, W) float32 in [0, 1], channels as the network
    gets them: 3 channels reversed to R, G, B (Ultralytics' ``Format``), 4 kept as they are."""
    img = np.asarray(img)
    if img.dtype != np.uint8:
        raise DTypeError(f"image must be uint8 (as read from the file), got {img.dtype}")
    if img.ndim != 3 or img.shape[2] not in (3, 4) or 0 in img.shape:
        raise ShapeError(f"image must be (H, W, 3) or (H, W, 4), got shape {img.shape}")
    chw = img.transpose(2, 0, 1)
    if chw.shape[0] == 3:
        chw = chw[::-1]
    return torch.from_numpy(np.ascontiguousarray(chw)).float().div_(255.0)


def hflip(image: torch.Tensor, target: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict]:
    """Mirror a (C, H, W) image and its ``x0, y0, x1, y1`` pixel boxes left-right."""
    w = image.shape[-1]
    boxes = target["boxes"].clone()
    boxes[:, [0, 2]] = w - target["boxes"][:, [2, 0]]
    return image.flip(-1), {**target, "boxes": boxes}


def collate(batch: list[tuple[torch.Tensor, dict]]) -> tuple[list, list]:
    """torchvision detection batches: a list of images and a list of targets."""
    return [b[0] for b in batch], [b[1] for b in batch]


def _parse_labels(
    path: Path, width: int, height: int, n_classes: int, kpt_cols: int
) -> tuple[np.ndarray, np.ndarray]:
    if not path.is_file():
        return np.zeros((0, 4), np.float32), np.zeros(0, np.int64)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{path}: cannot read label file ({exc})") from None
    boxes, classes = [], []
    allowed = {5, 5 + kpt_cols}
    for i, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        where = f"{path}:{i}"
        if len(parts) not in allowed:
            want = " or ".join(str(n) for n in sorted(allowed))
            raise FileFormatError(
                f"{where}: expected {want} columns (class, cx, cy, w, h[, keypoints]), "
                f"got {len(parts)}"
            )
        try:
            vals = [float(p) for p in parts[:5]]
        except ValueError:
            raise FileFormatError(f"{where}: non-numeric value in {line.strip()!r}") from None
        if not np.isfinite(vals).all():
            raise FileFormatError(f"{where}: NaN or infinite value in {line.strip()!r}")
        if vals[0] != int(vals[0]) or not 0 <= vals[0] < n_classes:
            raise FileFormatError(
                f"{where}: class id {parts[0]!r} outside names (0..{n_classes - 1})"
            )
        cx, cy, bw, bh = vals[1:]
        box = ((cx - bw / 2) * width, (cy - bh / 2) * height, (cx + bw / 2) * width,
               (cy + bh / 2) * height)  # fmt: skip
        obj = validate_object(ObjectAnn(int(vals[0]), box, _NO_KPTS), width, height, where)
        boxes.append(obj.box)
        classes.append(obj.cls)
    return np.array(boxes, np.float32).reshape(-1, 4), np.array(classes, np.int64)


class YoloDetectionFolder(torch.utils.data.Dataset):
    """One split of a YOLO-format dataset: items ``(image, target)``.

    ``image``: (C, H, W) float32 in [0, 1] (:func:`image_to_tensor` of :meth:`read`);
    ``target``: ``{"boxes": (N, 4) float32 x0 y0 x1 y1 px, "labels": (N,) int64 cls + 1}``.
    Labels are parsed and validated on construction, images read on access.

    Raises:
        FileFormatError: ``data.yaml`` unreadable, without the split or with ``channels``
            other than 3/4; missing image folder; a bad label row; the first image's channel
            count differing from ``channels`` (every message names the file and field).

    Example:
        >>> ds = YoloDetectionFolder("data/synth/data.yaml", "train")  # doctest: +SKIP
        >>> image, target = ds[0]  # doctest: +SKIP
    """

    def __init__(self, data_yaml: str | Path, split: str = "train") -> None:
        from ultralytics.data.utils import img2label_paths

        self.data_yaml = Path(data_yaml)
        data: dict[str, Any] = read_data_yaml(self.data_yaml)
        root = Path(data.get("path") or ".")
        self.root = root if root.is_absolute() else (self.data_yaml.parent / root).resolve()
        check_complete(self.root)
        if not data.get(split):
            raise FileFormatError(
                f"{self.data_yaml}: field {split!r} missing (the image folder of split "
                f"{split!r}, relative to the dataset root)"
            )
        if not isinstance(data[split], str):
            raise FileFormatError(
                f"{self.data_yaml}: field {split!r} must be one image folder, got {data[split]!r}"
            )
        channels = data.get("channels", 3)
        if isinstance(channels, bool) or channels not in (3, 4):
            raise FileFormatError(
                f"{self.data_yaml}: field 'channels' must be 3 (RGB) or 4 (RGB-D), got {channels!r}"
            )
        self.split = split
        self.channels = int(channels)
        self.names: list[str] = data["names"]
        self.encoding = data.get("encoding")
        k, d = data.get("kpt_shape") or (0, 0)
        img_dir = self.root / data[split]
        if not img_dir.is_dir():
            raise FileFormatError(
                f"{img_dir}: image folder of split {split!r} ({self.data_yaml}: field {split!r}) "
                "not found"
            )
        self.images = sorted(p for p in img_dir.iterdir() if p.suffix.lower() in _IMG)
        self.labels = []
        for img, lab in zip(
            self.images, img2label_paths([str(p) for p in self.images]), strict=True
        ):
            w, h = image_size(img)  # header only
            self.labels.append(_parse_labels(Path(lab), w, h, len(self.names), k * d))
        if self.images:
            self.read(0)  # a channel mismatch fails here, not in the first training step

    def __len__(self) -> int:
        return len(self.images)

    def read(self, i: int) -> np.ndarray:
        """Image ``i`` as the YOLO models get it: (H, W, C) uint8 in file order."""
        return read_network_image(self.images[i], self.channels, self.encoding, str(self.data_yaml))

    def __getitem__(self, i: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        boxes, classes = self.labels[i]
        target = {"boxes": torch.from_numpy(boxes.copy()), "labels": torch.from_numpy(classes + 1)}
        return image_to_tensor(self.read(i)), target
