"""``pickpoint second-look``: train a StarBL-YOLO checkpoint's second look (docs/second-look.md).

Registration stays torch-free; the work is :mod:`pickpoint.eval.second_look_fit`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pickpoint.errors import ConfigError
from pickpoint.models.checkpoints import add_trust_argument, with_trust

__all__ = ["register"]


def _cmd(args: argparse.Namespace) -> int:
    from pickpoint.eval.second_look_fit import fit_second_look, recalibrate_second_look

    if not Path(args.detector).is_file():
        raise ConfigError(f"--detector {args.detector}: no such checkpoint")
    if Path(args.out).resolve() == Path(args.detector).resolve():
        raise ConfigError("--out must differ from --detector (the detector stays as it is)")
    if args.window < 16 or args.window % 16:
        raise ConfigError(f"--window must be a multiple of 16 and >= 16, got {args.window}")
    if args.epochs < 1:
        raise ConfigError(f"--epochs must be >= 1, got {args.epochs}")
    if not 0 < args.candidate_conf < 1:
        raise ConfigError(f"--candidate-conf must be in (0, 1), got {args.candidate_conf}")
    if args.recalibrate:
        recalibrate_second_look(args.detector, args.data, args.out, args.calib_split,
                                args.imgsz, args.candidate_conf, tta=args.tta)  # fmt: skip
        return 0
    if args.train_split == args.calib_split:
        raise ConfigError("--train-split and --calib-split must differ (the operating point is "
                          "chosen on frames the second look did not learn)")  # fmt: skip
    fit_second_look(
        args.detector, args.data, args.out, args.train_split, args.calib_split, args.imgsz,
        args.window, args.epochs, args.candidate_conf, args.seed, tta=args.tta or "none",
    )  # fmt: skip
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "second-look",
        help="train a StarBL-YOLO checkpoint's second look (full-resolution point refinement)",
        description=(
            "Runs the detector over a labelled pose split, trains a small network on full-"
            "resolution crops around each candidate's picking point (class and point offset), "
            "chooses its operating point on another split and writes detector + second look "
            "to --out, with a JSON report beside it (docs/second-look.md). Use splits the "
            "detector was not trained on. With --recalibrate the checkpoint's trained second "
            "look is kept and only its decision and threshold are chosen again on --calib-split."
        ),
    )
    p.add_argument("--detector", required=True, help="trained StarBL-YOLO (pose) checkpoint")
    p.add_argument("--data", required=True, help="pose data.yaml with the two splits")
    p.add_argument("--out", required=True, help="checkpoint to write")
    p.add_argument("--train-split", default="train", help="split to learn from (train)")
    p.add_argument("--calib-split", default="val", help="split to choose the threshold on (val)")
    p.add_argument("--imgsz", type=int, help="detector input size (default: its training size)")
    p.add_argument("--window", type=int, default=64, help="crop side, full-resolution px (64)")
    p.add_argument("--epochs", type=int, default=15, help="training epochs (15)")
    p.add_argument("--candidate-conf", type=float, default=0.05,
                   help="detector score gate of the candidates (0.05)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="training seed (0)")
    p.add_argument("--tta", choices=("none", "flip"), default=None,
                   help="how the detector reads each frame: the frame only (none, the default "
                        "when training) or the frame and its mirror, fused (flip); stored with "
                        "the second look; with --recalibrate the default keeps the stored "
                        "one (docs/second-look.md, 'Flip views')")  # fmt: skip
    p.add_argument("--recalibrate", action="store_true",
                   help="keep --detector's trained second look; choose its decision and "
                        "threshold again on --calib-split (no training)")  # fmt: skip
    add_trust_argument(p)
    p.set_defaults(func=with_trust(_cmd))
