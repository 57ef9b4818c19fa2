"""``pickpoint train | val | predict | export | models``.

Registration is cheap (argparse only); torch and Ultralytics are imported inside the handlers.
``train`` applies the paper's recipe of the chosen model (:data:`pickpoint.models.factory.MODELS`)
as defaults; every flag given on the command line wins, and ``--set key=value`` passes any other
Ultralytics argument. Ultralytics' progress bars and ``runs/`` directories are kept.

Examples::

    pickpoint train --model starbl-yolo --data data.yaml --epochs 50 --device 0
    pickpoint val --model runs/pose/train/weights/best.pt --data data.yaml
    pickpoint predict --model best.pt --source images/
    pickpoint export --model best.pt --format onnx
    pickpoint models --write docs/models.md
"""

from __future__ import annotations

import argparse
import ast
from pathlib import Path
from typing import Any

from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.models.checkpoints import add_trust_argument, with_trust

__all__ = ["parse_sets", "register"]


def parse_sets(items: list[str] | None) -> dict[str, Any]:
    """``["lr0=0.01", "cos_lr=True"]`` -> ``{"lr0": 0.01, "cos_lr": True}`` (literals parsed)."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set expects key=value, got {item!r}")
        try:
            out[key.strip()] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key.strip()] = value
    return out


def _common(p: argparse.ArgumentParser, model_help: str) -> None:
    p.add_argument("--model", required=True, help=model_help)
    p.add_argument("--imgsz", type=int, help="image size in pixels")
    p.add_argument("--batch", type=int, help="batch size")
    p.add_argument("--device", help="cpu, 0, 0,1, mps ...")
    p.add_argument("--project", help="runs folder (Ultralytics 'project')")
    p.add_argument("--name", help="run name inside --project")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="any other Ultralytics arg")


def _given(args: argparse.Namespace, *names: str) -> dict[str, Any]:
    """Arguments the user actually passed (None means 'not given')."""
    return {n: getattr(args, n) for n in names if getattr(args, n, None) is not None}


def _require_file(path: str | None, what: str) -> None:
    if path is not None and not Path(path).is_file():
        raise FileFormatError(f"{what} {path} does not exist")


def _load(model: str, **build: Any):
    from pickpoint.models.trainer import PickpointYOLO

    return PickpointYOLO(model, **{k: v for k, v in build.items() if v is not None})


def _cmd_train(args: argparse.Namespace) -> int:
    _require_file(args.data, "data config")
    kw = _given(
        args, "epochs", "imgsz", "batch", "device", "project", "name", "workers", "lr0",
        "optimizer", "patience", "kpt_loss", "box_loss", "seed",
    )  # fmt: skip
    kw.update(parse_sets(args.set))
    model = _load(args.model, scale=args.scale, channels=args.channels)
    model.train(data=args.data, recipe=not args.no_recipe, **kw)
    print(f"best weights: {model.trainer.best}")
    return 0


def _cmd_val(args: argparse.Namespace) -> int:
    _require_file(args.data, "data config")
    kw = {**_given(args, "imgsz", "batch", "device", "project", "name"), **parse_sets(args.set)}
    metrics = _load(args.model).val(data=args.data, **kw)
    for key, value in metrics.results_dict.items():
        print(f"{key}: {value:.4f}")
    return 0


def _cmd_predict(args: argparse.Namespace) -> int:
    if not Path(args.source).exists():
        raise FileFormatError(f"prediction source {args.source} does not exist")
    kw = _given(args, "imgsz", "batch", "device", "project", "name", "conf")
    kw.update(parse_sets(args.set))
    results = _load(args.model).predict(source=args.source, save=args.save, **kw)
    for r in results:
        print(f"{r.path}: {len(r.boxes) if r.boxes is not None else 0} detections")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    kw = {**_given(args, "imgsz", "batch", "device", "opset"), **parse_sets(args.set)}
    out = _load(args.model).export(format=args.format, **kw)
    print(f"exported: {out}")
    return 0


def _cmd_models(args: argparse.Namespace) -> int:
    from pickpoint.models.complexity import complexity_table, write_models_md

    if args.write:
        print(f"wrote {write_models_md(args.write)}")
    else:
        print(complexity_table())
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the model sub-commands to the ``pickpoint`` parser."""
    names = "a packaged name (pickpoint models), a model YAML or a .pt checkpoint"

    p = subparsers.add_parser("train", help="train a packaged model with its paper's recipe")
    _common(p, names)
    p.add_argument("--data", required=True, help="Ultralytics data.yaml (channels: 4 for RGB-D)")
    p.add_argument("--epochs", type=int)
    p.add_argument("--workers", type=int)
    p.add_argument("--lr0", type=float)
    p.add_argument("--optimizer")
    p.add_argument("--patience", type=int)
    p.add_argument("--seed", type=int)
    p.add_argument("--scale", help="model scale letter (YAMLs only), e.g. n or s")
    p.add_argument("--channels", type=int, choices=(3, 4), help="override the model's input")
    p.add_argument("--kpt-loss", dest="kpt_loss", choices=("oks", "l1", "l1-px"),
                   help="keypoint loss: oks, l1 (seed 000 Eq. 3 scale-normalised) or l1-px "
                   "(Eq. 3 literally, pixels)")  # fmt: skip
    p.add_argument("--box-loss", dest="box_loss", choices=("ciou", "mpdiou"), help="box IoU loss")
    p.add_argument("--no-recipe", action="store_true", help="Ultralytics defaults, not the paper's")
    add_trust_argument(p)
    p.set_defaults(func=with_trust(_cmd_train))

    p = subparsers.add_parser("val", help="validate a model on a data.yaml")
    _common(p, names)
    p.add_argument("--data", required=True, help="Ultralytics data.yaml")
    add_trust_argument(p)
    p.set_defaults(func=with_trust(_cmd_val))

    p = subparsers.add_parser("predict", help="run a model on images")
    _common(p, names)
    p.add_argument("--source", required=True, help="image, folder or video")
    p.add_argument("--conf", type=float, help="confidence threshold")
    p.add_argument("--save", action="store_true", help="save annotated images")
    add_trust_argument(p)
    p.set_defaults(func=with_trust(_cmd_predict))

    p = subparsers.add_parser("export", help="export a model (onnx, torchscript, ...)")
    _common(p, names)
    p.add_argument("--format", default="onnx", help="Ultralytics export format (default: onnx)")
    p.add_argument("--opset", type=int, help="ONNX opset")
    add_trust_argument(p)
    p.set_defaults(func=with_trust(_cmd_export))

    p = subparsers.add_parser("models", help="list packaged models with parameters and GFLOPs")
    p.add_argument("--write", metavar="PATH", help="write the table as markdown (docs/models.md)")
    p.set_defaults(func=_cmd_models)
