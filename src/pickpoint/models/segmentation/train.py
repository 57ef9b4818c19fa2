"""Training seed 003's DeepLab v3+ variants: SGD with the poly schedule (seed 003 §3.3 Formula 16).

:func:`train_segmentation` (``pickpoint train-seg``) trains one variant of
:data:`~pickpoint.models.segmentation.deeplab.SEG_VARIANTS` on a ``seg.yaml`` and writes an
Ultralytics-like run folder::

    runs/segment/train/        (train2, train3, ... unless exist_ok)
      args.yaml                the training arguments
      results.csv              per epoch: train loss, lr, val mIoU, fwIoU, per-class IoU, seconds
      weights/last.pt          after every epoch, with the optimizer state (resume)
      weights/best.pt          the epoch of best val mIoU

Recipe (seed 003 §3.3): SGD, 512 x 512 inputs, base learning rate 0.01, the learning rate set
before every iteration by Formula 16, ``lr = base_lr * (1 - iter / max_iter) ** power``
(:func:`poly_lr`), cross-entropy or focal loss as the variant says. The paper gives no power
(Fig. 21 plots several), momentum, weight decay, batch or epoch count: pickpoint uses DeepLab's
power 0.9, momentum 0.9 and weight decay 1e-4, batch 8 and 30 epochs.

Reproducible on CPU: the model is initialised after ``torch.manual_seed(seed)``; each epoch
reseeds torch (dropout) and the shuffling from ``(seed, epoch)`` and each sample's augmentation
from ``(seed, epoch, index)``, so a run resumed from ``last.pt`` continues exactly as the
uninterrupted run would have.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import CheckpointError, ConfigError

__all__ = ["SegTrainConfig", "SegTrainResult", "increment_run_dir", "poly_lr",
           "train_segmentation"]  # fmt: skip


def poly_lr(base_lr: float, iteration: int, max_iter: int, power: float = 0.9) -> float:
    """Seed 003 §3.3 Formula 16: ``base_lr * (1 - iteration / max_iter) ** power``.

    Example:
        >>> poly_lr(0.01, 0, 100), round(poly_lr(0.01, 50, 100, 1.0), 6)
        (0.01, 0.005)
    """
    if max_iter <= 0:
        raise ConfigError(f"max_iter must be positive, got {max_iter}")
    frac = min(max(iteration / max_iter, 0.0), 1.0)
    return float(base_lr * (1.0 - frac) ** power)


@dataclass
class SegTrainConfig:
    """Arguments of :func:`train_segmentation`; defaults from seed 003 §3.3 where it has one."""

    data: str = ""
    model: str = "resdense-focal"
    backbone: str | None = None
    epochs: int = 30
    imgsz: int = 512  # seed 003 §3.3: "the image size is uniformly set to 512 x 512"
    batch: int = 8
    #: training crop, pixels (``None``: ``imgsz``); smaller crops at the letterbox scale train
    #: faster without shrinking thin branches (docs/segmentation.md)
    crop: int | None = None
    #: random scale range around the letterbox scale
    scale_min: float = 0.5
    scale_max: float = 2.0
    #: initial weights: a pickpoint segmentation checkpoint of the same variant, backbone and
    #: classes (a fine-tune; ``None``: from scratch, the paper's setting)
    weights: str | None = None
    lr0: float = 0.01  # seed 003 §3.3: base_lr 0.01
    power: float = 0.9  # Formula 16's power (DeepLab's 0.9; the paper plots several, Fig. 21)
    momentum: float = 0.9
    weight_decay: float = 1e-4
    workers: int = 0
    seed: int = 0
    device: str = "cpu"
    project: str = "runs/segment"
    name: str = "train"
    exist_ok: bool = False

    def check(self) -> None:
        """Raise :class:`ConfigError` naming the first argument out of range."""
        from pickpoint.models.segmentation.deeplab import OUTPUT_STRIDE, encoder_name

        encoder_name(self.model, self.backbone)  # known variant, allowed backbone
        ints = {"epochs": 1, "batch": 2, "workers": 0, "imgsz": 2 * OUTPUT_STRIDE}
        for key, low in ints.items():
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ConfigError(f"{key} must be an integer >= {low}, got {value!r}")
        if self.imgsz % OUTPUT_STRIDE:
            raise ConfigError(f"imgsz must be a multiple of {OUTPUT_STRIDE}, got {self.imgsz}")
        if self.crop is not None:
            c = self.crop
            if isinstance(c, bool) or not isinstance(c, int) or c < 2 * OUTPUT_STRIDE or (
                    c % OUTPUT_STRIDE):  # fmt: skip
                raise ConfigError(f"crop must be an integer >= {2 * OUTPUT_STRIDE}, a multiple "
                                  f"of {OUTPUT_STRIDE}, or None; got {c!r}")  # fmt: skip
        lo, hi = self.scale_min, self.scale_max
        if not (isinstance(lo, int | float) and isinstance(hi, int | float) and 0 < lo <= hi
                and math.isfinite(hi)):  # fmt: skip
            raise ConfigError(f"scale range must satisfy 0 < scale_min <= scale_max, got "
                              f"{lo!r}, {hi!r}")  # fmt: skip
        # (name, test, what is expected) for the real-valued arguments
        reals = (
            ("lr0", lambda v: v > 0, "> 0"),
            ("power", lambda v: v >= 0, ">= 0"),
            ("momentum", lambda v: 0 <= v < 1, "in [0, 1)"),
            ("weight_decay", lambda v: v >= 0, ">= 0"),
        )
        for key, test, expected in reals:
            value = getattr(self, key)
            number = isinstance(value, int | float) and not isinstance(value, bool)
            if not (number and math.isfinite(value) and test(value)):
                raise ConfigError(f"{key} must be a number {expected}, got {value!r}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, got {self.seed!r}")


@dataclass
class SegTrainResult:
    """What :func:`train_segmentation` leaves: the run folder, its weights, the final scores."""

    run_dir: Path
    best: Path
    last: Path
    metrics: dict[str, Any]
    best_miou: float
    epochs: int


def increment_run_dir(project: str | Path, name: str, exist_ok: bool = False) -> Path:
    """``project/name``, or ``name2``, ``name3``, ... when it exists (Ultralytics' rule)."""
    path = Path(project) / name
    if exist_ok or not path.exists():
        return path
    n = 2
    while (Path(project) / f"{name}{n}").exists():
        n += 1
    return Path(project) / f"{name}{n}"


def _resume_checkpoint(resume: str | Path) -> tuple[Path, dict[str, Any]]:
    from pickpoint.models.segmentation.checkpoint import read_checkpoint

    path = Path(resume)
    if path.is_dir():
        path = path / "weights" / "last.pt"
    ckpt = read_checkpoint(path)
    if "optimizer" not in ckpt or "train_args" not in ckpt or "history" not in ckpt:
        raise CheckpointError(
            f"{path}: cannot resume from it (no optimizer state; resume from weights/last.pt)"
        )
    return path, ckpt


def _write_results(path: Path, history: list[dict[str, Any]]) -> None:
    if not history:
        return
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(history[0]))
        writer.writeheader()
        for row in history:
            writer.writerow({k: f"{v:.6g}" if isinstance(v, float) else v for k, v in row.items()})


