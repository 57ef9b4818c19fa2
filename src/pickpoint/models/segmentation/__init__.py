"""Seed 003's fruit-bearing branch segmentation: DeepLab v3+ in five variants (§3.3, Table 7).

Built on segmentation-models-pytorch (smp) with ``encoder_weights=None`` (nothing downloaded);
pickpoint adds a dilated DenseNet-121 encoder and the ResDense fused backbone
(:mod:`.encoders`), the softmax focal loss (:mod:`.losses`), the ``seg.yaml`` dataset
(:mod:`.data`), the trainer with seed 003's poly schedule (:mod:`.train`), restricted-unpickling
checkpoints (:mod:`.checkpoint`) and the :class:`Segmenter` (:mod:`.predict`).
docs/segmentation.md is the user's guide.

Importing this package is cheap; torch and smp load on first use of a name (PEP 562).

Example:
    >>> from pickpoint.models.segmentation import build_segmentation_model, variant_names
    >>> variant_names()
    ['xception-ce', 'resnet-ce', 'densenet121-ce', 'resnet-focal', 'resdense-focal']
    >>> model = build_segmentation_model("resdense-focal", num_classes=2)  # doctest: +SKIP
    >>> seg = load_segmenter("runs/segment/train/weights/best.pt", num_classes=2)  # doctest: +SKIP
    >>> mask = seg.predict(rgb)  # (H, W) uint8  # doctest: +SKIP
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "SEG_VARIANTS",
    "FocalLoss",
    "Segmenter",
    "SegTrainResult",
    "build_segmentation_model",
    "count_parameters",
    "load_seg_yaml",
    "load_segmenter",
    "poly_lr",
    "register_encoders",
    "train_segmentation",
    "validate_segmentation",
    "variant_names",
    "variant_table",
]

_PKG = "pickpoint.models.segmentation"
#: Public name -> defining submodule (imported on first access).
_LAZY = {
    "SEG_VARIANTS": "deeplab",
    "build_segmentation_model": "deeplab",
    "count_parameters": "deeplab",
    "variant_names": "deeplab",
    "variant_table": "deeplab",
    "register_encoders": "encoders",
    "FocalLoss": "losses",
    "load_seg_yaml": "data",
    "Segmenter": "predict",
    "load_segmenter": "predict",
    "validate_segmentation": "predict",
    "SegTrainResult": "train",
    "poly_lr": "train",
    "train_segmentation": "train",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f"{_PKG}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {_PKG!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
