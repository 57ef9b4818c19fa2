"""Write a synthetic dataset: an Ultralytics pose dataset plus raw ground truth.

Layout (all paths relative; see docs/data.md)::

    OUT/
      data.yaml                       train/val/test: images/<split> (no `path` key: relative to
                                      the yaml), channels: 4, kpt_shape: [1, 3], flip_idx, names,
                                      encoding: bgrd (the input encoding of the images)
      images/<split>/<name>.png       the frame in the dataset's input encoding
                                      (pickpoint.rgbd.encodings; default bgrd: RGBA PNG = R, G,
                                      B, encoded depth, marked with "encoding": "bgrd")
      labels/<split>/<name>.txt       class cx cy w h px py v
      raw/rig.yaml                    camera rig (identity: depth registered to colour)
      raw/<frame>_color.png           8-bit RGB
      raw/<frame>_depth.png           16-bit depth, millimetres, 0 = no reading
      raw/<frame>_instances.png       16-bit instance ids (index into the JSON's "instances")
      raw/<frame>.json                ground truth: 3D picking points, visibility, fruit boxes,
                                      fruit masks (COCO RLE), reasons for unlabelled bunches
      annotations/<split>.json        COCO keypoints (--coco)
      labelme/<split>/<frame>.json    LabelMe (--labelme), pointing at raw/<frame>_color.png
      contact_sheet.png               a few frames with labels drawn (--contact-sheet)
      synth.yaml                      generator parameters, seed and counts

The training images are written in the encoding (``--encoding``) rather than produced from the
raw colour/depth on the fly: Ultralytics trains, validates and caches from image files, so the
file is the one place where the dataloader's input is defined, and ``encode(frame)`` written by
:func:`pickpoint.rgbd.encodings.write_encoded_image` reads back as exactly the array the
pipeline passes to ``predict`` (docs/decisions.md, "Input encodings"). Encodings that need
intrinsics (``ctd``) use the generator's rig; augmented copies are encoded after augmentation
(a horizontal flip keeps the rig, the principal point being at the image centre; the affine
warps of x7 are encoded with the unwarped intrinsics, an approximation like the warp itself).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pickpoint.data.augment import Sample, augment_x5, augment_x7
from pickpoint.data.formats.common import ImageAnn, ObjectAnn
from pickpoint.data.split import SPLITS, split_sources
from pickpoint.data.synth import CLASS_NAMES, SceneGenerator, SynthFrame, SynthParams
from pickpoint.data.synth.labels import rle_encode_box
from pickpoint.data.synth.scene import KIND_NAMES
from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.files import INCOMPLETE_MARKER
from pickpoint.progress import progress as progress_bar

KPT_NAMES = ("p1",)  # the picking point (seed 000 Fig. 3)


def _r(v: float, nd: int = 6) -> float:
    return float(round(float(v), nd))


def frame_annotation(frame: SynthFrame, occluded_visibility: int = 0) -> ImageAnn:
    """YOLO-pose annotation of the labelled bunches of ``frame``.

    Pickable bunches carry their picking point with v = 2. Non-pickable ones get v = 0 (seed 000
    §2.1.3: only the bunch is labelled) unless ``occluded_visibility = 1``, which writes the
    hidden picking point with v = 1 (the seed 001 §2.2 ``pi_NO`` convention).
    """
    h, w = frame.color.shape[:2]
    objs = []
    for b in frame.labels.labelled:
        x, y = b.pick_uv[0] + 0.5, b.pick_uv[1] + 0.5
        if b.visibility == 2:
            kp = [[x, y, 2.0]]
        elif occluded_visibility == 1 and b.visibility == 1:
            x0, y0, x1, y1 = b.box_xyxy
            inside = x0 <= x <= x1 and y0 <= y <= y1
            kp = [[x, y, 1.0]] if inside else [[0.0, 0.0, 0.0]]
        else:
            kp = [[0.0, 0.0, 0.0]]
        objs.append(ObjectAnn(b.cls, b.box_xyxy, np.array(kp)))
    return ImageAnn(f"{frame.frame_id}.png", w, h, objs)


def ground_truth(frame: SynthFrame, split: str, seed: int, index: int) -> dict[str, Any]:
    """The per-frame ground-truth JSON document (floats rounded to 1e-6 for stable bytes)."""
    fid = frame.frame_id
    inst = frame.instances
    lut = frame.scene.lookup_tables()
    bunches = []
    for b in frame.labels.bunches:
        bunches.append(
            {
                "bunch": b.bunch,
                "row": b.row,
                "labelled": b.labelled,
                "reason": b.reason,
                "class": b.cls,
                "class_name": CLASS_NAMES[b.cls],
                "box_xyxy": None if b.box_xyxy is None else [_r(v, 3) for v in b.box_xyxy],
                "pick_point_xyz_m": [_r(v) for v in b.pick_xyz_m],
                "pick_point_uv": [_r(v) for v in b.pick_uv],
                "pick_point_label_xy": [_r(b.pick_uv[0] + 0.5), _r(b.pick_uv[1] + 0.5)],
                "visibility": b.visibility,
                "visible_px": b.visible_px,
                "visible_fraction": _r(b.visible_fraction, 4),
                "covered_by_construction": b.covered_by_construction,
                "fruit_instances": b.fruit_ids,
            }
        )
    fruits = []
    for f in frame.labels.fruits:
        entry: dict[str, Any] = {
            "instance": f.inst,
            "bunch": f.bunch,
            "index": f.index,
            "ripeness": f.ripeness,
            "center_xyz_m": [_r(v) for v in f.center_xyz_m],
            "radius_m": _r(f.radius_m),
            "box_xyxy": None if f.box_xyxy is None else [_r(v, 3) for v in f.box_xyxy],
            "visible_px": f.visible_px,
            "visible_fraction": _r(f.visible_fraction, 4),
        }
        if f.box_xyxy is not None and f.visible_px > 0:
            x0, y0, x1, y1 = (int(v) for v in f.box_xyxy)
            crop = inst[y0:y1, x0:x1] == f.inst
            entry["mask_rle"] = rle_encode_box(crop, x0, y0, *inst.shape)
        fruits.append(entry)
    light = frame.scene.lighting
    return {
        "frame_id": fid,
        "seed": seed,
        "index": index,
        "split": split,
        "width": int(inst.shape[1]),
        "height": int(inst.shape[0]),
        "color": f"{fid}_color.png",
        "depth": f"{fid}_depth.png",
        "instances_png": f"{fid}_instances.png",
        "rig": "rig.yaml",
        "depth_unit": "mm",
        "conventions": {
            "xyz": "camera optical frame, metres (x right, y down, z forward)",
            "uv": "pixel centres at integers (pickpoint.rgbd.project)",
            "box_xyxy/label_xy": "corner-origin pixels, x = u + 0.5",
            "mask_rle": "COCO uncompressed RLE, column-major",
        },
        "classes": list(CLASS_NAMES),
        "row_depths_m": [_r(v) for v in frame.scene.row_depths_m],
        "bunches": bunches,
        "fruits": fruits,
        "instances": {
            "kind": [KIND_NAMES[k] for k in lut["kind"].tolist()],
            "row": lut["row"].tolist(),
            "bunch": lut["bunch"].tolist(),
            "fruit": lut["fruit"].tolist(),
        },
        "lighting": {
            "sun_dir": [_r(v) for v in light.sun_dir],
            "sun": _r(light.sun),
            "ambient": _r(light.ambient),
            "exposure": _r(light.exposure),
            "wb_gains": [_r(v) for v in light.wb_gains],
            "motion_blur_px": light.blur_px,
        },
    }


def _imwrite(path: Path, img: np.ndarray, level: int = 1) -> None:
    if not cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, level]):
        raise FileFormatError(f"{path}: OpenCV could not write the image")


def depth_preview(depth_mm: np.ndarray, near_mm: float = 300, far_mm: float = 1000) -> np.ndarray:
    """Colour-mapped depth (RGB uint8) for viewing; black = no reading."""
    d = depth_mm.astype(np.float32)
    code = np.clip((d - near_mm) / (far_mm - near_mm) * 255, 0, 255).astype(np.uint8)
    img = cv2.applyColorMap(255 - code, cv2.COLORMAP_TURBO)[..., ::-1].copy()
    img[(depth_mm == 0) | (d > far_mm * 1.6)] = 0
    return img


def draw_labels(frame: SynthFrame) -> np.ndarray:
    """Colour image with labels: pickable blue, non-pickable aqua (as seed 000 Fig. 7),
    picking points as magenta crosses (hidden ones as small white x), unlabelled visible
    bunches as thin grey boxes."""
    img = frame.color.copy()
    for b in frame.labels.bunches:
        if b.box_xyxy is None or b.visible_px == 0:
            continue
        x0, y0, x1, y1 = (int(round(v)) for v in b.box_xyxy)
        if not b.labelled:
            cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), (150, 150, 150), 1)
            continue
        colour = (30, 90, 255) if b.cls == 0 else (0, 230, 230)
        cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), colour, 2)
        u, v = (int(round(c)) for c in b.pick_uv)
        if b.visibility == 2:
            cv2.drawMarker(img, (u, v), (255, 0, 255), cv2.MARKER_CROSS, 18, 2)
        else:
            cv2.drawMarker(img, (u, v), (255, 255, 255), cv2.MARKER_TILTED_CROSS, 8, 1)
    return img


def contact_sheet(frames: Sequence[SynthFrame], tile_w: int = 320, cols: int = 2) -> np.ndarray:
    """Grid of (labelled colour | depth) pairs, RGB uint8."""
    tiles = []
    for f in frames:
        h, w = f.color.shape[:2]
        th = int(round(tile_w * h / w))
        a = cv2.resize(draw_labels(f), (tile_w, th), interpolation=cv2.INTER_AREA)
        b = cv2.resize(depth_preview(f.depth_mm), (tile_w, th), interpolation=cv2.INTER_NEAREST)
        pair = np.concatenate([a, b], axis=1)
        cv2.putText(pair, f.frame_id, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
        tiles.append(pair)
    if not tiles:
        raise ConfigError("contact_sheet: no frames")
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[i : i + cols], axis=1) for i in range(0, len(tiles), cols)]
    return np.concatenate(rows, axis=0)


@dataclass
class DatasetStats:
    frames: int = 0
    images: int = 0
    per_split: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SPLITS, 0))
    pickable: int = 0
    non_pickable: int = 0
    unlabelled_bunches: int = 0
    fruits_visible: int = 0
    ripeness: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def bunches_per_frame(self) -> float:
        return (self.pickable + self.non_pickable) / max(self.frames, 1)

    def to_dict(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "images": self.images,
            "per_split": self.per_split,
            "pickable": self.pickable,
            "non_pickable": self.non_pickable,
            "unlabelled_bunches": self.unlabelled_bunches,
            "labelled_bunches_per_frame": round(self.bunches_per_frame, 3),
            "fruits_visible": self.fruits_visible,
            "ripeness": dict(sorted(self.ripeness.items())),
        }


_OUTPUTS = ("images", "labels", "raw", "annotations", "labelme", "data.yaml", "synth.yaml",
            "contact_sheet.png")  # fmt: skip


def _prepare_out(out: Path, overwrite: bool) -> None:
    """Refuse a non-empty output folder (stale frames of an earlier run would mix in), or, with
    ``overwrite``, remove only what a previous ``pickpoint synth`` wrote there."""
    import shutil

    if out.exists() and not out.is_dir():
        raise ConfigError(f"synth: --out {out} exists and is not a folder")
    if not out.exists() or not any(out.iterdir()):
        return
    if not overwrite:
        if (out / INCOMPLETE_MARKER).exists():
            raise ConfigError(
                f"synth: --out {out} holds an interrupted run ({INCOMPLETE_MARKER} is there); "
                "pass --overwrite to write it again, or choose a new folder"
            )
        raise ConfigError(
            f"synth: --out {out} is not empty; choose a new folder or pass --overwrite"
        )
    _mark_incomplete(out)  # first: a removal cut short must not leave a "complete" folder
    for name in _OUTPUTS:
        p = out / name
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()


#: Name prefix of the background PNG-writer thread of :func:`write_dataset`.
WRITER_THREAD_PREFIX = "pickpoint-synth-writer"


def _mark_incomplete(out: Path) -> None:
    """Create ``out`` with :data:`INCOMPLETE_MARKER` in it, before any other file is written;
    :func:`write_dataset` removes the marker after its last file (``synth.yaml``)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / INCOMPLETE_MARKER).write_text(
            "pickpoint synth is writing this folder (or was interrupted): do not train on it; "
            "run `pickpoint synth --overwrite` to write it again\n",
            encoding="utf-8",
        )
    except OSError as exc:
        raise FileFormatError(f"synth: cannot write to --out {out} ({exc})") from None


