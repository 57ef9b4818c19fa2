"""Branch segmentation at inference: :class:`Segmenter`, :func:`load_segmenter` and
:func:`validate_segmentation` (seed 003 §3.3's mIoU and fwIoU).

One geometry for every caller (:func:`pickpoint.models.segmentation.data.letterbox`): each image
is letterboxed to ``imgsz``, the logits are cropped to the image, resized (bilinear) to the
image's own size and arg-maxed. Scores are therefore taken **at the original mask resolution**,
never on a resized mask.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError, DTypeError, ShapeError

__all__ = ["Segmenter", "load_segmenter", "validate_segmentation"]


def _resolve_device(device: Any) -> Any:
    import torch

    text = str(device if device is not None else "cpu").strip().lower()
    if text.isdigit():
        text = f"cuda:{text}"
    try:
        dev = torch.device(text)
    except (RuntimeError, ValueError):
        raise ConfigError(f"device must be cpu, cuda, cuda:N or N, got {device!r}") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device {device!r}: CUDA is not available on this machine")
    return dev


def _check_image(img: Any, index: int | None = None) -> np.ndarray:
    where = "image" if index is None else f"image {index}"
    if not isinstance(img, np.ndarray):
        raise DTypeError(f"{where}: expected a numpy (H, W, 3) uint8 RGB array, got {type(img)}")
    if img.dtype != np.uint8:
        raise DTypeError(f"{where}: expected uint8 RGB, got {img.dtype}")
    if img.ndim != 3 or img.shape[2] != 3 or img.shape[0] < 1 or img.shape[1] < 1:
        raise ShapeError(f"{where}: expected shape (H, W, 3), got {img.shape}")
    return img


class Segmenter:
    """A DeepLab v3+ branch segmenter with its preprocessing (seed 003 §3.3).

    Args:
        model: the network (``torch.nn.Module``, logits (B, C, H, W)).
        variant: registry name; ``backbone`` its backbone.
        names: class names, index = class.
        imgsz: letterbox size (a multiple of 16).
        mean, std: RGB normalisation.
        device: ``"cpu"``, ``"cuda"``, ``"cuda:0"`` or ``"0"``.

    Example:
        >>> seg = load_segmenter("runs/segment/train/weights/best.pt")  # doctest: +SKIP
        >>> mask = seg.predict(rgb)  # (H, W) uint8 class indices  # doctest: +SKIP
    """

    def __init__(
        self,
        model: Any,
        variant: str,
        names: Sequence[str],
        imgsz: int,
        mean: Sequence[float],
        std: Sequence[float],
        backbone: str | None = None,
        device: Any = "cpu",
        ignore_index: int = 255,
    ) -> None:
        from pickpoint.models.segmentation.deeplab import OUTPUT_STRIDE

        if (
            isinstance(imgsz, bool)
            or not isinstance(imgsz, int)
            or imgsz < OUTPUT_STRIDE
            or (imgsz % OUTPUT_STRIDE)
        ):
            raise ConfigError(
                f"imgsz must be a positive multiple of {OUTPUT_STRIDE}, got {imgsz!r}"
            )
        self.device = _resolve_device(device)
        self.model = model.to(self.device)
        self.variant, self.backbone = variant, backbone
        self.names = list(names)
        self.imgsz = imgsz
        self.mean, self.std = tuple(mean), tuple(std)
        self.ignore_index = ignore_index

    @property
    def num_classes(self) -> int:
        return len(self.names)

    def _batches(self, images: list[np.ndarray], batch: int):
        import torch

        from pickpoint.models.segmentation.data import letterbox

        for start in range(0, len(images), batch):
            chunk = images[start : start + batch]
            boxes = [letterbox(img, self.imgsz, self.mean, self.std) for img in chunk]
            x = torch.from_numpy(np.stack([b[0] for b in boxes])).to(self.device)
            yield chunk, [b[1] for b in boxes], x

    def _run(self, images: Any, batch: int, fn) -> Any:
        """``fn`` of each image's (C, H, W) logits at the image's own size."""
        import torch
        import torch.nn.functional as F

        single = isinstance(images, np.ndarray)
        items = [images] if single else list(images)
        items = [_check_image(img, None if single else i) for i, img in enumerate(items)]
        if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
            raise ConfigError(f"batch must be a positive integer, got {batch!r}")
        out = []
        self.model.eval()
        with torch.inference_mode():
            for chunk, sizes, x in self._batches(items, batch):
                for img, (nh, nw), logit in zip(chunk, sizes, self.model(x), strict=True):
                    logit = logit[:, :nh, :nw].unsqueeze(0)
                    logit = F.interpolate(logit, size=img.shape[:2], mode="bilinear",
                                          align_corners=False)[0]  # fmt: skip
                    out.append(fn(logit))
        return out[0] if single else out

    def predict(self, images: np.ndarray | Sequence[np.ndarray], batch: int = 8) -> Any:
        """Class mask(s): (H, W, 3) uint8 RGB -> (H, W) uint8; a list -> a list, batched."""
        return self._run(images, batch, lambda z: z.argmax(0).to("cpu").numpy().astype(np.uint8))

    def predict_proba(self, images: np.ndarray | Sequence[np.ndarray], batch: int = 8) -> Any:
        """Softmax probabilities: (H, W, 3) uint8 -> (C, H, W) float32 (a list -> a list)."""
        return self._run(images, batch, lambda z: z.softmax(0).to("cpu").float().numpy())

    def __repr__(self) -> str:
        return (
            f"Segmenter(variant={self.variant!r}, backbone={self.backbone!r}, "
            f"names={self.names}, imgsz={self.imgsz}, device={str(self.device)!r})"
        )


def load_segmenter(
    path: str | Path,
    num_classes: int | None = None,
    device: Any = "cpu",
    imgsz: int | None = None,
) -> Segmenter:
    """A :class:`Segmenter` from a ``pickpoint train-seg`` checkpoint (``weights_only`` load).

    Args:
        path: ``best.pt`` / ``last.pt``.
        num_classes: class count the caller expects; another count is refused.
        device: where to run.
        imgsz: letterbox size (default: the training size stored in the checkpoint).

    Raises:
        CheckpointError: see :func:`pickpoint.models.segmentation.checkpoint.read_checkpoint`.
    """
    from pickpoint.models.segmentation.checkpoint import build_from_checkpoint, read_checkpoint

    ckpt = read_checkpoint(path, num_classes=num_classes)
    model = build_from_checkpoint(ckpt, path)
    return Segmenter(
        model, ckpt["variant"], ckpt["names"], int(imgsz or ckpt["imgsz"]), ckpt["mean"],
        ckpt["std"], backbone=ckpt["backbone"], device=device, ignore_index=ckpt["ignore_index"],
    )  # fmt: skip


def validate_segmentation(
    model: Segmenter | str | Path,
    data: Any,
    split: str = "val",
    imgsz: int | None = None,
    batch: int = 8,
    device: Any = "cpu",
) -> dict[str, Any]:
    """Per-class IoU, mIoU and fwIoU of a model on a ``seg.yaml`` split (seed 003 §3.3).

    Every image is predicted at its own size (module docstring); the masks of the split are
    scored together by :func:`pickpoint.eval.segmentation.segmentation_iou` (one confusion
    matrix over all pixels, ``ignore_index`` skipped).

    Args:
        model: a :class:`Segmenter` or a checkpoint path.
        data: ``seg.yaml`` path or :class:`~pickpoint.models.segmentation.data.SegDataConfig`.
        split: ``train``, ``val`` or ``test``.
        imgsz: letterbox size (default: the segmenter's).

    Returns:
        ``{"split", "images", "pixels", "miou", "fwiou", "iou": [per class, None if the class is
        in neither prediction nor ground truth], "iou_by_class": {name: iou}, "names"}``.
    """
    from pickpoint.eval.segmentation import segmentation_iou
    from pickpoint.models.segmentation.data import as_config, check_split, read_sample

    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise ConfigError(f"batch must be a positive integer, got {batch!r}")
    cfg = as_config(data)
    seg = model if isinstance(model, Segmenter) else load_segmenter(model, device=device)
    if cfg.num_classes != seg.num_classes:
        raise ConfigError(
            f"{cfg.yaml_path}: the dataset has {cfg.num_classes} classes ({', '.join(cfg.names)})"
            f" but the model has {seg.num_classes} ({', '.join(seg.names)})"
        )
    if imgsz is not None and imgsz != seg.imgsz:
        seg = Segmenter(seg.model, seg.variant, seg.names, imgsz, seg.mean, seg.std,
                        seg.backbone, seg.device, seg.ignore_index)  # fmt: skip
    samples = check_split(cfg, split)
    gts, preds = [], []
    for start in range(0, len(samples), batch):
        pairs = [read_sample(i, m, cfg) for i, m in samples[start : start + batch]]
        masks = seg.predict([p[0] for p in pairs], batch=batch)
        gts += [p[1].ravel() for p in pairs]
        preds += [m.ravel() for m in masks]
    gt, pred = np.concatenate(gts), np.concatenate(preds)
    scores = segmentation_iou(gt, pred, cfg.num_classes, cfg.ignore_index)
    iou = [None if not np.isfinite(v) else float(v) for v in scores["iou"]]
    return {
        "split": split,
        "images": len(samples),
        "pixels": int((gt != cfg.ignore_index).sum()),
        "miou": float(scores["miou"]),
        "fwiou": float(scores["fwiou"]),
        "iou": iou,
        "iou_by_class": dict(zip(cfg.names, iou, strict=True)),
        "names": list(cfg.names),
    }
