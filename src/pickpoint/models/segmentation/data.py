"""The segmentation dataset (``seg.yaml``), its checks and the pixel transforms (seed 003 §3.3).

``seg.yaml`` (docs/segmentation.md)::

    path: .              # dataset root, relative to this file's folder (or absolute)
    train: images/train
    val: images/val
    test: images/test    # optional
    masks: masks         # the mask of images/<split>/<stem>.* is masks/<split>/<stem>.png
    names: {0: background, 1: branch}
    ignore_index: 255    # optional, default 255

``masks`` is either one folder, holding one sub-folder per split named like the split's image
folder (``images/train`` -> ``masks/train``), or a mapping ``{train: ..., val: ...}`` of mask
folders. Images are 3-channel PNG/JPEG (read with OpenCV, converted to RGB); masks are
single-channel uint8 PNGs of class indices, ``ignore_index`` marking pixels nobody scores.

Geometry, one rule for training and inference (docs/segmentation.md):

* **letterbox**: the image is scaled so that its longer side is ``imgsz`` (bilinear), placed at
  the top-left of an ``imgsz x imgsz`` canvas, and the rest padded with the mean colour (0 after
  normalisation); predictions are cropped back and resized to the original size.
* **training**: the letterbox scale times a random factor in [0.5, 2.0], padded (mask: ignore)
  to at least ``imgsz`` and randomly cropped to ``imgsz``; horizontal flip with probability 0.5;
  brightness, contrast and saturation each scaled by a factor in [0.8, 1.2]. Every draw comes
  from ``numpy.random.default_rng([seed, epoch, index])``: same seed, same batches, whatever the
  number of workers. Seed 003 describes no augmentation; these are DeepLab's usual ones.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pickpoint.errors import ConfigError, FileFormatError, ShapeError

__all__ = [
    "IMAGE_SUFFIXES",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "SegDataConfig",
    "SegTrainDataset",
    "augment",
    "check_split",
    "letterbox",
    "list_samples",
    "load_seg_yaml",
    "read_mask",
    "read_sample",
]

#: Image files a split folder may hold (other files are not images and are left alone).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
#: RGB normalisation (ImageNet statistics, the convention of smp's and timm's encoders).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
_KEYS = {"path", "train", "val", "test", "masks", "names", "ignore_index", "nc"}
_REQUIRED = ("train", "val", "masks", "names")
SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class SegDataConfig:
    """A parsed, checked ``seg.yaml``: absolute folders, class names, ignore value."""

    yaml_path: Path
    root: Path
    images: dict[str, Path]
    masks: dict[str, Path]
    names: tuple[str, ...]
    ignore_index: int = 255
    raw: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def num_classes(self) -> int:
        return len(self.names)


def _names(value: Any, where: str) -> tuple[str, ...]:
    if isinstance(value, dict):
        keys = list(value)
        if not all(isinstance(k, int) and not isinstance(k, bool) for k in keys):
            raise ConfigError(f"{where}: 'names' keys must be class indices 0, 1, ...; got {keys}")
        if sorted(keys) != list(range(len(keys))):
            raise ConfigError(
                f"{where}: 'names' must number the classes 0..{len(keys) - 1} without gaps; "
                f"got {sorted(keys)}"
            )
        value = [value[i] for i in range(len(keys))]
    if not isinstance(value, list) or not all(isinstance(n, str) and n for n in value):
        raise ConfigError(
            f"{where}: 'names' must be a mapping {{0: background, 1: branch}} or a list of "
            f"non-empty strings; got {value!r}"
        )
    if len(value) < 2:
        raise ConfigError(f"{where}: 'names' needs at least 2 classes (background and one more)")
    if len(set(value)) != len(value):
        raise ConfigError(f"{where}: 'names' repeats a class name: {value}")
    return tuple(value)


def _folder(root: Path, value: Any, where: str, key: str) -> Path:
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(f"{where}: '{key}' must be a folder path (text), got {value!r}")
    path = Path(value)
    path = path if path.is_absolute() else root / path
    if not path.is_dir():
        raise FileFormatError(f"{where}: '{key}' folder {path} does not exist")
    return path


def load_seg_yaml(path: str | Path) -> SegDataConfig:
    """Parse and check a ``seg.yaml`` (keys, types, folders); see the module docstring.

    Raises:
        ConfigError: missing or unknown keys, bad ``names``/``ignore_index``/``nc``.
        FileFormatError: the file or a folder it names does not exist, or the dataset is an
            interrupted writer's output (``.pickpoint-incomplete``).
    """
    from pickpoint.files import check_complete, read_yaml

    yaml_path = Path(path)
    where = str(yaml_path)
    doc = read_yaml(yaml_path, "segmentation dataset config")
    if not isinstance(doc, dict):
        raise ConfigError(f"{where}: expected a mapping with {', '.join(_REQUIRED)}, got {doc!r}")
    unknown = sorted(map(str, set(doc) - _KEYS))
    if unknown:
        raise ConfigError(f"{where}: unknown keys {unknown}; allowed: {', '.join(sorted(_KEYS))}")
    missing = [k for k in _REQUIRED if doc.get(k) is None]
    if missing:
        raise ConfigError(f"{where}: missing key(s) {', '.join(missing)} (docs/segmentation.md)")
    names = _names(doc["names"], where)
    if "nc" in doc and doc["nc"] != len(names):
        raise ConfigError(f"{where}: 'nc' is {doc['nc']!r} but 'names' lists {len(names)} classes")
    ignore = doc.get("ignore_index", 255)
    if isinstance(ignore, bool) or not isinstance(ignore, int) or not 0 <= ignore <= 255:
        raise ConfigError(f"{where}: 'ignore_index' must be an integer 0..255, got {ignore!r}")
    if ignore < len(names):
        raise ConfigError(
            f"{where}: 'ignore_index' {ignore} is a class index (names has {len(names)} classes)"
        )
    base = yaml_path.resolve().parent
    root = _folder(base, doc.get("path", "."), where, "path")
    check_complete(root, "segmentation dataset")
    images = {s: _folder(root, doc[s], where, s) for s in SPLITS if doc.get(s) is not None}
    masks_value = doc["masks"]
    if isinstance(masks_value, dict):
        extra = sorted(map(str, set(masks_value) - set(SPLITS)))
        if extra:
            raise ConfigError(f"{where}: 'masks' has keys {extra}; expected split names")
        absent = [s for s in images if masks_value.get(s) is None]
        if absent:
            raise ConfigError(f"{where}: 'masks' names no folder for split(s) {', '.join(absent)}")
        masks = {s: _folder(root, masks_value[s], where, f"masks.{s}") for s in images}
    else:
        mask_root = _folder(root, masks_value, where, "masks")
        masks = {s: _folder(mask_root, images[s].name, where, f"masks ({s})") for s in images}
    return SegDataConfig(yaml_path, root, images, masks, names, ignore, dict(doc))


def as_config(data: str | Path | SegDataConfig) -> SegDataConfig:
    """``data`` parsed if it is a path, unchanged if already a :class:`SegDataConfig`."""
    return data if isinstance(data, SegDataConfig) else load_seg_yaml(data)


def list_samples(cfg: SegDataConfig, split: str) -> list[tuple[Path, Path]]:
    """(image, mask) paths of ``split``, sorted by file name.

    Raises:
        ConfigError: the split is not in the YAML.
        FileFormatError: the folder has no image, two images share a stem, or an image has no
            mask (``<mask folder>/<stem>.png``).
    """
    if split not in cfg.images:
        have = ", ".join(cfg.images)
        raise ConfigError(f"{cfg.yaml_path}: has no '{split}' split (it has {have})")
    folder, mask_dir = cfg.images[split], cfg.masks[split]
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise FileFormatError(
            f"{folder}: no images ({', '.join(IMAGE_SUFFIXES)}) in the '{split}' split"
        )
    seen: dict[str, Path] = {}
    samples = []
    for image in files:
        if image.stem in seen:
            raise FileFormatError(
                f"{image} and {seen[image.stem]}: two images with one stem share the mask "
                f"{mask_dir / (image.stem + '.png')}"
            )
        seen[image.stem] = image
        mask = mask_dir / f"{image.stem}.png"
        if not mask.is_file():
            raise FileFormatError(f"{image}: no mask (expected {mask})")
        samples.append((image, mask))
    return samples


def read_mask(path: str | Path, num_classes: int, ignore_index: int) -> np.ndarray:
    """(H, W) uint8 class mask; refuses other dtypes, channels and values (naming them)."""
    from pickpoint.rgbd.images import read_image

    mask = read_image(path, cv2.IMREAD_UNCHANGED, "mask")
    if mask.dtype != np.uint8 or mask.ndim != 2:
        raise ShapeError(
            f"{path}: mask must be a single-channel uint8 PNG of class indices, got "
            f"{mask.dtype} with shape {mask.shape}"
        )
    bad = (mask >= num_classes) & (mask != ignore_index)
    if bad.any():
        values = np.unique(mask[bad])
        raise ConfigError(
            f"{path}: mask values {values[:8].tolist()} at {int(bad.sum())} pixels are neither a "
            f"class (0..{num_classes - 1}) nor ignore_index {ignore_index}"
        )
    return mask


def read_sample(image: Path, mask: Path, cfg: SegDataConfig) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) uint8 RGB image and its (H, W) uint8 mask, checked to have the same size."""
    from pickpoint.rgbd.frame import read_color

    rgb = read_color(image)
    m = read_mask(mask, cfg.num_classes, cfg.ignore_index)
    if m.shape != rgb.shape[:2]:
        raise ShapeError(
            f"{mask}: mask is {m.shape[1]}x{m.shape[0]} but its image {image} is "
            f"{rgb.shape[1]}x{rgb.shape[0]} (width x height)"
        )
    return rgb, m


