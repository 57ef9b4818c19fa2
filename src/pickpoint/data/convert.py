"""``pickpoint convert``: LabelMe / COCO keypoints / VOC <-> a YOLO-pose dataset.

Sources (``--from``): ``labelme`` (a folder of LabelMe JSON files, images beside them or in
``--images``), ``coco`` (one COCO keypoints JSON; images in ``--images``, default its folder),
``voc`` (a folder of VOC XML files; images as for LabelMe), ``yolo`` (a dataset folder with
``data.yaml``, or the yaml itself). Destinations (``--to``)::

    yolo     OUT/images/<split>/<image>, OUT/labels/<split>/<stem>.txt, OUT/data.yaml
    coco     OUT/images/<split>/<image>, OUT/annotations/<split>.json
    labelme  OUT/<split>/<image> + OUT/<split>/<stem>.json  (LabelMe's own layout)
    voc      OUT/<split>/<image> + OUT/<split>/<stem>.xml   (boxes only: keypoints are dropped,
                                                             fractional edges rounded; counted)

Everything is read and validated first (see :mod:`pickpoint.data.formats.common`); only then is
``OUT`` written, with :data:`pickpoint.files.INCOMPLETE_MARKER` present until the last file is
in place. Images are copied, never linked. Two images that would share an output name (same
stem, e.g. ``f0.png`` and ``f0.jpg``, or two label files naming one image) are an error naming
both. A YOLO result is checked with :func:`pickpoint.data.check.check_dataset`.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pickpoint.data.check import IMAGE_EXTS, Defect, _labels_dir, check_dataset
from pickpoint.data.formats import coco, labelme, voc, yolo_pose
from pickpoint.data.formats.common import ClipCounts, ImageAnn, image_size, tolerance
from pickpoint.data.split import SPLITS, parse_ratios, split_sources
from pickpoint.errors import ConfigError, FileFormatError, PickpointError
from pickpoint.files import INCOMPLETE_MARKER, check_complete, mark_incomplete

SOURCES = ("labelme", "coco", "voc", "yolo")
TARGETS = ("yolo", "coco", "labelme", "voc")
#: What ``--overwrite`` may remove from ``OUT`` (the outputs of an earlier convert or synth).
_OUTPUTS = ("images", "labels", "annotations", "data.yaml", *SPLITS)


@dataclass
class Item:
    """One image to convert: its validated annotation, the image file, where it came from."""

    ann: ImageAnn
    image: Path
    source: str
    split: str = "train"


@dataclass
class ConvertReport:
    """What :func:`convert` did; ``defects`` are check-labels' findings on a YOLO result."""

    out: Path
    images: int = 0
    objects: int = 0
    per_split: dict[str, int] = field(default_factory=dict)
    clipped: ClipCounts = field(default_factory=ClipCounts)
    notes: list[str] = field(default_factory=list)
    defects: list[Defect] = field(default_factory=list)

    def lines(self) -> list[str]:
        splits = ", ".join(f"{s} {n}" for s, n in self.per_split.items())
        out = [
            f"convert: wrote {self.images} images, {self.objects} objects to {self.out} ({splits})"
        ]
        if self.clipped.total:
            out.append(f"convert: --clip: {self.clipped}")
        out += [f"convert: note: {n}" for n in self.notes]
        return out