def _epoch_seed(seed: int, epoch: int) -> int:
    return int(np.random.SeedSequence([seed, epoch]).generate_state(1)[0])


def train_segmentation(
    data: str | Path | None = None,
    model: str | None = None,
    resume: str | Path | None = None,
    verbose: bool = True,
    **kwargs: Any,
) -> SegTrainResult:
    """Train a seed 003 DeepLab v3+ variant; see the module docstring for recipe and outputs.

    Args:
        data: ``seg.yaml`` (docs/segmentation.md).
        model: variant name (``resnet-focal``, ...; default ``resdense-focal``, the paper's
            best).
        resume: a run folder or its ``weights/last.pt``: continue that run with its own
            arguments (``device`` and ``workers`` may be given anew).
        verbose: progress bar per epoch and a line of scores after it (stderr).
        **kwargs: any :class:`SegTrainConfig` field (``epochs``, ``imgsz``, ``batch``, ...).

    Returns:
        :class:`SegTrainResult` with the run folder and the last epoch's val scores.

    Example:
        >>> r = train_segmentation("seg.yaml", "resnet-focal", epochs=2, imgsz=64)  # doctest: +SKIP
        >>> r.metrics["miou"]  # doctest: +SKIP
    """
    known = {f.name for f in fields(SegTrainConfig)}
    unknown = sorted(set(kwargs) - known)
    if unknown:
        raise ConfigError(f"unknown training argument(s) {unknown}; expected {sorted(known)}")
    ckpt = None
    if resume is not None:
        fixed = sorted(set(kwargs) - {"device", "workers"})
        fixed = (["data"] if data is not None else []) + (["model"] if model else []) + fixed
        if fixed:
            given = ", ".join(fixed)
            raise ConfigError(
                f"resume continues a run with its own arguments (only device and workers may "
                f"be given anew); got {given}"
            )
        last, ckpt = _resume_checkpoint(resume)
        args = {k: v for k, v in ckpt["train_args"].items() if k in known}
        args.update(kwargs)
        cfg = SegTrainConfig(**args)
        run_dir = last.parent.parent
        if ckpt["epoch"] >= cfg.epochs:
            raise ConfigError(f"{last}: the run already finished its {cfg.epochs} epochs")
    else:
        if data is None:
            raise ConfigError("data (a seg.yaml) is required unless resuming")
        cfg = SegTrainConfig(data=str(Path(data).resolve()), model=model or "resdense-focal",
                             **kwargs)  # fmt: skip
        run_dir = None
    cfg.check()
    from pickpoint.models.segmentation.data import check_split, load_seg_yaml
    from pickpoint.models.segmentation.deeplab import get_variant

    cfg.backbone = cfg.backbone or get_variant(cfg.model).backbone

    dataset = load_seg_yaml(cfg.data)
    samples = check_split(dataset, "train")
    check_split(dataset, "val")
    if len(samples) < 2:
        raise ConfigError(f"{cfg.data}: training needs at least 2 images (found {len(samples)})")
    if run_dir is None:
        run_dir = increment_run_dir(cfg.project, cfg.name, cfg.exist_ok)
    return _fit(cfg, dataset, samples, Path(run_dir), ckpt, verbose)


