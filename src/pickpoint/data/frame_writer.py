"""The per-frame half of ``pickpoint synth``: one frame's files, in this process or in workers.

:func:`pickpoint.data.writer.write_dataset` splits its work in two. Everything that belongs to
one frame index ``i`` (render it from ``(seed, i)``, write ``raw/<frame>_*.png`` and
``raw/<frame>.json``, the training image(s) and label file(s), the LabelMe file) is done by a
:class:`FrameWriter`, which returns a :class:`FrameResult` (the frame's counts and COCO entries).
Everything that depends on all frames (``data.yaml``, COCO files, the contact sheet,
``synth.yaml``) is written by the parent, from the results taken in index order.

Frames are independent (each draws from ``default_rng([seed, i])``), and a file's bytes do not
depend on which process wrote it, so ``--workers N`` writes the same files, byte for byte, as
a serial run (docs/data.md, "Parallel writing"). :func:`write_parallel` runs the frames in
``N`` worker processes started with the ``spawn`` method (safe when the parent has imported
torch or holds threads); workers ignore SIGINT, so that Ctrl-C reaches the parent only, which
stops handing out frames, waits for the frames in progress and reports how far it got.
"""

from __future__ import annotations

import json
import signal
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.data.augment import Sample, augment_x5, augment_x7
from pickpoint.data.formats.common import ImageAnn
from pickpoint.data.fruit_task import (
    FRUIT_CLASS_NAMES,
    fruit_annotation,
    fruit_targets,
    fruit_task_entry,
)
from pickpoint.data.ground_truth import frame_annotation, ground_truth
from pickpoint.data.output import _imwrite, encode_training_image
from pickpoint.data.synth import SceneGenerator, SynthFrame, SynthParams
from pickpoint.data.synth.tomato_scene import generate_tomato_scene
from pickpoint.data.tomato_task import (
    LABELME_KPT_NAMES,
    TOMATO_CLASS_NAMES,
    target_objects,
    tomato_gt_entry,
    tomato_targets,
)
from pickpoint.errors import ConfigError, PickpointError

#: Submit callback of :meth:`FrameWriter.write`: ``submit(fn, *args)`` runs ``fn(*args)`` now or
#: later (the serial writer hands PNG encoding to a background thread).
Submit = Callable[..., Any]


def check_workers(workers: Any) -> int:
    """``workers`` as an int >= 1, else :class:`ConfigError` naming the value."""
    if isinstance(workers, bool) or not isinstance(workers, int | np.integer) or workers < 1:
        raise ConfigError(
            f"synth: --workers must be an integer >= 1 (number of worker processes), "
            f"got {workers!r}"
        )
    return int(workers)


@dataclass(frozen=True)
class FrameJob:
    """Everything a :class:`FrameWriter` needs (picklable: it is sent to each worker)."""

    out: Path
    seed: int
    params: SynthParams
    task: str
    encoding: str
    augment: str
    occluded_visibility: int
    labelme: bool
    split_of: dict[str, str]
    names: tuple[str, ...]
    kpt_names: tuple[str, ...]
    flip_idx: tuple[int, ...]
    #: frames with an index below this are returned in :attr:`FrameResult.frame` (contact sheet)
    keep_frames: int = 0


@dataclass
class FrameResult:
    """What the parent needs from frame ``index``: counts and COCO entries (and the frame itself
    for the contact sheet). ``counts`` holds the :class:`~pickpoint.data.writer.DatasetStats`
    fields this frame adds to; ``ripeness`` the visible fruits per ripeness."""

    index: int
    counts: dict[str, int] = field(default_factory=dict)
    per_split: dict[str, int] = field(default_factory=dict)
    ripeness: dict[str, int] = field(default_factory=dict)
    coco: list[tuple[str, ImageAnn]] = field(default_factory=list)
    frame: SynthFrame | None = None

    def add(self, key: str, value: int | bool) -> None:
        self.counts[key] = self.counts.get(key, 0) + int(value)


