"""``pickpoint train-seg | val-seg | predict-seg``: seed 003's branch segmentation (§3.3).

Registration is cheap (argparse only); torch and smp load inside the handlers. See
docs/segmentation.md.

Examples::

    pickpoint train-seg --data seg.yaml --model resdense-focal --epochs 30 --imgsz 512
    pickpoint train-seg --resume runs/segment/train
    pickpoint val-seg --model runs/segment/train/weights/best.pt --data seg.yaml --split test
    pickpoint predict-seg --model best.pt --source images/ --out runs/segment/predict
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from pickpoint.errors import ConfigError, FileFormatError, PickpointError

__all__ = ["register"]

#: Variant names, repeated here so that registration imports no torch (checked by a test against
#: :data:`pickpoint.models.segmentation.deeplab.SEG_VARIANTS`).
VARIANTS = ("xception-ce", "resnet-ce", "densenet121-ce", "resnet-focal", "resdense-focal")


def _table(metrics: dict[str, Any]) -> str:
    width = max(len("class"), *(len(n) for n in metrics["names"]))
    lines = [f"{'class':<{width}}  IoU", f"{'-' * width}  ------"]
    for name, iou in metrics["iou_by_class"].items():
        lines.append(f"{name:<{width}}  {'-' if iou is None else f'{iou:.4f}'}")
    lines.append(f"{'mIoU':<{width}}  {metrics['miou']:.4f}")
    lines.append(f"{'fwIoU':<{width}}  {metrics['fwiou']:.4f}")
    return "\n".join(lines)


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


def _cmd_train(args: argparse.Namespace) -> int:
    from pickpoint.models.segmentation.train import SegTrainConfig, train_segmentation

    if args.resume is None and args.data is None:
        raise ConfigError("--data is required (or --resume a run folder / last.pt)")
    names = [f.name for f in SegTrainConfig.__dataclass_fields__.values()]
    kw = {n: getattr(args, n) for n in names if n not in ("data", "model")}
    kw = {k: v for k, v in kw.items() if v is not None}
    result = train_segmentation(
        args.data, args.model, resume=args.resume, verbose=not args.quiet, **kw
    )
    print(f"run folder: {result.run_dir}")
    print(f"best weights: {result.best} (val mIoU {result.best_miou:.4f})")
    print(_table(result.metrics))
    return 0


def _cmd_val(args: argparse.Namespace) -> int:
    from pickpoint.models.segmentation.predict import load_segmenter, validate_segmentation
    from pickpoint.models.segmentation.train import increment_run_dir

    seg = load_segmenter(args.model, device=args.device or "cpu", imgsz=args.imgsz)
    metrics = validate_segmentation(seg, args.data, args.split, batch=args.batch)
    metrics = {"model": str(args.model), "data": str(args.data), "imgsz": seg.imgsz, **metrics}
    out = increment_run_dir(args.project, args.name, args.exist_ok)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "metrics.json"
    path.write_text(json.dumps(_json_safe(metrics), indent=2, allow_nan=False) + "\n")
    print(f"{args.split}: {metrics['images']} images, {metrics['pixels']} scored pixels")
    print(_table(metrics))
    print(f"metrics: {path}")
    return 0


def _sources(source: str) -> list[Path]:
    from pickpoint.models.segmentation.data import IMAGE_SUFFIXES

    path = Path(source)
    if path.is_file():
        return [path]
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise FileFormatError(f"{path}: no images ({', '.join(IMAGE_SUFFIXES)})")
        return files
    raise FileFormatError(f"{path}: --source is neither an image nor a folder")


def overlay(rgb: Any, mask: Any, alpha: float = 0.5) -> Any:
    """``rgb`` with every class but 0 (background) tinted by its palette colour."""
    import numpy as np

    palette = np.array([[0, 0, 0], [255, 64, 0], [0, 200, 255], [255, 0, 200], [80, 255, 0],
                        [255, 220, 0], [140, 80, 255], [0, 255, 160]], np.float32)  # fmt: skip
    out = rgb.astype(np.float32)
    fg = mask > 0
    colour = palette[(mask.astype(np.int64) - 1) % (len(palette) - 1) + 1]
    out[fg] = (1 - alpha) * out[fg] + alpha * colour[fg]
    return out.round().astype(np.uint8)


def _cmd_predict(args: argparse.Namespace) -> int:
    import cv2

    from pickpoint.models.segmentation.predict import load_segmenter
    from pickpoint.progress import progress, write
    from pickpoint.rgbd.frame import read_color

    files = _sources(args.source)
    seg = load_segmenter(args.model, device=args.device or "cpu", imgsz=args.imgsz)
    out = Path(args.out)
    (out / "masks").mkdir(parents=True, exist_ok=True)
    (out / "overlays").mkdir(parents=True, exist_ok=True)
    failed = 0
    for path in progress(files, "predict-seg", enabled=not args.quiet, unit="image"):
        try:
            rgb = read_color(path)
        except PickpointError as exc:
            failed += 1
            write(f"skipped: {exc}")
            continue
        mask = seg.predict(rgb)
        cv2.imwrite(str(out / "masks" / f"{path.stem}.png"), mask)
        blend = overlay(rgb, mask)
        cv2.imwrite(
            str(out / "overlays" / f"{path.stem}.png"), cv2.cvtColor(blend, cv2.COLOR_RGB2BGR)
        )
    print(f"{len(files) - failed} masks in {out / 'masks'}, overlays in {out / 'overlays'}"
          + (f"; {failed} image(s) skipped" if failed else ""))  # fmt: skip
    return 1 if failed else 0


def register(subparsers: Any) -> None:
    """Add ``train-seg``, ``val-seg`` and ``predict-seg`` (argparse only; no torch)."""
    variants = ", ".join(VARIANTS)
    p = subparsers.add_parser(
        "train-seg",
        help="train a DeepLab v3+ branch segmenter (seed 003 §3.3)",
        description="Train one of seed 003's DeepLab v3+ variants (Table 7) on a seg.yaml with "
        "SGD and the poly learning rate of Formula 16; writes runs/segment/train{,2,...} with "
        "args.yaml, results.csv and weights/{last,best}.pt (docs/segmentation.md).",
    )
    p.add_argument("--data", help="seg.yaml (docs/segmentation.md)")
    p.add_argument("--model", choices=VARIANTS, metavar="VARIANT",
                   help=f"variant: {variants} (default resdense-focal)")  # fmt: skip
    p.add_argument("--backbone", help="backbone override, e.g. resnet34 or xception65")
    p.add_argument("--epochs", type=int, help="epochs (default 30)")
    p.add_argument("--imgsz", type=int, help="square training size, multiple of 16 (default 512)")
    p.add_argument("--batch", type=int, help="batch size (default 8)")
    p.add_argument("--crop", type=int, help="training crop, multiple of 16 (default: --imgsz); "
                   "crops at the letterbox scale keep thin branches")  # fmt: skip
    p.add_argument("--scale-min", dest="scale_min", type=float,
                   help="random scale range, low end (default 0.5)")  # fmt: skip
    p.add_argument("--scale-max", dest="scale_max", type=float,
                   help="random scale range, high end (default 2.0)")  # fmt: skip
    p.add_argument("--weights", help="initial weights: a checkpoint of the same variant and "
                   "classes (fine-tune); default from scratch")  # fmt: skip
    p.add_argument("--lr0", type=float, help="base learning rate of Formula 16 (default 0.01)")
    p.add_argument("--power", type=float, help="power of Formula 16 (default 0.9)")
    p.add_argument("--momentum", type=float, help="SGD momentum (default 0.9)")
    p.add_argument("--weight-decay", dest="weight_decay", type=float,
                   help="SGD weight decay (default 1e-4)")  # fmt: skip
    p.add_argument("--workers", type=int, help="data-loading processes (default 0)")
    p.add_argument("--seed", type=int, help="random seed (default 0)")
    p.add_argument("--device", help="cpu, cuda, cuda:N or N (default cpu)")
    p.add_argument("--project", help="runs folder (default runs/segment)")
    p.add_argument("--name", help="run name inside --project (default train)")
    p.add_argument("--exist-ok", dest="exist_ok", action="store_true", default=None,
                   help="reuse --project/--name instead of making name2, name3, ...")  # fmt: skip
    p.add_argument(
        "--resume",
        metavar="RUN_OR_LAST_PT",
        help="continue a run (its folder or weights/last.pt) with its own arguments",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar or per-epoch lines")
    p.set_defaults(func=_cmd_train)

    p = subparsers.add_parser(
        "val-seg",
        help="score a branch segmenter: per-class IoU, mIoU, fwIoU (seed 003 §3.3)",
        description="Validate a train-seg checkpoint on a seg.yaml split; prints the table and "
        "writes metrics.json to runs/segment/val{,2,...}.",
    )
    p.add_argument("--model", required=True, help="checkpoint (.pt) written by train-seg")
    p.add_argument("--data", required=True, help="seg.yaml")
    p.add_argument("--split", default="val", choices=("train", "val", "test"))
    p.add_argument("--imgsz", type=int, help="letterbox size (default: the training size)")
    p.add_argument("--batch", type=int, default=8, help="images per forward pass (default 8)")
    p.add_argument("--device", help="cpu, cuda, cuda:N or N (default cpu)")
    p.add_argument("--project", default="runs/segment", help="runs folder (default runs/segment)")
    p.add_argument("--name", default="val", help="run name (default val)")
    p.add_argument("--exist-ok", dest="exist_ok", action="store_true")
    p.set_defaults(func=_cmd_val)

    p = subparsers.add_parser(
        "predict-seg",
        help="write branch masks and overlays for images",
        description="Segment an image or a folder of images: <out>/masks/<stem>.png (uint8 "
        "class indices) and <out>/overlays/<stem>.png.",
    )
    p.add_argument("--model", required=True, help="checkpoint (.pt) written by train-seg")
    p.add_argument("--source", required=True, help="image file or folder of images")
    p.add_argument("--out", default="runs/segment/predict", help="output folder")
    p.add_argument("--imgsz", type=int, help="letterbox size (default: the training size)")
    p.add_argument("--device", help="cpu, cuda, cuda:N or N (default cpu)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_predict)
