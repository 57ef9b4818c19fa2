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
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pickpoint.data.contact_sheet import contact_sheet as contact_sheet
from pickpoint.data.contact_sheet import depth_preview as depth_preview
from pickpoint.data.contact_sheet import draw_labels as draw_labels
from pickpoint.data.formats.common import ImageAnn
from pickpoint.data.frame_writer import (
    FrameJob,
    FrameResult,
    FrameWriter,
    check_workers,
    write_parallel,
)
from pickpoint.data.fruit_task import FRUIT_CLASS_NAMES, draw_fruit_labels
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
from pickpoint.data.tomato_task import TOMATO_CLASS_NAMES, draw_tomato_labels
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


def _frame_results(n: int, workers: int, job: FrameJob) -> Iterator[FrameResult]:
    """Per-frame results in index order: in this process (``workers == 1``; PNG encoding in a
    background thread, which OpenCV lets run beside the next frame's rendering) or in
    ``workers`` processes (:func:`pickpoint.data.frame_writer.write_parallel`)."""
    if workers > 1:
        yield from write_parallel(n, workers, job)
        return
    fw = FrameWriter(job)
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=WRITER_THREAD_PREFIX)
    jobs: list[Future] = []

    def submit(fn: Callable[..., Any], *args: Any) -> None:
        jobs.append(pool.submit(fn, *args))

    try:
        for i in range(n):
            res = fw.write(i, submit, _imwrite)
            jobs[:] = _settle(jobs)  # bounds the queue; a failed write surfaces here
            yield res
        for j in jobs:
            j.result()
    finally:
        # On Ctrl-C or an error: drop the queued PNG writes and wait for the one in progress,
        # so that no background thread writes into OUT after this function has returned.
        pool.shutdown(wait=True, cancel_futures=True)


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
    workers: int = 1,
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

    ``workers`` > 1 renders and writes the frames in that many processes
    (:mod:`pickpoint.data.frame_writer`); the files are byte-identical to a serial run's, the
    files that depend on all frames are written here, in index order, and Ctrl-C or an error in
    a worker stops every worker before the interruption or the error is raised.
    """
    import yaml

    from pickpoint.data.formats import coco as coco_fmt
    from pickpoint.data.formats.yolo_pose import write_data_yaml
    from pickpoint.rgbd import CameraRig
    from pickpoint.rgbd.encodings import get_encoding

    if task not in TASKS:
        raise ConfigError(f"synth: --task must be one of {', '.join(TASKS)}, got {task!r}")
    workers = check_workers(workers)
    if task == "lychee" and workers > 1:
        raise ConfigError(
            "synth: --workers > 1 is not available for --task lychee (its writer, "
            "pickpoint.data.lychee_writer, runs in one process); use --workers 1"
        )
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
    CameraRig.from_intrinsics(gen.intrinsics).save(raw / "rig.yaml")
    job = FrameJob(out, seed, params, task, enc.name, augment, occluded_visibility, labelme,
                   split_of, tuple(names), tuple(kpt_names), tuple(flip_idx),
                   keep_frames=sheet_frames if sheet else 0)  # fmt: skip
    stats = DatasetStats()
    coco_images: dict[str, list[ImageAnn]] = {s: [] for s in SPLITS}
    sheet_list: list[SynthFrame] = []
    t0 = time.perf_counter()
    bar = progress_bar(n, "synth", enabled=progress)
    try:
        # closing(): the frame source (its PNG thread or worker processes) has stopped before
        # the interruption is reported
        with closing(_frame_results(n, workers, job)) as results:
            for res in results:
                # merged in index order: the same counts, COCO order and sheet as a serial run
                for key, v in res.counts.items():
                    setattr(stats, key, getattr(stats, key) + v)
                for key, v in res.per_split.items():
                    stats.per_split[key] += v
                for key, v in res.ripeness.items():
                    stats.ripeness[key] = stats.ripeness.get(key, 0) + v
                for split, a in res.coco:
                    coco_images[split].append(a)
                if res.frame is not None:
                    sheet_list.append(res.frame)
                bar.update()
    except KeyboardInterrupt:
        raise _interrupted(stats.frames, n, out) from None
    finally:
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