class FrameWriter:
    """Writes the files of single frames of one dataset (see the module docstring)."""

    def __init__(self, job: FrameJob) -> None:
        from pickpoint.rgbd import CameraRig
        from pickpoint.rgbd.encodings import get_encoding

        self.job = job
        builder = generate_tomato_scene if job.task == "tomato" else None
        self.gen = SceneGenerator(job.params, job.seed, builder)
        self.enc = get_encoding(job.encoding)
        self.rig = CameraRig.from_intrinsics(self.gen.intrinsics)

    def write(self, i: int, submit: Submit, imwrite: Callable[..., None] = _imwrite) -> FrameResult:
        """Render frame ``i`` and write its files; PNG writes go through ``submit``."""
        from pickpoint.data.formats import labelme as labelme_fmt
        from pickpoint.data.formats.yolo_pose import write_labels
        from pickpoint.rgbd.encode import FAR_MM, NEAR_MM
        from pickpoint.rgbd.encodings import write_encoded_image

        job, params, task, out, enc, rig = (self.job, self.job.params, self.job.task,
                                            self.job.out, self.enc, self.rig)  # fmt: skip
        fid = self.gen.frame_id(i)
        res = FrameResult(i)
        frame = self.gen.frame(i)
        split = job.split_of[fid]
        raw = out / "raw"
        if task == "fruit":
            targets = fruit_targets(frame, params)
            ann = fruit_annotation(frame, params)
        elif task == "tomato":
            tomatoes = tomato_targets(frame, params)
            ann = ImageAnn(
                f"{fid}.png",
                frame.color.shape[1],
                frame.color.shape[0],
                [o for t in tomatoes for o in target_objects(t, job.occluded_visibility)],
            )
        else:
            ann = frame_annotation(frame, job.occluded_visibility)
        # raw ground truth; file contents do not depend on the order of the writes
        submit(imwrite, raw / f"{fid}_color.png", frame.color[..., ::-1].copy())
        submit(imwrite, raw / f"{fid}_depth.png", frame.depth_mm)
        submit(imwrite, raw / f"{fid}_instances.png", frame.instances.astype(np.uint16))
        gt = ground_truth(frame, split, job.seed, i)
        if task == "fruit":
            gt["task"] = "fruit"
            gt["fruit_classes"] = list(FRUIT_CLASS_NAMES)
            for entry, t in zip(gt["fruits"], targets, strict=True):
                entry["fruit_task"] = fruit_task_entry(t)
                res.add("ripe_targets", t.labelled)
                res.add("fully_exposed_targets", t.labelled and t.fully_exposed)
        elif task == "tomato":
            gt["task"] = "tomato"
            gt["tomato_classes"] = list(TOMATO_CLASS_NAMES)
            gt["tomatoes"] = [tomato_gt_entry(t, frame.instances) for t in tomatoes]
            for t in tomatoes:
                if t.labelled:
                    res.add("tomatoes_pickable", t.pickable)
                    res.add("tomatoes_immature", not t.pickable)
                    res.add("stem_boxes", t.pickable and t.stem_box is not None)
        (raw / f"{fid}.json").write_text(json.dumps(gt, separators=(",", ":")), encoding="utf-8")
        # training images (+ augmented copies, which stay in the source's split)
        sample = Sample(frame.color, frame.depth_mm, ann)
        for suffix, s in self._variants(sample, i):
            name = fid if suffix == "orig" else f"{fid}_{suffix}"
            a = ImageAnn(f"images/{split}/{name}.png", s.ann.width, s.ann.height, s.ann.objects)
            x = encode_training_image(enc, s.color, s.depth, rig, name)
            submit(write_encoded_image, out / "images" / split / f"{name}.png", x, enc,
                   NEAR_MM, FAR_MM)  # fmt: skip
            write_labels(out / "labels" / split / f"{name}.txt", a)
            res.coco.append((split, a))
            res.add("images", 1)
            res.per_split[split] = res.per_split.get(split, 0) + 1
        if job.labelme:
            d = out / "labelme" / split
            d.mkdir(parents=True, exist_ok=True)
            lm = labelme_fmt.to_labelme(
                ann,
                job.names,
                LABELME_KPT_NAMES if task == "tomato" else job.kpt_names,
                image_path=f"../../raw/{fid}_color.png",
            )
            (d / f"{fid}.json").write_text(json.dumps(lm, indent=1), encoding="utf-8")
        res.add("frames", 1)
        for b in frame.labels.bunches if task == "bunch" else ():
            if b.labelled:
                res.add("pickable", b.cls == 0)
                res.add("non_pickable", b.cls == 1)
            elif b.visible_px > 0:
                res.add("unlabelled_bunches", 1)
        for f in frame.labels.fruits:
            if f.visible_px > 0:
                res.add("fruits_visible", 1)
                res.ripeness[f.ripeness] = res.ripeness.get(f.ripeness, 0) + 1
        if i < job.keep_frames:
            res.frame = frame
        return res

    def _variants(self, sample: Sample, i: int) -> list[tuple[str, Sample]]:
        job = self.job
        rng_aug = np.random.default_rng([job.seed, i, 1])
        if job.augment == "x5":
            return augment_x5(sample, rng_aug, None if job.task == "fruit" else list(job.flip_idx))
        if job.augment == "x7":
            # seed 001's classes are ripeness stages, not the visibility of a point: no
            # relabelling of objects whose keypoint an augmentation hid
            return augment_x7(
                sample,
                rng_aug,
                pickable_rule=None if job.task == "tomato" else (0, 1),
                keep_occluded=job.occluded_visibility == 1,
            )
        return [("orig", sample)]


