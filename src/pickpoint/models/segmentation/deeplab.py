"""Seed 003's five DeepLab v3+ variants by name: ``build_segmentation_model("resdense-focal", 2)``.

A timm-style registry (:data:`SEG_VARIANTS`, like :data:`pickpoint.models.factory.MODELS`):
each name maps to an smp encoder, a loss and the row of seed 003 §3.3 Table 7 it reproduces. Every
model is ``segmentation_models_pytorch.DeepLabV3Plus`` with ``encoder_weights=None`` (nothing is
downloaded), ``encoder_output_stride=16`` (DeepLab v3+'s usual training stride) and a softmax head
of ``num_classes`` channels.

Seed 003 names the backbones only ("Xception", "ResNet", "DenseNet121", "ResDense"); the depth of
the ResNet and the Xception are pickpoint's choice, and each variant takes a ``backbone``
override (docs/segmentation.md):

* ResNet: **ResNet-18** by default. The paper trained on a V100; pickpoint's reference machine
  is a 2-core CPU, where a DeepLab v3+ ResNet-50 step costs about 2.8x a ResNet-18 one. Any of
  ``resnet18/34/50/101`` can be asked for (``--backbone resnet50``).
* Xception: timm's **xception41** (smp name ``tu-xception41``), the "aligned Xception" that the
  DeepLab v3+ paper introduced (``xception65`` and ``xception71`` are the overrides). smp's own
  ``xception`` encoder (Chollet's original network) refuses dilated mode, and DeepLab v3+ needs
  output stride 16 or 8.
* DenseNet121 and ResDense use pickpoint's encoders (:mod:`.encoders`), registered with smp.

The only figures seed 003 prints for Table 7 are those of the best row, ResDense-Focal: mIoU
0.797248 and fwIoU 0.981818 (§4); the other rows' numbers are not in the text.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pickpoint.errors import ConfigError

__all__ = [
    "OUTPUT_STRIDE",
    "SEG_VARIANTS",
    "SegVariant",
    "build_segmentation_model",
    "count_parameters",
    "encoder_name",
    "get_variant",
    "variant_names",
    "variant_table",
]

#: DeepLab v3+'s encoder output stride used for every variant (training stride of DeepLab v3+;
#: seed 003 gives none). Image sides must be multiples of it.
OUTPUT_STRIDE = 16


@dataclass(frozen=True)
class SegVariant:
    """One row of seed 003 §3.3 Table 7: backbone family, default backbone, loss.

    ``encoder`` is a pattern with ``{backbone}`` replaced by the chosen backbone to give the smp
    encoder name; ``backbones`` are the allowed overrides (empty: none).
    """

    name: str
    table7_row: str
    encoder: str
    backbone: str
    backbones: tuple[str, ...]
    loss: str
    note: str
    paper_miou: float | None = None
    paper_fwiou: float | None = None


_RESNETS = ("resnet18", "resnet34", "resnet50", "resnet101")

#: Name -> variant, in the order of seed 003 §3.3's list.
SEG_VARIANTS: dict[str, SegVariant] = {
    v.name: v
    for v in (
        SegVariant(
            "xception-ce", "Xception", "tu-{backbone}", "xception41",
            ("xception41", "xception65", "xception71"), "ce",
            "seed 003 §3.3 Table 7 'Xception', cross-entropy; timm's aligned Xception because "
            "smp's 'xception' refuses output stride 16",
        ),
        SegVariant(
            "resnet-ce", "ResNet-CE", "{backbone}", "resnet18", _RESNETS, "ce",
            "seed 003 §3.3 Table 7 'ResNet-CE'; ResNet-18 by default (CPU budget)",
        ),
        SegVariant(
            "densenet121-ce", "DenseNet121", "pickpoint-densenet121", "densenet121", (), "ce",
            "seed 003 §3.3 Table 7 'DenseNet121', cross-entropy (the -CE of §3.3's training "
            "text); pickpoint's dilated DenseNet-121 encoder",
        ),
        SegVariant(
            "resnet-focal", "ResNet-Focal", "{backbone}", "resnet18", _RESNETS, "focal",
            "seed 003 §3.3 Table 7 'ResNet-Focal': ResNet-CE with focal loss",
        ),
        SegVariant(
            "resdense-focal", "ResDense-Focal", "pickpoint-resdense{depth}", "resnet18",
            _RESNETS, "focal",
            "seed 003 §3.3 Table 7 'ResDense-Focal' (best: mIoU 0.797, fwIoU 0.982, §4); "
            "ResNet + DenseNet-121 in parallel, features concatenated per stage",
            paper_miou=0.797248, paper_fwiou=0.981818,
        ),
    )
}  # fmt: skip


def variant_names() -> list[str]:
    """Registered variant names, in seed 003's order."""
    return list(SEG_VARIANTS)


