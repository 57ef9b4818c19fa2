"""Sub-commands of the data room: ``pickpoint synth``, ``check-labels`` and ``convert``.

Registration is cheap; the heavy imports happen inside the handlers.
"""

from __future__ import annotations

import argparse
import sys


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 640x480"
        ) from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"--size {text!r}: width and height must be 16..8192")
    return w, h


def _workers(text: str) -> int:
    """``--workers``: an integer >= 1."""
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1 or str(n) != text.strip().lstrip("+"):
        raise argparse.ArgumentTypeError(
            f"--workers {text!r}: expected an integer >= 1 (number of worker processes)"
        )
    return n


def _synth(args: argparse.Namespace) -> int:
    from pickpoint.data.split import parse_ratios
    from pickpoint.data.synth import SynthParams
    from pickpoint.data.writer import write_dataset
    from pickpoint.files import read_yaml

    base: dict = {}
    if args.params:
        base = read_yaml(args.params, "--params file")
        base = {} if base is None else base
    # --size wins over the file's width/height; without either, SynthParams' defaults
    size = {"width": args.size[0], "height": args.size[1]} if args.size else {}
    if isinstance(base, dict):
        if args.task == "tomato":  # seed 001's large-tomato defaults under the file's values
            from pickpoint.data.synth.tomato_scene import TOMATO_PARAMS

            base = {**TOMATO_PARAMS, **base}
        if args.task == "lychee":  # seed 003's orchard defaults under the file's values
            from pickpoint.data.synth.lychee_scene import LYCHEE_PARAMS

            base = {**LYCHEE_PARAMS, **base}
        base = {**base, **size}
    params = SynthParams.from_dict(base, where=args.params or None)
    stats = write_dataset(
        args.out,
        args.n,
        seed=args.seed,
        params=params,
        ratios=parse_ratios(args.split),
        coco=args.coco,
        labelme=args.labelme,
        sheet=args.contact_sheet,
        augment=args.augment,
        occluded_visibility=args.occluded_visibility,
        progress=not args.quiet,
        overwrite=args.overwrite,
        encoding=args.encoding,
        task=args.task,
        workers=args.workers,
    )
    d = stats.to_dict()
    if args.task == "lychee":
        print(
            f"wrote {d['images']} images from {d['frames']} frames to {args.out} "
            f"(train/val/test {d['per_split']['train']}/{d['per_split']['val']}/"
            f"{d['per_split']['test']}); lychees: {d['fruits_labelled']} labelled in "
            f"{d['clusters_labelled']} clusters ({d['cut_visible']} cut points visible); "
            f"{stats.frames / max(stats.seconds, 1e-9):.1f} frames/s"
        )
        return 0
    if args.task == "tomato":
        print(
            f"wrote {d['images']} images from {d['frames']} frames to {args.out} "
            f"(train/val/test {d['per_split']['train']}/{d['per_split']['val']}/"
            f"{d['per_split']['test']}); tomatoes: {d['tomatoes_pickable']} pickable "
            f"({d['stem_boxes']} with a stem box), {d['tomatoes_immature']} immature; "
            f"{stats.frames / max(stats.seconds, 1e-9):.1f} frames/s"
        )
        return 0
    if args.task == "fruit":
        print(
            f"wrote {d['images']} images from {d['frames']} frames to {args.out} "
            f"(train/val/test {d['per_split']['train']}/{d['per_split']['val']}/"
            f"{d['per_split']['test']}); ripe fruits: {d['ripe_targets']} labelled, "
            f"{d['fully_exposed_targets']} fully exposed; "
            f"{stats.frames / max(stats.seconds, 1e-9):.1f} frames/s"
        )
        return 0
    print(
        f"wrote {d['images']} images from {d['frames']} frames to {args.out} "
        f"(train/val/test {d['per_split']['train']}/{d['per_split']['val']}/"
        f"{d['per_split']['test']}); bunches: {d['pickable']} pickable, {d['non_pickable']} "
        f"non-pickable, {d['labelled_bunches_per_frame']} per frame; "
        f"{stats.frames / max(stats.seconds, 1e-9):.1f} frames/s"
    )
    return 0


def _check(args: argparse.Namespace) -> int:
    from pickpoint.data.check import check_dataset, parse_kpt_shape, parse_names

    kpt = parse_kpt_shape(args.kpt_shape) if args.kpt_shape is not None else None
    names = parse_names(args.names) if args.names is not None else None
    defects = check_dataset(args.dataset, kpt_shape=kpt, names=names)
    for d in defects:
        print(d)
    if defects:
        print(f"check-labels: {len(defects)} defect(s) in {args.dataset}", file=sys.stderr)
        return 1
    print(f"check-labels: {args.dataset}: no defects")
    return 0


