"""Build any packaged model by name: ``pickpoint.models.create("starbl-yolo")``.

A timm-style registry (:data:`MODELS`) maps each name to its packaged YAML in
``pickpoint/models/cfg``, its task, default scale, the paper's complexity figures and the paper's
training recipe. :func:`create` returns a :class:`pickpoint.models.trainer.PickpointYOLO`, i.e. a
stock ``ultralytics.YOLO`` whose trainer honours the config's loss choice and RGB-D augmentation.
The YAML files are also ordinary Ultralytics model YAMLs: ``YOLO(cfg_path("starbl-yolo"))`` works
after ``import pickpoint.models``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from pickpoint.errors import ConfigError, FileFormatError

__all__ = ["MODELS", "ModelCard", "cfg_path", "create", "load_cfg", "model_names", "resolve"]

#: Seed 000 §3.1: no pre-trained weights, batch 16, SGD, lr0 0.001, momentum 0.937, weight decay
#: 5e-4, early stopping with patience 100. The paper gives no epoch count; 300 (Ultralytics' usual
#: from-scratch schedule, and seed 001's) is pickpoint's choice.
RECIPE_SEED000: dict[str, Any] = {
    "optimizer": "SGD",
    "lr0": 0.001,
    "momentum": 0.937,
    "weight_decay": 0.0005,
    "batch": 16,
    "pretrained": False,
    "patience": 100,
    "epochs": 300,
    "imgsz": 640,
}
#: Seed 001 §3.1.2: SGD, lr0 0.01, weight decay 0.005, three warm-up epochs with momentum 0.8 then
#: 0.937, 300 epochs, batch 16, 640 px, from scratch, NMS IoU threshold 0.3.
RECIPE_SEED001: dict[str, Any] = {
    "optimizer": "SGD",
    "lr0": 0.01,
    "momentum": 0.937,
    "weight_decay": 0.005,
    "warmup_epochs": 3.0,
    "warmup_momentum": 0.8,
    "epochs": 300,
    "batch": 16,
    "imgsz": 640,
    "pretrained": False,
    "iou": 0.3,
}
#: Seeds 002 and 003 give no detector hyper-parameters (002 trained in PaddlePaddle, §3.2; 003's
#: SGD/0.01 in §2 is for DeepLab v3+); Ultralytics' defaults from scratch, SGD for reproducibility.
RECIPE_DEFAULT: dict[str, Any] = {
    "optimizer": "SGD",
    "lr0": 0.01,
    "pretrained": False,
    "imgsz": 640,
}


@dataclass(frozen=True)
class ModelCard:
    """One packaged model: where its YAML is and what the paper reports for it."""

    name: str
    yaml: str
    task: str
    scale: str
    seed: str
    paper_params_m: float | None = None
    paper_gflops: float | None = None
    recipe: dict[str, Any] = field(default_factory=dict)
    aliases: tuple[str, ...] = ()
    note: str = ""
    #: Which Ultralytics summary the paper's counts match: ``fused`` (Conv + BN folded, seeds
    #: 000 and 003) or ``built`` (the model as built, seed 001's Tables 3-5).
    paper_basis: str = "fused"


def _ablation(suffix: str, row: str, rgbd: bool, params: float, gflops: float) -> ModelCard:
    ch = "rgbd" if rgbd else "rgb"
    d_row = ("+D" + row if row.startswith("+") else "+D") if rgbd else row
    return ModelCard(
        name=f"yolov8n-pose{suffix}-{ch}",
        yaml=f"yolov8n-pose{suffix}-{ch}.yaml",
        task="pose",
        scale="n",
        seed=f"seed 000 Table 1 row {d_row}",
        paper_params_m=params,
        paper_gflops=gflops,
        recipe=RECIPE_SEED000,
        aliases=(d_row.lower(),),
    )


#: Seed 001 Tables 3 and 4: the YOLOv8s baseline and YOLO-TMPPD's ablation rows (v4 is
#: ``yolo-tmppd``), with the paper's params / GFLOPs. Seed 001's figures match Ultralytics' summary
#: of the model *as built* (unfused: 11.424 M / 29.6 GFLOPs for the baseline), not the fused one
#: that seed 000 quotes (docs/decisions.md, "Seed 001 complexity is the unfused count").
_SEED001_VARIANTS = (
    ModelCard(
        "yolov8s-pose-tomato",
        "yolov8s-pose-tomato.yaml",
        "pose",
        "s",
        "seed 001 Tables 3-5 'YOLOv8' baseline",
        11.42,
        29.6,
        RECIPE_SEED001,
        paper_basis="built",
        note="stock YOLOv8s-pose layout with 4 classes and 4 keypoints; seed 001 counts unfused",
    ),
    ModelCard(
        "yolo-tmppd-v1",
        "yolo-tmppd-v1.yaml",
        "pose",
        "s",
        "seed 001 Table 4 v1 (+DWConv), Table 3 YOLO-DWConv",
        9.86,
        25.9,
        RECIPE_SEED001,
        paper_basis="built",
        aliases=("yolo-tmppd-dwconv",),
        note="alias yolo-tmppd-dwconv (Table 3's YOLO-DWConv, 9.87 M there)",
    ),
    ModelCard(
        "yolo-tmppd-v2",
        "yolo-tmppd-v2.yaml",
        "pose",
        "s",
        "seed 001 Table 4 v2 (+DWConv +CBAM)",
        10.27,
        26.3,
        RECIPE_SEED001,
        paper_basis="built",
        note="Woo et al. CBAM (r=16) adds 0.04 M where the paper's adds 0.41 M",
    ),
    ModelCard(
        "yolo-tmppd-v3",
        "yolo-tmppd-v3.yaml",
        "pose",
        "s",
        "seed 001 Table 4 v3 (+DWConv +CARAFE)",
        10.03,
        26.2,
        RECIPE_SEED001,
        paper_basis="built",
    ),
    ModelCard(
        "yolo-tmppd-ghostconv",
        "yolo-tmppd-ghostconv.yaml",
        "pose",
        "s",
        "seed 001 Table 3 YOLO-GhostConv",
        10.65,
        27.8,
        RECIPE_SEED001,
        paper_basis="built",
        note="Ultralytics' GhostConv in place of the four strided backbone convs",
    ),
)

_CARDS = [
    ModelCard(
        "starbl-yolo",
        "starbl-yolo.yaml",
        "pose",
        "n",
        "seed 000 §2.2, Table 1 'Full model'",
        2.721,
        7.7,
        RECIPE_SEED000,
        aliases=("+d+s+c+l", "full"),
        note="L1 keypoint loss; C2f-Star stacked as in the paper's count",
    ),
    _ablation("", "Baseline", False, 3.078, 8.3),
    _ablation("", "Baseline", True, 3.078, 8.4),
    _ablation("-s", "+S", False, 2.715, 7.7),
    _ablation("-s", "+S", True, 2.715, 7.7),
    _ablation("-c", "+C", False, 3.084, 8.3),
    _ablation("-c", "+C", True, 3.085, 8.4),
    _ablation("-sc", "+S+C", False, 2.721, 7.7),
    _ablation("-sc", "+S+C", True, 2.721, 7.7),
    ModelCard(
        "yolo-tmppd",
        "yolo-tmppd.yaml",
        "pose",
        "s",
        "seed 001 §2.5, Table 4 v4",
        10.44,
        26.6,
        RECIPE_SEED001,
        note="Woo et al. CBAM (r=16) is lighter than the paper's +0.41 M CBAM",
        paper_basis="built",
    ),
    *_SEED001_VARIANTS,
    ModelCard(
        "yolov7-tiny-ctd",
        "yolov7-tiny-ctd.yaml",
        "detect",
        "s",
        "seed 002 §2.2.5",
        None,
        None,
        RECIPE_DEFAULT,
        note="paper gives no complexity; Ultralytics' anchor-free head is heavier than IDetect",
    ),
    ModelCard(
        "yolo-scm",
        "yolo-scm.yaml",
        "detect",
        "s",
        "seed 003 §3.5",
        None,
        23.0,
        {**RECIPE_DEFAULT},
        note="placement of SimAM/CMUNeXt chosen by pickpoint (paper: ~23 GFLOPs)",
    ),
    ModelCard(
        "yolo-scm-simam",
        "yolo-scm-simam.yaml",
        "detect",
        "s",
        "seed 003 Table 5 row +SimAM",
        None,
        None,
        {**RECIPE_DEFAULT},
        note="YOLO11s + SimAM as placed in yolo-scm, CIoU; measured at 640 fused 9.413 M / 21.4 "
        "GFLOPs (= YOLO11s: SimAM has no parameters); the paper gives none",
    ),
]

#: name -> card, in documentation order.
MODELS: dict[str, ModelCard] = {c.name: c for c in _CARDS}
_ALIASES: dict[str, str] = {a: c.name for c in _CARDS for a in c.aliases}


def model_names() -> list[str]:
    """Names of all packaged models."""
    return list(MODELS)


def resolve(name: str) -> ModelCard:
    """The card for ``name`` or a Table 1 alias (``"+d+s"``); :class:`ConfigError` if unknown."""
    key = str(name).strip().lower()
    key = _ALIASES.get(key, key)
    if key.endswith((".yaml", ".yml")):
        key = Path(key).stem
    if key not in MODELS:
        raise ConfigError(f"unknown model {name!r}; packaged models are: {', '.join(MODELS)}")
    return MODELS[key]


def cfg_path(name: str) -> Path:
    """Filesystem path of the packaged YAML of model ``name``."""
    card = resolve(name)
    path = Path(str(resources.files("pickpoint.models") / "cfg" / card.yaml))
    if not path.is_file():
        raise FileFormatError(
            f"packaged config {path} for model {card.name!r} is missing from the install"
        )
    return path


def load_cfg(
    name_or_path: str | Path, scale: str | None = None, channels: int | None = None
) -> tuple[dict[str, Any], ModelCard | None]:
    """Model YAML dict for a packaged name or a YAML path, with ``scale`` and ``channels`` applied.

    The returned dict always carries a consistent ``input_encoding`` (a name of
    :mod:`pickpoint.rgbd.encodings`), ``input_order`` and ``channels``. A YAML without
    ``input_encoding`` gets it from ``input_order`` (``BGR`` -> ``rgb``, ``BGRD`` -> ``bgrd``)
    or its channel count (:func:`~pickpoint.rgbd.encodings.encoding_of_cfg`).

    ``channels`` overrides the config's input, e.g. to train an RGB paper model on RGB-D data:
    4 -> ``bgrd`` unless the YAML's own encoding has 4 channels (``yolov7-tiny-ctd`` stays
    ``ctd``), 3 -> ``rgb``. Returns ``(cfg, card)``; ``card`` is ``None`` for a user YAML.
    """
    from ultralytics.nn.tasks import yaml_model_load

    from pickpoint.rgbd.encodings import encoding_of_cfg, get_encoding

    p = Path(str(name_or_path))
    card: ModelCard | None = None
    if p.suffix.lower() in (".yaml", ".yml") and (p.is_file() or p.parent != Path(".")):
        if not p.is_file():
            raise FileFormatError(f"model config {p} does not exist")
        cfg = yaml_model_load(p)
    else:
        card = resolve(str(name_or_path))
        cfg = yaml_model_load(cfg_path(card.name))
    cfg = copy.deepcopy(cfg)
    if not isinstance(cfg.get("backbone"), list) or not isinstance(cfg.get("head"), list):
        raise FileFormatError(f"model config {name_or_path} has no 'backbone'/'head' lists")
    scales = cfg.get("scales") or {}
    scale = scale or (card.scale if card else None) or cfg.get("scale") or next(iter(scales), "")
    if scales and scale not in scales:
        raise ConfigError(
            f"scale {scale!r} is not defined for {name_or_path}; available: {sorted(scales)}"
        )
    cfg["scale"] = scale
    where = f"model config {name_or_path}"
    enc = encoding_of_cfg(cfg, where=where)
    if "input_encoding" in cfg:  # the declared keys must agree with the declared encoding
        order = cfg.get("input_order")
        if order is not None and str(order) != enc.input_order:
            raise ConfigError(
                f"{where}: input_order {order!r} contradicts input_encoding {enc.describe()}, "
                f"whose order is {enc.input_order!r}; drop input_order or make them agree"
            )
        declared = cfg.get("channels")
        if declared is not None and declared != enc.channels:
            raise ConfigError(
                f"{where}: channels {declared!r} contradicts input_encoding {enc.describe()}, "
                f"which has {enc.channels} channels"
            )
    if channels is not None:
        if channels not in (3, 4):
            raise ConfigError(f"channels must be 3 (BGR) or 4 (BGR + depth), got {channels}")
        if enc.channels != channels:
            enc = get_encoding("bgrd" if channels == 4 else "rgb")
    cfg["channels"] = enc.channels
    cfg["input_order"] = enc.input_order
    cfg["input_encoding"] = enc.name
    return cfg, card


def create(
    name: str | Path,
    scale: str | None = None,
    channels: int | None = None,
    verbose: bool = False,
    trust_checkpoint: bool = False,
    **overrides: Any,
):
    """Build packaged model ``name`` (or a YAML path, or load a checkpoint) as a
    :class:`PickpointYOLO`.

    Args:
        name: a name from :func:`model_names`, a Table 1 alias (``"+d+s"``) or a model YAML path.
        scale: model scale letter (default: the card's, e.g. ``n`` for StarBL-YOLO).
        channels: 3 or 4 to override the config's input.
        trust_checkpoint: for a ``.pt``: load with full trust (code in it runs); the default is
            restricted loading that refuses such files (docs/trust.md).
        overrides: extra top-level YAML keys, e.g. ``kpt_loss="oks"``, ``nc=3``.

    Example:
        >>> m = create("starbl-yolo")  # doctest: +SKIP
        >>> m.info()  # doctest: +SKIP
    """
    from pickpoint.models.trainer import PickpointYOLO

    return PickpointYOLO(
        str(name),
        verbose=verbose,
        scale=scale,
        channels=channels,
        trust_checkpoint=trust_checkpoint,
        **overrides,
    )