def write_dataset(
    out: str | Path,
    n: int,
    seed: int = 0,
    params: SynthParams | None = None,
    ratios: Sequence[float] = (8, 1, 1),
    coco: bool = False,
    labelme: bool = False,
    sheet: bool = False,
    augment: str = "none",
    occluded_visibility: int = 0,
    progress: bool = True,
    sheet_frames: int = 6,
    overwrite: bool = False,
    encoding: str = "bgrd",
) -> DatasetStats:
    """Generate ``n`` frames into ``out`` (see the module docstring for the layout).

    ``encoding`` names the input encoding of the training images
    (:func:`pickpoint.rgbd.encodings.encoding_names`: ``rgb``, ``bgrd``, ``ctd``); it is
    recorded with its channel count in ``data.yaml`` (``encoding:``, ``channels:``), and each
    4-channel image's marker names it. The raw colour/depth/ground truth do not depend on it.

    ``out`` carries :data:`pickpoint.files.INCOMPLETE_MARKER` from before the first file until
    after the last one, so an interrupted run (Ctrl-C, a full disk) leaves a folder that
    :func:`pickpoint.files.check_complete` refuses; ``overwrite=True`` writes it again. On
    Ctrl-C the background writer is shut down and a ``KeyboardInterrupt`` saying how many
    frames were written is raised.
    """
    import yaml

    from pickpoint.data.formats import coco as coco_fmt
    from pickpoint.data.formats import labelme as labelme_fmt
    from pickpoint.data.formats.yolo_pose import write_data_yaml, write_labels
    from pickpoint.rgbd import CameraRig, RGBDFrame
    from pickpoint.rgbd.encode import FAR_MM, NEAR_MM
    from pickpoint.rgbd.encodings import get_encoding, write_encoded_image

    try:
        enc = get_encoding(encoding)
    except ConfigError as exc:
        raise ConfigError(f"synth: --encoding: {exc}") from None
    if n < 1:
        raise ConfigError(f"synth: --n must be >= 1, got {n}")
    if augment not in ("none", "x5", "x7"):
        raise ConfigError(f"synth: --augment must be none, x5 or x7, got {augment!r}")
    if occluded_visibility not in (0, 1):
        raise ConfigError(
            f"synth: occluded keypoint visibility must be 0 or 1, got {occluded_visibility}"
        )
    params = params or SynthParams()
    out = Path(out)
    _prepare_out(out, overwrite)
    _mark_incomplete(out)
    gen = SceneGenerator(params, seed)
    ids = [gen.frame_id(i) for i in range(n)]
    split_of = split_sources(ids, ratios, seed)
    raw = out / "raw"
    raw.mkdir(parents=True, exist_ok=True)
    for s in SPLITS:
        (out / "images" / s).mkdir(parents=True, exist_ok=True)
        (out / "labels" / s).mkdir(parents=True, exist_ok=True)
    rig = CameraRig.from_intrinsics(gen.intrinsics)
    rig.save(raw / "rig.yaml")
    stats = DatasetStats()
    coco_images: dict[str, list[ImageAnn]] = {s: [] for s in SPLITS}
    sheet_list: list[SynthFrame] = []
    t0 = time.perf_counter()
    flip_idx = [0]
    bar = progress_bar(n, "synth", enabled=progress)
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=WRITER_THREAD_PREFIX)
    jobs: list[Future] = []
    try:
        for i, fid in enumerate(ids):
            frame = gen.frame(i)
            split = split_of[fid]
            ann = frame_annotation(frame, occluded_visibility)
            # raw ground truth
            # PNG encoding runs in a background thread (OpenCV releases the GIL) while the next
            # frame renders; file contents do not depend on the order, so bytes stay identical
            jobs.append(
                pool.submit(_imwrite, raw / f"{fid}_color.png", frame.color[..., ::-1].copy())
            )
            jobs.append(pool.submit(_imwrite, raw / f"{fid}_depth.png", frame.depth_mm))
            jobs.append(
                pool.submit(
                    _imwrite, raw / f"{fid}_instances.png", frame.instances.astype(np.uint16)
                )
            )
            gt = ground_truth(frame, split, seed, i)
            (raw / f"{fid}.json").write_text(
                json.dumps(gt, separators=(",", ":")), encoding="utf-8"
            )
            # training images (+ augmented copies, which stay in the source's split)
            sample = Sample(frame.color, frame.depth_mm, ann)
            rng_aug = np.random.default_rng([seed, i, 1])
            if augment == "x5":
                variants = augment_x5(sample, rng_aug, flip_idx)
            elif augment == "x7":
                variants = augment_x7(
                    sample, rng_aug, pickable_rule=(0, 1), keep_occluded=occluded_visibility == 1
                )
            else:
                variants = [("orig", sample)]
            for suffix, s in variants:
                name = fid if suffix == "orig" else f"{fid}_{suffix}"
                a = ImageAnn(f"images/{split}/{name}.png", s.ann.width, s.ann.height, s.ann.objects)
                if s.depth.any():
                    x = enc.encode(RGBDFrame(s.color, s.depth, rig, frame_id=name), NEAR_MM, FAR_MM)
                elif enc.encode_color_only is not None:
                    # nothing within sensor range (possible with custom params): depth-derived
                    # channels 0 (an RGBDFrame refuses all-zero depth)
                    x = enc.encode_color_only(s.color)
                else:
                    raise ConfigError(
                        f"synth: frame {name} has no depth reading and encoding {enc.name!r} "
                        "cannot encode a frame without depth"
                    )
                jobs.append(
                    pool.submit(
                        write_encoded_image,
                        out / "images" / split / f"{name}.png",
                        x,
                        enc,
                        NEAR_MM,
                        FAR_MM,
                    )
                )
                write_labels(out / "labels" / split / f"{name}.txt", a)
                coco_images[split].append(a)
                stats.images += 1
                stats.per_split[split] += 1
            if labelme:
                d = out / "labelme" / split
                d.mkdir(parents=True, exist_ok=True)
                lm = labelme_fmt.to_labelme(
                    ann, CLASS_NAMES, KPT_NAMES, image_path=f"../../raw/{fid}_color.png"
                )
                (d / f"{fid}.json").write_text(json.dumps(lm, indent=1), encoding="utf-8")
            stats.frames += 1
            for b in frame.labels.bunches:
                if b.labelled:
                    stats.pickable += b.cls == 0
                    stats.non_pickable += b.cls == 1
                elif b.visible_px > 0:
                    stats.unlabelled_bunches += 1
            for f in frame.labels.fruits:
                if f.visible_px > 0:
                    stats.fruits_visible += 1
                    stats.ripeness[f.ripeness] = stats.ripeness.get(f.ripeness, 0) + 1
            if sheet and len(sheet_list) < sheet_frames:
                sheet_list.append(frame)
            bar.update()
            if len(jobs) > 16:  # bound memory; surface errors early
                for j in jobs:
                    j.result()
                jobs = []
        for j in jobs:
            j.result()
    except KeyboardInterrupt:
        raise KeyboardInterrupt(
            f"stopped after {stats.frames} of {n} frames; {out} is incomplete and keeps "
            f"{INCOMPLETE_MARKER} (write it again with --overwrite)"
        ) from None
    finally:
        # On Ctrl-C or an error: drop the queued PNG writes and wait for the one in progress,
        # so that no background thread writes into OUT after this function has returned.
        pool.shutdown(wait=True, cancel_futures=True)
        bar.close()
    write_data_yaml(
        out / "data.yaml",
        CLASS_NAMES,
        (1, 3),
        flip_idx,
        channels=enc.channels,
        extra={"encoding": enc.name},
    )
    if coco:
        (out / "annotations").mkdir(exist_ok=True)
        for s in SPLITS:
            doc = coco_fmt.to_coco(coco_images[s], CLASS_NAMES, KPT_NAMES)
            (out / "annotations" / f"{s}.json").write_text(json.dumps(doc), encoding="utf-8")
    if sheet and sheet_list:
        _imwrite(out / "contact_sheet.png", contact_sheet(sheet_list)[..., ::-1], level=9)
    stats.seconds = time.perf_counter() - t0
    meta = {
        "generator": "pickpoint.data.synth",
        "seed": seed,
        "n": n,
        "split": list(ratios),
        "augment": augment,
        "occluded_keypoint_visibility": occluded_visibility,
        "params": params.to_dict(),
        "stats": stats.to_dict(),
    }
    (out / "synth.yaml").write_text(yaml.safe_dump(meta, sort_keys=False), encoding="utf-8")
    (out / INCOMPLETE_MARKER).unlink()  # the last step: OUT is complete from here on
    return stats