# --------------------------------------------------------------------------------------------
# worker processes

_WORKER: FrameWriter | None = None


def _init_worker(job: FrameJob) -> None:
    """Worker start-up: Ctrl-C is the parent's to handle; one OpenCV thread per process."""
    global _WORKER
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import cv2

    cv2.setNumThreads(1)
    _WORKER = FrameWriter(job)


def _call(fn: Callable[..., Any], *args: Any) -> Any:
    return fn(*args)


def _work(i: int) -> FrameResult:
    assert _WORKER is not None, "worker not initialised"
    return _WORKER.write(i, _call)  # PNGs written at once: the workers fill the cores


def spawn_executor(workers: int, job: FrameJob) -> Executor:
    """A process pool of ``workers`` spawned processes, each holding a :class:`FrameWriter`."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_worker,
        initargs=(job,),
    )


def write_parallel(
    n: int,
    workers: int,
    job: FrameJob,
    executor: Executor | None = None,
    work: Callable[[int], FrameResult] = _work,
) -> Iterator[FrameResult]:
    """Results of frames ``0..n-1`` in index order, computed by ``workers`` processes.

    At most ``2 * workers + 2`` frames are handed out ahead of the one awaited (bounded memory,
    prompt stop). When the consumer stops (Ctrl-C, or an error in a worker, re-raised here with
    its own type and message), frames not yet started are cancelled and the ones in progress are
    waited for, so that no worker writes into ``job.out`` after this generator has closed.
    ``executor``/``work`` replace the process pool (tests use threads).
    """
    from concurrent.futures.process import BrokenProcessPool

    ex = executor if executor is not None else spawn_executor(workers, job)
    pending: dict[int, Future] = {}
    ahead = 2 * workers + 2
    nxt = 0
    try:
        for i in range(n):
            while nxt < n and nxt <= i + ahead:
                pending[nxt] = ex.submit(work, nxt)
                nxt += 1
            try:
                res = pending.pop(i).result()
            except BrokenProcessPool as exc:
                raise PickpointError(
                    f"synth: a worker process died while writing frame {i} ({exc}); "
                    f"{job.out} is incomplete"
                ) from None
            yield res
    finally:
        for f in pending.values():
            f.cancel()
        ex.shutdown(wait=True, cancel_futures=True)
