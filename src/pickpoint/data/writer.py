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

import numpy as np

from pickpoint.data.augment import Sample, augment_x5, augment_x7
from pickpoint.data.contact_sheet import contact_sheet as contact_sheet
from pickpoint.data.contact_sheet import depth_preview as depth_preview
from pickpoint.data.contact_sheet import draw_labels as draw_labels
from pickpoint.data.formats.common import ImageAnn
from pickpoint.data.fruit_task import (
    FRUIT_CLASS_NAMES,
    draw_fruit_labels,
    fruit_annotation,
    fruit_targets,
    fruit_task_entry,
)
from pickpoint.data.ground_truth import _r as _r
from pickpoint.data.ground_truth import frame_annotation as frame_annotation
from pickpoint.data.ground_truth import ground_truth as ground_truth
from pickpoint.data.output import _OUTPUTS as _OUTPUTS
from pickpoint.data.output import _imwrite as _imwrite
from pickpoint.data.output import _interrupted, _settle
from pickpoint.data.output import _mark_incomplete as _mark_incomplete
from pickpoint.data.output import _prepare_out as _prepare_out
from pickpoint.data.split import SPLITS, split_sources
from pickpoint.data.synth import CLASS_NAMES, SceneGenerator, SynthFrame, SynthParams
from pickpoint.data.synth.tomato_scene import TOMATO_PARAMS, generate_tomato_scene
from pickpoint.data.tomato_task import FLIP_IDX as TOMATO_FLIP_IDX
from pickpoint.data.tomato_task import KPT_NAMES as TOMATO_KPT_NAMES
from pickpoint.data.tomato_task import (
    LABELME_KPT_NAMES,
    TOMATO_CLASS_NAMES,
    draw_tomato_labels,
    target_objects,
    tomato_gt_entry,
    tomato_targets,
)
from pickpoint.errors import ConfigError
from pickpoint.files import INCOMPLETE_MARKER
from pickpoint.progress import progress as progress_bar

KPT_NAMES = ("p1",)  # the picking point (seed 000 Fig. 3)
#: What ``--task`` can label: bunches with a picking point (seed 000), single fruits (seed 002),
#: large tomatoes with four classes and four keypoints (seed 001), or lychee fruit boxes with
#: clusters, cut points and branch masks (seed 003, :mod:`pickpoint.data.lychee_writer`).
TASKS = ("bunch", "fruit", "tomato", "lychee")
#: The input encoding each task writes when none is given: the seed's own input.
TASK_ENCODINGS = {"bunch": "bgrd", "fruit": "bgrd", "tomato": "rgb", "lychee": "rgb"}


@dataclass
class DatasetStats:
    frames: int = 0
    images: int = 0
    per_split: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SPLITS, 0))
    pickable: int = 0
    non_pickable: int = 0
    unlabelled_bunches: int = 0
    fruits_visible: int = 0
    ripe_targets: int = 0
    fully_exposed_targets: int = 0
    ripeness: dict[str, int] = field(default_factory=dict)
    tomatoes_pickable: int = 0
    tomatoes_immature: int = 0
    stem_boxes: int = 0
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
            "ripe_targets": self.ripe_targets,
            "fully_exposed_targets": self.fully_exposed_targets,
            "ripeness": dict(sorted(self.ripeness.items())),
            "tomatoes_pickable": self.tomatoes_pickable,
            "tomatoes_immature": self.tomatoes_immature,
            "stem_boxes": self.stem_boxes,
        }


