"""The torchvision peers of seed 002 §3.3 Table 3: Faster R-CNN and SSDLite on RGB and RGB-D.

Seed 002 §3.3 compares YOLOv7-tiny-CTD with YOLOv5-s, Faster R-CNN [41] and SSDLite [42], each
on RGB and RGB-D input (Table 3: mAP, recall, accuracy). The YOLO rows run on stock Ultralytics;
this module builds the other two from torchvision, trains them on pickpoint's YOLO-format
datasets (:class:`~pickpoint.eval._tv_data.YoloDetectionFolder`: the pixels the YOLO models
get) and predicts pixel boxes with 0-based classes, scored by the same code as the YOLO rows.

What differs from the paper (which names neither backbone, input size nor training recipe):

* Faster R-CNN is ``fasterrcnn_mobilenet_v3_large_fpn``, not [41]'s ResNet-50-FPN, which from
  scratch is 41.4 M parameters and 62 GFLOPs at 320 px (28 in the backbone; counted as
  :func:`peer_complexity` does): too much to train on this project's CPUs. MobileNetV3-FPN
  (19.0 M, backbone 1.2 GFLOPs) matches SSDLite's backbone. torchvision's 1000 eval proposals
  make the RoI head most of its 29 GFLOPs at 320 px (5.6 with ``rpn_pre_nms_top_n_test=150,
  rpn_post_nms_top_n_test=150``, the 320 px variant's). It keeps up to 300 detections
  (Ultralytics' ``max_det``) instead of 100.
* SSDLite is ``ssdlite320_mobilenet_v3_large`` resized to ``image_size`` squared; Faster R-CNN
  scales the long side to ``image_size`` (as Ultralytics' letterbox does).
* No pretraining (``weights=None, weights_backbone=None``; nothing is downloaded), hence
  trainable BatchNorm throughout.
* RGB-D: the backbone's first convolution gets 4 input channels, initialised by the builder's
  own scheme (MobileNetV3: Kaiming-normal fan-out; SSDLite: N(0, 0.03)); all other weights
  come from the same seed as the RGB model's. Channels are in file order (``bgrd``: B, G, R,
  D; ``ctd``: L, a, b, N); 3-channel input is R, G, B (:mod:`pickpoint.eval._tv_data`).
* Normalisation: RGB keeps each builder's default (ImageNet mean/std; SSDLite 0.5/0.5); 4
  channels get 0.5/0.5 each (ImageNet statistics belong to R, G, B, and nothing is
  pretrained). BatchNorm follows the stem, so this only changes conditioning.

Example:
    >>> model = build_peer("ssdlite", in_channels=4, num_classes=2, image_size=320)
    >>> model.transform.image_mean
    [0.5, 0.5, 0.5, 0.5]
"""

from __future__ import annotations

import copy
import csv
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from pickpoint.errors import CheckpointError, ConfigError, FileFormatError, ShapeError
from pickpoint.eval._tv_data import YoloDetectionFolder, collate, hflip, image_to_tensor

__all__ = [
    "PEER_NAMES",
    "YoloDetectionFolder",
    "build_peer",
    "load_peer_weights",
    "peer_complexity",
    "peer_in_channels",
    "peer_latency_ms",
    "predict_peer",
    "set_peer_size",
    "train_peer",
]

#: Peer name -> torchvision builder (seed 002 §3.3: Faster R-CNN [41], SSDLite [42]).
PEER_NAMES = ("fasterrcnn", "ssdlite")
_BUILDERS = {
    "fasterrcnn": "fasterrcnn_mobilenet_v3_large_fpn",
    "ssdlite": "ssdlite320_mobilenet_v3_large",
}
_WARMUP_START = 1e-3  # warm-up starts at lr * this (torchvision's detection reference)
_FINAL_LR = 0.01  # cosine ends at lr * this
_CLIP_NORM = 10.0  # gradient-norm clip: from-scratch detectors spike early
_RESUME_KEYS = ("data", "batch", "lr", "seed", "imgsz", "peer")