def _load_initial(net: Any, cfg: SegTrainConfig, num_classes: int, backbone: str) -> None:
    """Start from ``cfg.weights`` (float16 shipping copies included); refuse another variant,
    backbone or class count by name."""
    from pickpoint.models.segmentation.checkpoint import read_checkpoint

    init = read_checkpoint(cfg.weights, num_classes=num_classes)
    if (init["variant"], init["backbone"]) != (cfg.model, backbone):
        raise ConfigError(f"{cfg.weights}: a {init['variant']} ({init['backbone']}) checkpoint "
                          f"cannot initialise a {cfg.model} ({backbone}) model")  # fmt: skip
    net.load_state_dict({k: v.float() if v.is_floating_point() else v
                         for k, v in init["state_dict"].items()}, strict=True)  # fmt: skip


def _fit(cfg, dataset, samples, run_dir: Path, ckpt, verbose: bool) -> SegTrainResult:
    import torch
    import yaml
    from torch.utils.data import DataLoader

    from pickpoint.models.segmentation.checkpoint import FORMAT, FORMAT_VERSION, plain
    from pickpoint.models.segmentation.checkpoint import save_checkpoint as save
    from pickpoint.models.segmentation.data import IMAGENET_MEAN, IMAGENET_STD, SegTrainDataset
    from pickpoint.models.segmentation.deeplab import (
        OUTPUT_STRIDE,
        build_segmentation_model,
        encoder_name,
        get_variant,
    )
    from pickpoint.models.segmentation.losses import build_loss
    from pickpoint.models.segmentation.predict import (
        Segmenter,
        _resolve_device,
        validate_segmentation,
    )
    from pickpoint.progress import progress, write

    variant = get_variant(cfg.model)
    backbone = cfg.backbone
    device = _resolve_device(cfg.device)
    torch.manual_seed(cfg.seed)
    net = build_segmentation_model(cfg.model, dataset.num_classes, backbone).to(device)
    if cfg.weights and ckpt is None:
        _load_initial(net, cfg, dataset.num_classes, backbone)
    loss_fn = build_loss(variant.loss, dataset.ignore_index).to(device)
    opt = torch.optim.SGD(net.parameters(), lr=cfg.lr0, momentum=cfg.momentum,
                          weight_decay=cfg.weight_decay)  # fmt: skip
    batch = min(cfg.batch, len(samples))
    per_epoch = len(samples) // batch
    max_iter = cfg.epochs * per_epoch
    start, iteration, best, history = 0, 0, -math.inf, []
    if ckpt is not None:
        net.load_state_dict(ckpt["state_dict"])
        opt.load_state_dict(ckpt["optimizer"])
        start, iteration = int(ckpt["epoch"]), int(ckpt["iteration"])
        best, history = float(ckpt["best_fitness"]), list(ckpt["history"])
    weights = run_dir / "weights"
    weights.mkdir(parents=True, exist_ok=True)
    args = plain(asdict(cfg))
    (run_dir / "args.yaml").write_text(yaml.safe_dump(args, sort_keys=False), encoding="utf-8")
    meta = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "variant": cfg.model,
        "backbone": backbone, "encoder": encoder_name(cfg.model, backbone),
        "output_stride": OUTPUT_STRIDE, "num_classes": dataset.num_classes,
        "names": list(dataset.names), "ignore_index": dataset.ignore_index, "imgsz": cfg.imgsz,
        "mean": list(IMAGENET_MEAN), "std": list(IMAGENET_STD), "train_args": args,
    }  # fmt: skip
    train_set = SegTrainDataset(dataset, samples, cfg.imgsz, cfg.seed, cfg.crop,
                                (cfg.scale_min, cfg.scale_max))  # fmt: skip
    seg = Segmenter(net, cfg.model, dataset.names, cfg.imgsz, IMAGENET_MEAN, IMAGENET_STD,
                    backbone, device, dataset.ignore_index)  # fmt: skip
    metrics: dict[str, Any] = ckpt["metrics"] if ckpt is not None else {}
    try:
        for epoch in range(start, cfg.epochs):
            t0 = time.perf_counter()
            seed = _epoch_seed(cfg.seed, epoch)
            torch.manual_seed(seed)
            train_set.set_epoch(epoch)
            loader = DataLoader(train_set, batch_size=batch, shuffle=True, drop_last=True,
                                num_workers=cfg.workers,
                                generator=torch.Generator().manual_seed(seed))  # fmt: skip
            net.train()
            total, lr = 0.0, cfg.lr0
            with progress(per_epoch, f"epoch {epoch + 1}/{cfg.epochs}", enabled=verbose,
                          unit="batch") as bar:  # fmt: skip
                for x, target in loader:
                    lr = poly_lr(cfg.lr0, iteration, max_iter, cfg.power)
                    for group in opt.param_groups:
                        group["lr"] = lr
                    loss = loss_fn(net(x.to(device)), target.to(device))
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    opt.step()
                    iteration += 1
                    total += float(loss.detach())
                    bar.set_postfix(
                        loss=f"{float(loss.detach()):.4f}", lr=f"{lr:.2e}", refresh=False
                    )
                    bar.update()
            metrics = validate_segmentation(seg, dataset, "val", batch=batch)
            fitness = metrics["miou"] if math.isfinite(metrics["miou"]) else -1.0
            row = {"epoch": epoch + 1, "train_loss": total / per_epoch, "lr": lr,
                   "val_miou": metrics["miou"], "val_fwiou": metrics["fwiou"]}  # fmt: skip
            for name, value in metrics["iou_by_class"].items():
                row[f"iou_{name}"] = float("nan") if value is None else value
            row["seconds"] = round(time.perf_counter() - t0, 2)
            history.append(row)
            improved = fitness > best
            best = max(best, fitness)
            state = {k: v.detach().to("cpu") for k, v in net.state_dict().items()}
            ckpt_out = {**meta, "state_dict": state, "epoch": epoch + 1, "iteration": iteration,
                        "best_fitness": best, "metrics": plain(metrics),
                        "history": plain(history)}  # fmt: skip
            save(weights / "last.pt", {**ckpt_out, "optimizer": opt.state_dict()})
            if improved or not (weights / "best.pt").exists():
                save(weights / "best.pt", ckpt_out)
            _write_results(run_dir / "results.csv", history)
            if verbose:
                write(f"epoch {epoch + 1}/{cfg.epochs}: loss {row['train_loss']:.4f} lr {lr:.2e} "
                      f"val mIoU {metrics['miou']:.4f} fwIoU {metrics['fwiou']:.4f} "
                      f"({row['seconds']:.1f} s)")  # fmt: skip
    except KeyboardInterrupt:
        if not history:
            raise KeyboardInterrupt("no epoch finished; nothing to resume") from None
        raise KeyboardInterrupt(
            f"{weights / 'last.pt'} holds {history[-1]['epoch']} finished epoch(s); continue "
            f"with pickpoint train-seg --resume {run_dir}"
        ) from None
    return SegTrainResult(run_dir, weights / "best.pt", weights / "last.pt", metrics, best,
                          cfg.epochs)  # fmt: skip