def image_info(path: Path) -> tuple[int, int, int]:
    """``(width, height, channels)`` of an image file from its header (nothing is decoded)."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            (w, h), bands = im.size, len(im.getbands())
    except Exception as exc:  # PIL raises many types for broken headers; all mean "not an image"
        raise FileFormatError(
            f"{path}: not a readable image ({type(exc).__name__}: {exc})"
        ) from None
    return image_size(w, str(path), "width"), image_size(h, str(path), "height"), bands


def _find_image(images_dir: Path, ann: ImageAnn, source: str) -> Path:
    p = images_dir / ann.file_name
    if not p.is_file():
        raise FileFormatError(
            f"{source}: image {ann.file_name!r} not found in {images_dir} (pass --images DIR)"
        )
    w, h, _ = image_info(p)
    if (w, h) != (ann.width, ann.height):
        raise FileFormatError(
            f"{source}: image size {ann.width}x{ann.height} in the labels differs from {p} "
            f"({w}x{h})"
        )
    return p


def _listing(src: Path, pattern: str) -> list[Path]:
    if not src.is_dir():
        raise FileFormatError(f"{src}: expected a folder of {pattern} files")
    files = sorted(src.glob(pattern))
    if not files:
        raise FileFormatError(f"{src}: no {pattern} files")
    return files


def _need(value: Sequence[str] | None, flag: str, fmt: str) -> list[str]:
    if not value:
        raise ConfigError(f"--from {fmt}: {flag} is required (the format does not carry it)")
    return list(value)


def _agree(given: Sequence[str] | None, found: list[str], flag: str, src: Path) -> list[str]:
    if given and list(given) != found:
        raise ConfigError(f"{flag} {','.join(given)} differ from {found} in {src}")
    return found


def read_source(
    src: Path,
    fmt: str,
    names: Sequence[str] | None,
    kpt_names: Sequence[str] | None,
    images: Path | None,
    clip: bool,
) -> tuple[list[Item], list[str], list[str], list[str]]:
    """Read and validate every annotation of ``src``: ``(items, names, kpt_names, notes)``."""
    notes: list[str] = []
    if fmt == "yolo":
        return (*_read_yolo(src, names, kpt_names, images, clip, notes), notes)
    items: list[Item] = []
    if fmt == "labelme":
        names, kpt_names = _need(names, "--names", fmt), _need(kpt_names, "--kpt-names", fmt)
        images = images or src
        for p in _listing(src, "*.json"):
            ann = labelme.load_labelme(p, names, kpt_names, clip)
            items.append(Item(ann, _find_image(images, ann, str(p)), str(p)))
    elif fmt == "voc":
        names, kpt_names = _need(names, "--names", fmt), list(kpt_names or ["p1"])
        images = images or src
        for p in _listing(src, "*.xml"):
            ann = voc.load_voc(p, names, len(kpt_names), clip)
            items.append(Item(ann, _find_image(images, ann, str(p)), str(p)))
    elif fmt == "coco":
        if not src.is_file():
            raise FileFormatError(f"{src}: expected a COCO keypoints JSON file")
        anns, found, found_k = coco.load_coco(src, clip)
        names = _agree(names, found, "--names", src)
        if found_k:
            kpt_names = _agree(kpt_names, found_k, "--kpt-names", src)
        else:  # a detection-only COCO file: keypoints given on the command line, all unlabelled
            kpt_names = _need(kpt_names, "--kpt-names", "coco (no keypoints in categories)")
            notes.append(f"{src} has no keypoints: {len(kpt_names)} unlabelled keypoint(s) added")
            for a in anns:
                for o in a.objects:
                    o.keypoints = np.zeros((len(kpt_names), 3))
        images = images or src.parent
        items = [
            Item(a, _find_image(images, a, f"{src}: images[{i}]"), f"{src}: images[{i}]")
            for i, a in enumerate(anns)
        ]
    else:
        raise ConfigError(f"--from {fmt!r} not one of {', '.join(SOURCES)}")
    used = {it.image.resolve() for it in items}
    unused = [
        p
        for p in sorted(images.iterdir())
        if p.suffix.lower() in IMAGE_EXTS and p.resolve() not in used
    ]
    if unused:
        notes.append(
            f"{len(unused)} image(s) in {images} have no annotation and were not "
            f"converted (first: {unused[0].name})"
        )
    return items, list(names), list(kpt_names), notes


def _read_yolo(
    src: Path,
    names: Sequence[str] | None,
    kpt_names: Sequence[str] | None,
    images: Path | None,
    clip: bool,
    notes: list[str],
) -> tuple[list[Item], list[str], list[str]]:
    if images is not None:
        raise ConfigError("--from yolo: --images is not used (data.yaml names the images)")
    yaml_path = src if src.suffix in (".yaml", ".yml") else src / "data.yaml"
    check_complete(yaml_path.parent)
    data = yolo_pose.read_data_yaml(yaml_path)
    if "kpt_shape" not in data:
        raise FileFormatError(f"{yaml_path}: field 'kpt_shape' missing (not a pose dataset?)")
    k, _ = data["kpt_shape"]
    found = data["names"]
    names = _agree(names, found, "--names", yaml_path)
    if data.get("kpt_names"):
        kn = _agree(kpt_names, data["kpt_names"], "--kpt-names", yaml_path)
    else:  # data.yaml without kpt_names: given, or the p1, p2, ... convention of seed 001 §2.2
        kn = list(kpt_names or [f"p{i + 1}" for i in range(k)])
        if len(kn) != k:
            raise ConfigError(f"--kpt-names {kn} has {len(kn)} names, kpt_shape has {k}")
    base = yaml_path.parent / str(data["path"]) if data.get("path") else yaml_path.parent
    items: list[Item] = []
    missing = 0
    for split in SPLITS:
        val = data.get(split)
        if val is None:
            continue
        if not isinstance(val, str):
            raise FileFormatError(f"{yaml_path}: field {split!r} must be one folder, got {val!r}")
        img_dir = base / val
        if not img_dir.is_dir():
            raise FileFormatError(f"{yaml_path}: {split} folder {img_dir} is not a folder")
        lab_dir = _labels_dir(img_dir)
        for p in sorted(img_dir.iterdir()):
            if p.suffix.lower() not in IMAGE_EXTS:
                continue
            w, h, _ = image_info(p)
            lab = lab_dir / f"{p.stem}.txt"
            if lab.is_file():
                ann = yolo_pose.read_labels(lab, w, h, data["kpt_shape"], p.name, clip, len(names))
            else:
                ann, missing = ImageAnn(p.name, w, h), missing + 1
            items.append(Item(ann, p, str(lab), split))
    if missing:
        notes.append(f"{missing} image(s) without a label file converted as background")
    return items, names, kn


def _check_collisions(items: list[Item], by_split: bool) -> None:
    seen: dict[tuple[str, str], Item] = {}
    for it in items:
        key = (it.split if by_split else "", it.image.stem.casefold())
        if key in seen:
            a = seen[key]
            raise FileFormatError(
                f"{a.source} ({a.image.name}) and {it.source} ({it.image.name}) map to the same "
                f"output name {it.image.stem!r}; rename one"
            )
        seen[key] = it


def _check_channels(items: list[Item], channels: int, notes: list[str]) -> None:
    if channels not in (3, 4) or isinstance(channels, bool):
        raise ConfigError(f"--channels must be 3 or 4, got {channels!r}")
    four = [it for it in items if image_info(it.image)[2] == 4]
    if channels == 4 and len(four) < len(items):
        bad = next(it for it in items if it not in four)
        raise FileFormatError(f"{bad.image}: --channels 4 but the image does not have 4 channels")
    if channels == 3 and four:
        notes.append(
            f"{len(four)} image(s) have 4 channels (first: {four[0].image.name}); "
            "data.yaml says channels: 3, so training reads colour only (--channels 4 "
            "if the 4th channel is pickpoint depth)"
        )


def _prepare_out(out: Path, overwrite: bool, sources: Sequence[Path]) -> None:
    """Refuse an ``out`` that is a file, holds a source, or is not empty (without ``overwrite``);
    then create it with :data:`INCOMPLETE_MARKER` *before* removing an earlier output, so that a
    removal or a write cut short never leaves a folder that looks complete."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} exists and is not a folder")
    ro = out.resolve()
    for s in sources:
        rs = s.resolve()
        if ro == rs or ro in rs.parents:
            raise ConfigError(f"--out {out} contains the source {s}; choose another")
    stale = out.exists() and any(out.iterdir())
    if stale and not overwrite:
        why = "holds an interrupted run" if (out / INCOMPLETE_MARKER).exists() else "is not empty"
        raise ConfigError(f"--out {out} {why}; choose a new folder or pass --overwrite")
    try:
        mark_incomplete(
            out,
            "pickpoint convert is writing this folder (or was interrupted): do not use it; "
            "run the conversion again with --overwrite",
        )
        for name in _OUTPUTS if stale else ():
            p = out / name
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists():
                p.unlink()
    except OSError as exc:
        raise FileFormatError(f"cannot write to --out {out} ({exc})") from None