def check_split(cfg: SegDataConfig, split: str) -> list[tuple[Path, Path]]:
    """:func:`list_samples` plus every mask decoded and checked against its image's header size
    and the classes, before any training starts. Returns the samples."""
    from pickpoint.rgbd.images import check_pixels, image_size

    samples = list_samples(cfg, split)
    for image, mask in samples:
        w, h = image_size(image)
        check_pixels(image, w, h, "colour image")
        m = read_mask(mask, cfg.num_classes, cfg.ignore_index)
        if m.shape != (h, w):
            raise ShapeError(
                f"{mask}: mask is {m.shape[1]}x{m.shape[0]} but its image {image} is {w}x{h} "
                "(width x height)"
            )
    return samples


def normalize(rgb: np.ndarray, mean=IMAGENET_MEAN, std=IMAGENET_STD) -> np.ndarray:
    """(H, W, 3) uint8/float RGB in 0..255 -> (3, H, W) float32 ``(x / 255 - mean) / std``."""
    x = rgb.astype(np.float32) / 255.0
    x = (x - np.asarray(mean, np.float32)) / np.asarray(std, np.float32)
    return np.ascontiguousarray(x.transpose(2, 0, 1))


def letterbox(
    rgb: np.ndarray, imgsz: int, mean=IMAGENET_MEAN, std=IMAGENET_STD
) -> tuple[np.ndarray, tuple[int, int]]:
    """Network input of one image: (3, imgsz, imgsz) float32 and the (h, w) of the image in it.

    The longer side becomes ``imgsz`` (bilinear), the image sits at the top-left, the padding is
    0 (the mean colour after normalisation).
    """
    h, w = rgb.shape[:2]
    scale = imgsz / max(h, w)
    nh, nw = max(1, min(imgsz, round(h * scale))), max(1, min(imgsz, round(w * scale)))
    resized = (
        cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_LINEAR) if (nh, nw) != (h, w) else rgb
    )
    out = np.zeros((3, imgsz, imgsz), np.float32)
    out[:, :nh, :nw] = normalize(resized, mean, std)
    return out, (nh, nw)