def get_variant(name: str) -> SegVariant:
    """The variant called ``name``; :class:`ConfigError` listing the names otherwise."""
    try:
        return SEG_VARIANTS[name]
    except (KeyError, TypeError):
        raise ConfigError(
            f"unknown segmentation model {name!r}; expected one of {', '.join(SEG_VARIANTS)}"
        ) from None


def _backbone(variant: SegVariant, backbone: str | None) -> str:
    if backbone is None or backbone == variant.backbone:
        return variant.backbone
    if backbone not in variant.backbones:
        allowed = ", ".join(variant.backbones) or f"only {variant.backbone}"
        raise ConfigError(f"{variant.name}: backbone must be one of {allowed}, got {backbone!r}")
    return backbone


def encoder_name(variant: str, backbone: str | None = None) -> str:
    """smp encoder name of ``variant`` with ``backbone`` (default: the variant's).

    Example:
        >>> encoder_name("resdense-focal", "resnet34")
        'pickpoint-resdense34'
    """
    v = get_variant(variant)
    b = _backbone(v, backbone)
    return v.encoder.format(backbone=b, depth=b.removeprefix("resnet"))


def build_segmentation_model(
    variant: str, num_classes: int, backbone: str | None = None, in_channels: int = 3
) -> Any:
    """A freshly initialised DeepLab v3+ of ``variant`` (no pretrained weights).

    Args:
        variant: one of :func:`variant_names`.
        num_classes: output channels (classes, softmax); at least 2.
        backbone: override of the variant's backbone (e.g. ``"resnet34"``).
        in_channels: image channels (3: RGB).

    Returns:
        ``smp.DeepLabV3Plus``; ``model(x)`` maps (B, in_channels, H, W) to (B, num_classes, H, W)
        logits for H, W multiples of :data:`OUTPUT_STRIDE`.

    Example:
        >>> import torch
        >>> m = build_segmentation_model("resnet-focal", 2).eval()
        >>> tuple(m(torch.zeros(1, 3, 64, 64)).shape)
        (1, 2, 64, 64)
    """
    if isinstance(num_classes, bool) or not isinstance(num_classes, int) or num_classes < 2:
        raise ConfigError(f"num_classes must be an integer >= 2, got {num_classes!r}")
    name = encoder_name(variant, backbone)
    import segmentation_models_pytorch as smp

    from pickpoint.models.segmentation.encoders import register_encoders

    register_encoders()
    return smp.DeepLabV3Plus(
        encoder_name=name,
        encoder_weights=None,
        encoder_output_stride=OUTPUT_STRIDE,
        in_channels=in_channels,
        classes=num_classes,
    )


def count_parameters(model: Any) -> int:
    """Number of parameters (trainable or not) of a torch module."""
    return int(sum(p.numel() for p in model.parameters()))


def _gflops(model: Any, imgsz: int) -> float:
    """GFLOPs of one (1, 3, imgsz, imgsz) forward pass, counted on a copy of ``model`` on the
    ``meta`` device (shapes only: nothing is computed, so it is instant even at 512 px)."""
    import copy

    import torch
    from torch.utils.flop_counter import FlopCounterMode

    meta = copy.deepcopy(model).eval().to("meta")
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        meta(torch.zeros(1, 3, imgsz, imgsz, device="meta"))
    return counter.get_total_flops() / 1e9


def variant_table(
    num_classes: int = 2,
    backbone: dict[str, str] | None = None,
    imgsz: int | None = None,
    print_table: bool = False,
) -> list[dict[str, Any]]:
    """Parameter counts (and, with ``imgsz``, GFLOPs of one image) of every variant.

    GFLOPs are ``torch.utils.flop_counter`` totals (2 FLOPs per multiply-add, convolutions and
    matrix products), the convention of Ultralytics' summaries. ``backbone`` maps a variant name
    to an override. With ``print_table`` the rows are also printed as a Markdown table.

    Returns:
        one dict per variant: ``variant``, ``table7_row``, ``encoder``, ``loss``, ``params``,
        ``params_m`` and (with ``imgsz``) ``gflops``.
    """
    rows = []
    for name, v in SEG_VARIANTS.items():
        chosen = (backbone or {}).get(name)
        model = build_segmentation_model(name, num_classes, chosen)
        row = {
            "variant": name,
            "table7_row": v.table7_row,
            "encoder": encoder_name(name, chosen),
            "loss": v.loss,
            "params": count_parameters(model),
        }
        row["params_m"] = round(row["params"] / 1e6, 2)
        if imgsz is not None:
            row["gflops"] = round(_gflops(model, imgsz), 1)
        rows.append(row)
    if print_table:
        cols = ["variant", "table7_row", "encoder", "loss", "params_m"]
        cols += ["gflops"] if imgsz is not None else []
        print("| " + " | ".join(cols) + " |")
        print("|" + "---|" * len(cols))
        for row in rows:
            print("| " + " | ".join(str(row[c]) for c in cols) + " |")
    return rows