def _write(
    items: list[Item],
    out: Path,
    fmt: str,
    names: list[str],
    kpt_names: list[str],
    flip_idx: Sequence[int] | None,
    channels: int,
    report: ConvertReport,
) -> None:
    by_split: dict[str, list[ImageAnn]] = {}
    lost_kpts = rounded = 0
    for it in items:
        a = it.ann
        folder = out / ("images" if fmt in ("yolo", "coco") else "") / it.split
        folder.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(it.image, folder / it.image.name)
        ann = ImageAnn(it.image.name, a.width, a.height, a.objects)
        stem = it.image.stem
        if fmt == "yolo":
            yolo_pose.write_labels(out / "labels" / it.split / f"{stem}.txt", ann)
        elif fmt == "labelme":
            doc = labelme.to_labelme(ann, names, kpt_names)
            (folder / f"{stem}.json").write_text(json.dumps(doc, indent=1), encoding="utf-8")
        elif fmt == "voc":
            tol = tolerance(a.width, a.height)  # YOLO 6-decimal noise is not "rounding"
            for o in ann.objects:
                lost_kpts += int((o.keypoints[:, 2] > 0).sum())
                rounded += any(abs(v - round(v)) > tol for v in o.box)
            (folder / f"{stem}.xml").write_text(voc.to_voc_xml(ann, names), encoding="utf-8")
        by_split.setdefault(it.split, []).append(ann)
        report.images += 1
        report.objects += len(ann.objects)
    report.per_split = {s: len(by_split[s]) for s in SPLITS if s in by_split}
    if fmt == "coco":
        (out / "annotations").mkdir(exist_ok=True)
        for s, anns in by_split.items():
            doc = coco.to_coco(anns, names, kpt_names)
            (out / "annotations" / f"{s}.json").write_text(json.dumps(doc), encoding="utf-8")
    elif fmt == "yolo":
        yolo_pose.write_data_yaml(
            out / "data.yaml",
            names,
            (len(kpt_names), 3),
            flip_idx,
            channels=channels,
            splits=[s for s in SPLITS if s in by_split],
            extra={"kpt_names": {i: list(kpt_names) for i in range(len(names))}},
        )
    if lost_kpts:
        report.notes.append(f"{lost_kpts} labelled keypoint(s) not written (VOC has no keypoints)")
    if rounded:
        report.notes.append(
            f"{rounded} box(es) with fractional edges rounded to whole pixels (VOC stores integers)"
        )