def _jitter(rgb: np.ndarray, rng: np.random.Generator, amount: float) -> np.ndarray:
    x = rgb.astype(np.float32)
    b, c, s = rng.uniform(1 - amount, 1 + amount, size=3)
    x = x * b
    grey = x @ np.array([0.299, 0.587, 0.114], np.float32)
    x = (x - grey.mean()) * c + grey.mean()
    grey = (x @ np.array([0.299, 0.587, 0.114], np.float32))[..., None]
    x = grey + (x - grey) * s
    return np.clip(x, 0, 255)


def augment(
    rgb: np.ndarray,
    mask: np.ndarray,
    imgsz: int,
    rng: np.random.Generator,
    scale: tuple[float, float] = (0.5, 2.0),
    flip: float = 0.5,
    jitter: float = 0.2,
    ignore_index: int = 255,
    mean=IMAGENET_MEAN,
    std=IMAGENET_STD,
    crop: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Training transform of one sample (module docstring): (3, C, C) float32 and (C, C) int64
    target with C = ``crop`` (``None``: ``imgsz``), both drawn from ``rng`` only. The scale
    stays relative to the letterbox at ``imgsz``, so ``crop < imgsz`` trains on crops at the
    inference resolution (thin branches keep their width in pixels)."""
    h, w = mask.shape
    crop = imgsz if crop is None else int(crop)
    s = imgsz / max(h, w) * float(rng.uniform(*scale))
    nh, nw = max(1, round(h * s)), max(1, round(w * s))
    img = cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_LINEAR)
    lab = cv2.resize(mask, (nw, nh), interpolation=cv2.INTER_NEAREST)
    img = _jitter(img, rng, jitter) if jitter > 0 else img.astype(np.float32)
    x = normalize(img, mean, std)
    ph, pw = max(nh, crop), max(nw, crop)
    canvas = np.zeros((3, ph, pw), np.float32)
    canvas[:, :nh, :nw] = x
    target = np.full((ph, pw), ignore_index, np.uint8)
    target[:nh, :nw] = lab
    top, left = int(rng.integers(0, ph - crop + 1)), int(rng.integers(0, pw - crop + 1))
    x = canvas[:, top : top + crop, left : left + crop]
    t = target[top : top + crop, left : left + crop]
    if rng.random() < flip:
        x, t = x[:, :, ::-1], t[:, ::-1]
    return np.ascontiguousarray(x), np.ascontiguousarray(t).astype(np.int64)


class SegTrainDataset:
    """Training samples of one split as (image tensor, target tensor), augmented per epoch.

    A map-style ``torch.utils.data.Dataset`` (duck-typed: ``__len__``/``__getitem__``); call
    :meth:`set_epoch` before each epoch so that each epoch draws new, reproducible crops.
    """

    def __init__(self, cfg: SegDataConfig, samples: list[tuple[Path, Path]], imgsz: int,
                 seed: int = 0, crop: int | None = None,
                 scale: tuple[float, float] = (0.5, 2.0)) -> None:  # fmt: skip
        self.cfg, self.samples, self.imgsz, self.seed, self.epoch = cfg, samples, imgsz, seed, 0
        self.crop, self.scale = crop, tuple(scale)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int):
        import torch

        rgb, mask = read_sample(*self.samples[index], self.cfg)
        rng = np.random.default_rng([self.seed, self.epoch, index])
        x, t = augment(rgb, mask, self.imgsz, rng, scale=self.scale,
                       ignore_index=self.cfg.ignore_index, crop=self.crop)  # fmt: skip
        return torch.from_numpy(x), torch.from_numpy(t)