def _convert(args: argparse.Namespace) -> int:
    from pickpoint.data.check import parse_names
    from pickpoint.data.convert import convert
    from pickpoint.errors import ConfigError

    flip = None
    if args.flip_idx is not None:
        try:
            flip = [int(v) for v in args.flip_idx.split(",")]
        except ValueError:
            raise ConfigError(
                f"--flip-idx {args.flip_idx!r}: expected integers, e.g. 0,2,1"
            ) from None
    report = convert(
        args.source,
        args.out,
        args.src_format,
        args.dst_format,
        names=parse_names(args.names) if args.names is not None else None,
        kpt_names=parse_names(args.kpt_names, "--kpt-names")
        if args.kpt_names is not None
        else None,
        images=args.images,
        split=args.split,
        seed=args.seed,
        clip=args.clip,
        overwrite=args.overwrite,
        flip_idx=flip,
        channels=args.channels,
    )
    for line in report.lines():
        print(line)
    for d in report.defects:
        print(d)
    if report.defects:
        print(
            f"convert: check-labels: {len(report.defects)} defect(s) in {args.out}", file=sys.stderr
        )
        return 1
    if args.dst_format == "yolo":
        print(f"convert: check-labels: {args.out}: no defects")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "synth",
        help="generate a synthetic RGB-D dataset (bunches or single fruits) with exact labels",
        description="Procedural greenhouse RGB-D scenes (seed 000 §2.1) written as an "
        "Ultralytics pose dataset plus raw ground truth. See docs/data.md.",
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--n", type=int, default=500, help="number of frames (default 500)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--size",
        type=_size,
        default=None,
        help="WIDTHxHEIGHT (default: the --params file's width/height, else 640x480)",
    )
    p.add_argument("--split", default="8:1:1", help="train:val:test ratios (default 8:1:1)")
    p.add_argument(
        "--task",
        choices=("bunch", "fruit", "tomato", "lychee"),
        default="bunch",
        help="what is labelled: bunch = pickable/non-pickable bunches with their picking point "
        "(seed 000, a pose dataset); fruit = one box per visible ripe fruit, with 3D centre, "
        "diameter and 'fully exposed' in the ground truth (seed 002, a detection dataset); "
        "tomato = large tomatoes, 4 classes (tomato+stem, stem, tomato, immature) and 4 "
        "keypoints (pedicel, calyx, centre, bottom) (seed 001 §2.2, a pose dataset); "
        "lychee = one box per visible lychee, plus branch masks (masks/, seg.yaml), clusters "
        "and cut points in raw/ (seed 003, a detection + segmentation dataset)",
    )
    p.add_argument(
        "--augment",
        choices=("none", "x5", "x7"),
        default="none",
        help="offline augmentation: x5 = seed 000 §2.1.2, x7 = seed 001 §2.3",
    )
    p.add_argument(
        "--occluded-visibility",
        type=int,
        choices=(0, 1),
        default=0,
        help="keypoint of non-pickable bunches: 0 = unlabelled (seed 000), "
        "1 = occluded point with v=1 (seed 001 pi_NO)",
    )
    from pickpoint.rgbd.encodings import encoding_names, get_encoding

    p.add_argument(
        "--encoding",
        choices=encoding_names(),
        default=None,
        help="input encoding of the training images, as the model's input_encoding: "
        + "; ".join(f"{n} = {get_encoding(n).order_text}" for n in encoding_names())
        + " (default: bgrd, seed 000; rgb for --task tomato and lychee, seeds 001 and 003)",
    )
    p.add_argument("--params", help="YAML file with SynthParams fields to override")
    p.add_argument("--coco", action="store_true", help="also write COCO keypoints JSON per split")
    p.add_argument("--labelme", action="store_true", help="also write LabelMe JSON per frame")
    p.add_argument("--contact-sheet", action="store_true", help="write contact_sheet.png")
    p.add_argument(
        "--workers",
        type=_workers,
        default=1,
        help="worker processes that render and write frames (default 1); the files are "
        "byte-identical to a serial run's (not for --task lychee)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the outputs of an earlier run in --out (else --out must be empty)",
    )
    p.set_defaults(func=_synth)

    c = subparsers.add_parser(
        "check-labels",
        help="report every defect of a YOLO-pose dataset (file:line)",
        description="Checks column counts, class ids, coordinate ranges, keypoints in boxes, "
        "duplicates and image/label pairing. Exit code 1 when any defect is found.",
    )
    c.add_argument("dataset", help="dataset folder (with data.yaml) or the data.yaml itself")
    c.add_argument("--kpt-shape", help="K,D when there is no data.yaml (e.g. 1,3)")
    c.add_argument("--names", help="comma-separated class names when there is no data.yaml")
    c.set_defaults(func=_check)

    v = subparsers.add_parser(
        "convert",
        help="convert LabelMe / COCO keypoints / VOC labels to a YOLO-pose dataset and back",
        description="Reads and validates every label (non-finite or out-of-image geometry is "
        "refused unless --clip), copies the images, writes the target format and runs "
        "check-labels on a YOLO result (exit 1 when it finds defects). See docs/data.md.",
    )
    v.add_argument("source", help="LabelMe/VOC folder, COCO JSON file, or YOLO dataset folder")
    v.add_argument(
        "--from",
        dest="src_format",
        required=True,
        choices=("labelme", "coco", "voc", "yolo"),
        help="source format",
    )
    v.add_argument(
        "--to",
        dest="dst_format",
        required=True,
        choices=("yolo", "coco", "labelme", "voc"),
        help="target format",
    )
    v.add_argument("--out", required=True, help="output folder (new or empty, or --overwrite)")
    v.add_argument("--names", help="comma-separated class names (LabelMe, VOC: required)")
    v.add_argument("--kpt-names", help="comma-separated keypoint names (LabelMe: required)")
    v.add_argument("--images", help="image folder (default: beside the labels)")
    v.add_argument("--split", help="redistribute over train:val:test, e.g. 8:1:1")
    v.add_argument("--seed", type=int, default=0, help="seed of --split (default 0)")
    v.add_argument(
        "--clip",
        action="store_true",
        help="clip out-of-image boxes/keypoints to the image (counted) instead of refusing them",
    )
    v.add_argument(
        "--flip-idx",
        help="keypoint permutation under a horizontal flip (YOLO output; default identity), "
        "e.g. 0,2,1",
    )
    v.add_argument(
        "--channels",
        type=int,
        choices=(3, 4),
        default=3,
        help="data.yaml channels of a YOLO result: 3 colour (default), 4 for RGB-D PNGs",
    )
    v.add_argument(
        "--overwrite", action="store_true", help="replace an earlier convert/synth output in --out"
    )
    v.set_defaults(func=_convert)