def _stem(model: nn.Module) -> tuple[str, nn.Conv2d]:
    for qual, mod in model.backbone.named_modules():
        if isinstance(mod, nn.Conv2d):
            return qual, mod
    raise ConfigError(f"{type(model).__name__}: no Conv2d in the backbone")  # pragma: no cover


def peer_in_channels(model: nn.Module) -> int:
    """Input channels of a peer (its backbone's first convolution)."""
    return _stem(model)[1].in_channels


def set_peer_size(model: nn.Module, image_size: int) -> None:
    """Set the network input size in place: Faster R-CNN scales the long side to
    ``image_size`` (``min_size = max_size``), SSDLite resizes to ``image_size`` squared."""
    if isinstance(image_size, bool) or not isinstance(image_size, int) or image_size < 32:
        raise ConfigError(f"image_size must be an integer >= 32 pixels, got {image_size!r}")
    t = model.transform
    t.min_size, t.max_size = (image_size,), image_size
    if t.fixed_size is not None:  # SSD
        t.fixed_size = (image_size, image_size)


def build_peer(
    name: str,
    in_channels: int = 3,
    num_classes: int = 1,
    image_size: int = 320,
    *,
    seed: int | None = 0,
    image_mean: Sequence[float] | None = None,
    image_std: Sequence[float] | None = None,
    **overrides: Any,
) -> nn.Module:
    """A randomly initialised torchvision peer (see the module docstring for the choices).

    Args:
        name: ``"fasterrcnn"`` or ``"ssdlite"`` (:data:`PEER_NAMES`).
        in_channels: 3 (RGB) or 4 (RGB-D, widened stem).
        num_classes: object classes *without* background; torchvision gets ``num_classes + 1``.
        image_size: network input size in pixels (:func:`set_peer_size`).
        seed: seeds the initial weights (in a forked RNG; ``None``: the global RNG).
        image_mean, image_std: per-channel normalisation overriding the defaults.
        overrides: passed to the torchvision builder (e.g. ``box_batch_size_per_image``).

    Raises:
        ConfigError: unknown ``name``, ``in_channels`` not 3/4, ``num_classes`` < 1, or a
            normalisation of the wrong length.
    """
    import torchvision.models.detection as det

    if name not in _BUILDERS:
        raise ConfigError(f"unknown peer {name!r}; choose one of {', '.join(PEER_NAMES)}")
    if isinstance(in_channels, bool) or in_channels not in (3, 4):
        raise ConfigError(f"in_channels must be 3 (RGB) or 4 (RGB-D), got {in_channels!r}")
    if isinstance(num_classes, bool) or not isinstance(num_classes, int) or num_classes < 1:
        raise ConfigError(f"num_classes must be a positive integer, got {num_classes!r}")
    kwargs = {"box_detections_per_img": 300} if name == "fasterrcnn" else {}
    kwargs.update(overrides)
    with torch.random.fork_rng(devices=[]):
        if seed is not None:
            torch.manual_seed(seed)
        builder = getattr(det, _BUILDERS[name])
        model = builder(weights=None, weights_backbone=None, num_classes=num_classes + 1, **kwargs)
        if in_channels != 3:
            qual, old = _stem(model)
            new = nn.Conv2d(
                in_channels, old.out_channels, old.kernel_size, old.stride, old.padding,
                old.dilation, old.groups, old.bias is not None, old.padding_mode,
            )  # fmt: skip
            if name == "ssdlite":
                nn.init.normal_(new.weight, 0.0, 0.03)  # torchvision ssdlite._normal_init
            else:
                nn.init.kaiming_normal_(new.weight, mode="fan_out")  # MobileNetV3's own init
            if new.bias is not None:
                nn.init.zeros_(new.bias)
            parent, _, leaf = qual.rpartition(".")
            setattr(model.backbone.get_submodule(parent), leaf, new)
    t = model.transform
    for attr, given in (("image_mean", image_mean), ("image_std", image_std)):
        value = [float(v) for v in (given if given is not None else [0.5] * 4)]
        if given is not None or in_channels == 4:  # else: the builder's RGB default
            if len(value) != in_channels:
                raise ConfigError(f"{attr} needs {in_channels} values, got {value}")
            setattr(t, attr, value)
    set_peer_size(model, image_size)
    model.peer_info = {"name": name, "in_channels": in_channels, "num_classes": num_classes}
    return model