#: Name prefix of the background PNG-writer thread of :func:`write_dataset`.
WRITER_THREAD_PREFIX = "pickpoint-synth-writer"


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
    encoding: str | None = None,
    task: str = "bunch",
) -> DatasetStats:
    """Generate ``n`` frames into ``out`` (see the module docstring for the layout).

    ``encoding`` names the input encoding of the training images
    (:func:`pickpoint.rgbd.encodings.encoding_names`: ``rgb``, ``bgrd``, ``ctd``); it is
    recorded with its channel count in ``data.yaml`` (``encoding:``, ``channels:``), and each
    4-channel image's marker names it. The raw colour/depth/ground truth do not depend on it.
    ``None`` takes the task's own (:data:`TASK_ENCODINGS`: ``bgrd``, for seed 001 ``rgb``).

    ``task`` names what is labelled: ``bunch`` (seed 000: pickable / non-pickable bunches with
    their picking point, a pose dataset) or ``fruit`` (seed 002: one box per visible ripe fruit,
    a detection dataset without keypoints; :mod:`pickpoint.data.fruit_task`) or ``tomato``
    (seed 001: large tomatoes, four classes and four keypoints, :mod:`pickpoint.data.tomato_task`;
    ``params=None`` then means :class:`SynthParams` with
    :data:`~pickpoint.data.synth.tomato_scene.TOMATO_PARAMS` applied).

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

    if task not in TASKS:
        raise ConfigError(f"synth: --task must be one of {', '.join(TASKS)}, got {task!r}")
    if task == "lychee":  # seed 003: fruit boxes + branch masks (pickpoint.data.lychee_writer)
        from pickpoint.data.lychee_writer import write_lychee_dataset

        return write_lychee_dataset(out, n, seed, params, ratios, sheet, augment, progress,
                                    sheet_frames, overwrite, encoding, coco, labelme,
                                    occluded_visibility)  # type: ignore[return-value]  # fmt: skip
    encoding = TASK_ENCODINGS[task] if encoding is None else encoding
    try:
        enc = get_encoding(encoding)
    except ConfigError as exc:
        raise ConfigError(f"synth: --encoding: {exc}") from None
    if n < 1:
        raise ConfigError(f"synth: --n must be >= 1, got {n}")
    if augment not in ("none", "x5", "x7"):
        raise ConfigError(f"synth: --augment must be none, x5 or x7, got {augment!r}")
    if task == "fruit" and augment == "x7":
        raise ConfigError(
            "synth: --augment x7 (seed 001 §2.3) relabels bunches by their picking point and "
            "does not apply to --task fruit; use none or x5"
        )
    if occluded_visibility not in (0, 1):
        raise ConfigError(
            f"synth: occluded keypoint visibility must be 0 or 1, got {occluded_visibility}"
        )
    if task == "tomato":
        params = params or SynthParams().replace(**TOMATO_PARAMS)
    params = params or SynthParams()
    out = Path(out)
    _prepare_out(out, overwrite)
    _mark_incomplete(out)
    gen = SceneGenerator(params, seed, generate_tomato_scene if task == "tomato" else None)
    names, kpt_names = (FRUIT_CLASS_NAMES, ()) if task == "fruit" else (CLASS_NAMES, KPT_NAMES)
    kpt_shape: tuple[int, int] | None = None if task == "fruit" else (1, 3)
    flip_idx = [0]
    if task == "tomato":
        names, kpt_names, kpt_shape = TOMATO_CLASS_NAMES, TOMATO_KPT_NAMES, (4, 3)
        flip_idx = list(TOMATO_FLIP_IDX)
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
    bar = progress_bar(n, "synth", enabled=progress)
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=WRITER_THREAD_PREFIX)
    jobs: list[Future] = []
    try:
        for i, fid in enumerate(ids):
            frame = gen.frame(i)
            split = split_of[fid]
            if task == "fruit":
                targets = fruit_targets(frame, params)
                ann = fruit_annotation(frame, params)
            elif task == "tomato":
                tomatoes = tomato_targets(frame, params)
                ann = ImageAnn(
                    f"{fid}.png",
                    frame.color.shape[1],
                    frame.color.shape[0],
                    [o for t in tomatoes for o in target_objects(t, occluded_visibility)],
                )
            else:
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
            if task == "fruit":
                gt["task"] = "fruit"
                gt["fruit_classes"] = list(FRUIT_CLASS_NAMES)
                for entry, t in zip(gt["fruits"], targets, strict=True):
                    entry["fruit_task"] = fruit_task_entry(t)
                    stats.ripe_targets += t.labelled
                    stats.fully_exposed_targets += t.labelled and t.fully_exposed
            elif task == "tomato":
                gt["task"] = "tomato"
                gt["tomato_classes"] = list(TOMATO_CLASS_NAMES)
                gt["tomatoes"] = [tomato_gt_entry(t, frame.instances) for t in tomatoes]
                for t in tomatoes:
                    if t.labelled:
                        stats.tomatoes_pickable += t.pickable
                        stats.tomatoes_immature += not t.pickable
                        stats.stem_boxes += t.pickable and t.stem_box is not None
            (raw / f"{fid}.json").write_text(
                json.dumps(gt, separators=(",", ":")), encoding="utf-8"
            )
            # training images (+ augmented copies, which stay in the source's split)
            sample = Sample(frame.color, frame.depth_mm, ann)
            rng_aug = np.random.default_rng([seed, i, 1])
            if augment == "x5":
                variants = augment_x5(sample, rng_aug, None if task == "fruit" else flip_idx)
            elif augment == "x7":
                # seed 001's classes are ripeness stages, not the visibility of a point: no
                # relabelling of objects whose keypoint an augmentation hid
                variants = augment_x7(
                    sample,
                    rng_aug,
                    pickable_rule=None if task == "tomato" else (0, 1),
                    keep_occluded=occluded_visibility == 1,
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
                    ann,
                    names,
                    LABELME_KPT_NAMES if task == "tomato" else kpt_names,
                    image_path=f"../../raw/{fid}_color.png",
                )
                (d / f"{fid}.json").write_text(json.dumps(lm, indent=1), encoding="utf-8")
            stats.frames += 1
            for b in frame.labels.bunches if task == "bunch" else ():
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
            jobs = _settle(jobs)
        for j in jobs:
            j.result()
    except KeyboardInterrupt:
        raise _interrupted(stats.frames, n, out) from None
    finally:
        # On Ctrl-C or an error: drop the queued PNG writes and wait for the one in progress,
        # so that no background thread writes into OUT after this function has returned.
        pool.shutdown(wait=True, cancel_futures=True)
        bar.close()
    extra = {"encoding": enc.name, "task": "detect" if task == "fruit" else "pose"}
    if task == "tomato":
        extra["kpt_names"] = {i: list(kpt_names) for i in range(len(names))}  # Ultralytics form
    write_data_yaml(
        out / "data.yaml",
        names,
        kpt_shape,
        None if task == "fruit" else flip_idx,
        channels=enc.channels,
        extra=extra,
    )
    if coco:
        (out / "annotations").mkdir(exist_ok=True)
        for s in SPLITS:
            doc = coco_fmt.to_coco(coco_images[s], names, kpt_names)
            (out / "annotations" / f"{s}.json").write_text(json.dumps(doc), encoding="utf-8")
    if sheet and sheet_list:
        draw = {
            "fruit": lambda f: draw_fruit_labels(f, params),
            "tomato": lambda f: draw_tomato_labels(f, params),
        }.get(task)
        _imwrite(
            out / "contact_sheet.png", contact_sheet(sheet_list, draw=draw)[..., ::-1], level=9
        )
    stats.seconds = time.perf_counter() - t0
    meta = {
        "generator": "pickpoint.data.synth",
        "seed": seed,
        "n": n,
        "task": task,
        "split": list(ratios),
        "augment": augment,
        "occluded_keypoint_visibility": occluded_visibility,
        "params": params.to_dict(),
        "stats": stats.to_dict(),
    }
    (out / "synth.yaml").write_text(yaml.safe_dump(meta, sort_keys=False), encoding="utf-8")
    (out / INCOMPLETE_MARKER).unlink()  # the last step: OUT is complete from here on
    return stats