def convert(
    src: str | Path,
    out: str | Path,
    src_format: str,
    dst_format: str,
    names: Sequence[str] | None = None,
    kpt_names: Sequence[str] | None = None,
    images: str | Path | None = None,
    split: str | Sequence[float] | None = None,
    seed: int = 0,
    clip: bool = False,
    overwrite: bool = False,
    flip_idx: Sequence[int] | None = None,
    channels: int = 3,
) -> ConvertReport:
    """Convert ``src`` (format ``src_format``) into ``out`` (format ``dst_format``).

    ``names`` / ``kpt_names`` are required where the source does not carry them (LabelMe; VOC
    names, its keypoints default to one unlabelled ``p1``); where it does, they must agree.
    ``split`` (``"8:1:1"``) redistributes images over train/val/test with ``seed``; without it
    a YOLO source keeps its splits and the others go to ``train``. ``clip`` clips out-of-image
    geometry instead of refusing it (counted in the report). ``flip_idx`` (YOLO output) defaults
    to the identity. ``channels`` (YOLO output, ``data.yaml``) is 3 (colour; a 4th channel is
    ignored by the loader) or 4 (every image must then have 4 channels, e.g. pickpoint's RGB-D
    PNGs). Raises :class:`ConfigError` / :class:`FileFormatError` before anything is
    written when an input is bad.
    """
    src, out = Path(src), Path(out)
    if src_format not in SOURCES or dst_format not in TARGETS:
        raise ConfigError(
            f"--from must be one of {SOURCES} and --to one of {TARGETS}, "
            f"got {src_format!r} -> {dst_format!r}"
        )
    if (src_format == "yolo") == (dst_format == "yolo"):
        raise ConfigError(f"{src_format} -> {dst_format}: exactly one of --from/--to must be yolo")
    if not src.exists():
        raise FileFormatError(f"{src}: no such file or folder")
    imgs = Path(images) if images is not None else None
    if imgs is not None and not imgs.is_dir():
        raise FileFormatError(f"{imgs}: --images is not a folder")
    items, names_, kpts, notes = read_source(src, src_format, names, kpt_names, imgs, clip)
    if not items:
        raise FileFormatError(f"{src}: no images to convert")
    if split is not None:
        ratios = parse_ratios(split)
        of = split_sources([it.image.stem for it in items], ratios, seed)
        for it in items:
            it.split = of[it.image.stem]
    _check_collisions(items, by_split=split is None and src_format == "yolo")
    if flip_idx is not None:
        if dst_format != "yolo":
            raise ConfigError("--flip-idx only applies to --to yolo")
        if sorted(flip_idx) != list(range(len(kpts))):
            raise ConfigError(
                f"--flip-idx {list(flip_idx)} is not a permutation of the {len(kpts)} keypoints"
            )
    if dst_format == "yolo":
        _check_channels(items, channels, notes)
    report = ConvertReport(out, notes=notes)
    for it in items:
        report.clipped.add(it.ann.clipped)
    sources = [src if src.is_dir() else src.parent, *([imgs] if imgs else [])]
    _prepare_out(out, overwrite, sources)
    try:
        _write(items, out, dst_format, names_, kpts, flip_idx, channels, report)
    except KeyboardInterrupt:
        raise KeyboardInterrupt(
            f"{out} is left incomplete ({INCOMPLETE_MARKER}); run again with --overwrite"
        ) from None
    except PickpointError:
        raise
    except OSError as exc:  # disk full, permissions: the marker stays, the folder is refused
        raise FileFormatError(f"cannot write to --out {out} ({exc})") from None
    (out / INCOMPLETE_MARKER).unlink()
    if dst_format == "yolo":
        report.defects = check_dataset(out)
    return report