def load_peer_weights(model: nn.Module, path: str | Path) -> nn.Module:
    """Load a :func:`train_peer` ``last.pt`` (a plain state_dict) with restricted unpickling
    (``weights_only=True``: no code from the file runs).

    Raises:
        CheckpointError: missing, unreadable, refused, or not this model's state_dict.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: peer weights not found")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        model.load_state_dict(state)
    except (RuntimeError, OSError, KeyError, TypeError, ValueError) as exc:
        detail = " ".join(str(exc).split())
        raise CheckpointError(f"{path}: not a state_dict of this peer ({detail:.300})") from None
    return model


def _lr_factor(it: int, total: int, warmup: int) -> float:
    """Linear warm-up from ``_WARMUP_START`` over ``warmup`` iterations, then cosine to
    ``_FINAL_LR``: a pure function of the global iteration, so resuming needs no scheduler."""
    cos = _FINAL_LR + (1 - _FINAL_LR) * 0.5 * (1 + math.cos(math.pi * min(it, total) / total))
    if it < warmup:
        cos *= _WARMUP_START + (1 - _WARMUP_START) * it / warmup
    return cos


def _save(path: Path, obj: Any) -> None:
    """Write ``obj`` (text, CSV rows or a torch object) to ``path`` atomically."""
    tmp = path.with_name(path.name + ".tmp")
    if isinstance(obj, str):
        tmp.write_text(obj, encoding="utf-8")
    elif isinstance(obj, list):  # results.csv rows
        cols = list(dict.fromkeys(["epoch", "loss", "lr", *sorted({k for r in obj for k in r})]))
        with tmp.open("w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, cols, restval="")
            w.writeheader()
            w.writerows(obj)
    else:
        torch.save(obj, tmp)
    os.replace(tmp, path)


def _resume(out: Path, args: dict, model: nn.Module, opt: torch.optim.Optimizer) -> tuple:
    """``(epochs done, history)`` of the run in ``out`` (``(0, [])`` for a new one), with the
    model and optimizer loaded from it."""
    if not ((out / "state.json").is_file() and (out / "last.pt").is_file()):
        return 0, []
    old_path = out / "args.json"
    old = json.loads(old_path.read_text(encoding="utf-8")) if old_path.is_file() else {}
    for key in _RESUME_KEYS:
        if key in old and old[key] != json.loads(json.dumps(args[key])):
            raise ConfigError(
                f"{out}: resuming with {key}={args[key]!r} but the run was started with "
                f"{old[key]!r}; use another out_dir or the same {key}"
            )
    try:
        saved = json.loads((out / "state.json").read_text(encoding="utf-8"))
        done, history = int(saved["epoch"]), list(saved["history"])
    except (ValueError, KeyError, TypeError) as exc:
        raise FileFormatError(f"{out / 'state.json'}: field 'epoch'/'history' ({exc})") from None
    load_peer_weights(model, out / "last.pt").to(args["device"])
    if (out / "optimizer.pt").is_file():
        opt.load_state_dict(torch.load(out / "optimizer.pt", map_location="cpu", weights_only=True))
    return done, history


def train_peer(
    model: nn.Module,
    data_yaml: str | Path,
    epochs: int,
    batch: int,
    lr: float,
    seed: int,
    imgsz: int,
    out_dir: str | Path,
    workers: int = 0,
    device: str = "cpu",
) -> dict[str, Any]:
    """Train ``model`` (in place: input size ``imgsz``, on ``device``) on the ``train`` split.

    SGD (momentum 0.9, weight decay 1e-4), per-step linear warm-up over the first epoch (at
    most 500 steps), cosine decay to 1 % of ``lr``, gradient norm clipped at 10, horizontal
    flip with probability 0.5; a last batch of one image is dropped (BatchNorm cannot train on
    it). Each epoch seeds torch's global RNG, the shuffle and the flips from ``(seed, epoch)``,
    so a resumed run repeats an uninterrupted one.

    Writes into ``out_dir``: ``last.pt`` (the state_dict, :func:`load_peer_weights`),
    ``optimizer.pt``, ``state.json`` (epochs done, per-epoch history), ``args.json``,
    ``results.csv`` (epoch, mean loss, lr at the epoch's last step, mean loss terms). With
    ``last.pt`` and ``state.json`` there, training continues after the saved epoch; ``data``,
    ``batch``, ``lr``, ``seed``, ``imgsz`` and the peer must match ``args.json``; more
    ``epochs`` extend a run, the cosine then laid over the new total.

    Returns:
        ``{"epochs", "start_epoch", "losses" (mean loss per epoch, all epochs), "last",
        "out_dir"}``.

    Raises:
        ConfigError: bad arguments, resume with other ones, or a non-finite loss.
        FileFormatError: dataset problems (:class:`YoloDetectionFolder`), bad ``state.json``.
    """
    if epochs < 1 or batch < 1 or not lr > 0:
        raise ConfigError(f"epochs, batch and lr must be positive, got {epochs}, {batch}, {lr}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = YoloDetectionFolder(data_yaml, "train")
    if len(data) < 2:
        raise ConfigError(f"{data_yaml}: the train split has {len(data)} image(s), 2 needed")
    if data.channels != peer_in_channels(model):
        raise ConfigError(
            f"{data_yaml}: channels is {data.channels} but the model takes "
            f"{peer_in_channels(model)}; build the peer with in_channels={data.channels}"
        )
    info = getattr(model, "peer_info", {})
    args = {"data": str(Path(data_yaml).resolve()), "batch": batch, "lr": lr, "seed": seed,
            "imgsz": imgsz, "peer": {**info, "class": type(model).__name__}, "epochs": epochs,
            "workers": workers, "device": str(device)}  # fmt: skip
    set_peer_size(model, imgsz)
    model.to(device)
    opt = torch.optim.SGD(model.parameters(), lr=lr, momentum=0.9, weight_decay=1e-4)
    start, history = _resume(out, args, model, opt)
    _save(out / "args.json", json.dumps(args, indent=2))
    drop_last = len(data) % batch == 1  # BatchNorm cannot train on one image of 1x1 maps
    per_epoch = len(data) // batch if drop_last else math.ceil(len(data) / batch)
    total, warmup = epochs * per_epoch, min(500, per_epoch)
    for epoch in range(start, epochs):
        ss = np.random.SeedSequence([seed, epoch])
        torch.manual_seed(int(ss.generate_state(1)[0]))
        rng = np.random.default_rng(ss)
        order = torch.Generator().manual_seed(int(ss.generate_state(2)[1]))
        loader = torch.utils.data.DataLoader(
            data, batch_size=batch, shuffle=True, generator=order, num_workers=workers,
            collate_fn=collate, drop_last=drop_last,
        )  # fmt: skip
        model.train()
        sums: dict[str, float] = {}
        for i, (images, targets) in enumerate(loader):
            for g in opt.param_groups:
                g["lr"] = lr * _lr_factor(epoch * per_epoch + i, total, warmup)
            pairs = [hflip(im, t) if rng.random() < 0.5 else (im, t)
                     for im, t in zip(images, targets, strict=True)]  # fmt: skip
            terms = model([p[0].to(device) for p in pairs],
                          [{k: v.to(device) for k, v in p[1].items()} for p in pairs])  # fmt: skip
            loss = sum(terms.values())
            if not torch.isfinite(loss):
                raise ConfigError(
                    f"training diverged in epoch {epoch + 1} (loss {loss.item()}); lower lr={lr}"
                )
            opt.zero_grad(set_to_none=True)
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), _CLIP_NORM)
            opt.step()
            for k, v in {"loss": loss, **terms}.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach()) / per_epoch
        history.append({"epoch": epoch + 1, **sums, "lr": opt.param_groups[0]["lr"]})
        _save(out / "last.pt", model.state_dict())
        _save(out / "optimizer.pt", opt.state_dict())
        _save(out / "state.json", json.dumps({"epoch": epoch + 1, "history": history}, indent=2))
        _save(out / "results.csv", history)
    return {"epochs": epochs, "start_epoch": start, "losses": [h["loss"] for h in history],
            "last": out / "last.pt", "out_dir": out}  # fmt: skip


@torch.no_grad()
def predict_peer(
    model: nn.Module, images: Sequence[np.ndarray], conf: float = 0.001, batch: int = 8
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Detections for (H, W, C) uint8 images in file order (as :meth:`YoloDetectionFolder.read`
    and :meth:`pickpoint.eval.dataset.SplitData.read` give them), in eval mode, ``batch`` at a
    time, at the model's input size, scored down to ``conf``.

    Returns:
        Per image ``(boxes (K, 4) float32 x0 y0 x1 y1 pixels of the input image, scores (K,)
        float32, classes (K,) int64 0-based)``.

    Raises:
        ShapeError / DTypeError: an image that is not (H, W, in_channels) uint8.
    """
    c = peer_in_channels(model)
    for i, shape in enumerate(np.shape(im) for im in images):
        if len(shape) != 3 or shape[2] != c:
            raise ShapeError(f"images[{i}]: expected (H, W, {c}) for this peer, got {shape}")
    device = next(model.parameters()).device
    owner = getattr(model, "roi_heads", model)  # Faster R-CNN: RoI head; SSD: the model
    was_training, old = model.training, owner.score_thresh
    owner.score_thresh = float(conf)
    model.eval()
    out = []
    try:
        for s in range(0, len(images), batch):
            x = [image_to_tensor(im).to(device) for im in images[s : s + batch]]
            for det in model(x):
                out.append((det["boxes"].cpu().numpy().astype(np.float32).reshape(-1, 4),
                            det["scores"].cpu().numpy().astype(np.float32),
                            det["labels"].cpu().numpy().astype(np.int64) - 1))  # fmt: skip
    finally:
        owner.score_thresh = old
        model.train(was_training)
    return out


def _cpu_copy(model: nn.Module, in_channels: int, imgsz: int) -> nn.Module:
    if in_channels != peer_in_channels(model):
        raise ConfigError(f"in_channels={in_channels} but the peer takes {peer_in_channels(model)}")
    net = copy.deepcopy(model).cpu().eval()
    set_peer_size(net, imgsz)
    return net


def peer_complexity(model: nn.Module, in_channels: int, imgsz: int) -> dict[str, float]:
    """Parameters and GFLOPs of one ``imgsz`` x ``imgsz`` frame, eval mode (on a CPU copy).

    GFLOPs come from ``torch.utils.flop_counter.FlopCounterMode``, which counts 2 FLOPs per
    multiply-add of convolutions and matrix products (``2 * c_in * c_out * k * k`` per output
    pixel) and nothing for BatchNorm, activations, pooling, RoIAlign or NMS: the convention of
    Ultralytics' ``get_flops`` (2 x THOP's MACs) for the layers that carry the cost. The frame
    is seeded uniform noise; Faster R-CNN's RoI head cost scales with the proposals the RPN
    keeps (at most 1000 in eval), so its count depends on the image.
    """
    from torch.utils.flop_counter import FlopCounterMode

    net = _cpu_copy(model, in_channels, imgsz)
    x = torch.rand(in_channels, imgsz, imgsz, generator=torch.Generator().manual_seed(0))
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        net([x])
    params = sum(p.numel() for p in model.parameters())
    return {"params": int(params), "gflops": counter.get_total_flops() / 1e9}


def peer_latency_ms(model: nn.Module, in_channels: int, imgsz: int, repeats: int = 5) -> float:
    """Median CPU milliseconds per frame at batch 1 for :func:`predict_peer` on an
    ``imgsz`` x ``imgsz`` uint8 frame (tensor conversion, normalise/resize, network, NMS,
    boxes back to pixels), after one warm-up call, with torch's current thread count."""
    from pickpoint.eval.efficiency import measure_latency

    net = _cpu_copy(model, in_channels, imgsz)
    img = np.random.default_rng(0).integers(0, 256, (imgsz, imgsz, in_channels), dtype=np.uint8)
    return measure_latency(lambda: predict_peer(net, [img]), runs=repeats, warmup=1).median_ms
